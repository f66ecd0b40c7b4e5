"""Scoring many rollouts: on every core of this machine (a process pool) or on a Ray cluster.

A worker process imports hmrsim once and keeps, across the rollouts it scores, each skeleton's
MuJoCo model and the reference statistics (the caches of :mod:`sim.mjcf` and
:mod:`sim.plausibility`, plus the resolved reference per skeleton here), so a model is built and
statistics computed once per worker, not once per rollout. Reports come back in input order and
are appended to a JSON-lines file as they arrive, one line per rollout, flushed and synced each
time: thousands of reports never sit in memory together, a crash loses at most the line being
written, and ``resume`` skips the rollouts already in the file. Every worker runs one thread
(torch, OpenMP, OpenBLAS), so the reports are the same byte for byte whatever the worker count
or engine.
"""

from __future__ import annotations

import glob
import json
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from forecast import rollout as rollouts
from forecast import threads
from forecast.errors import UserError

ENGINES = ("local", "ray")


@dataclass(frozen=True)
class Job:
    """What every worker needs to score one rollout."""

    rollout: str
    reference: str | None = None
    data_dir: str | None = None
    spectra: bool = True


def expand(inputs: Sequence[str | Path]) -> list[Path]:
    """Rollout files from files, folders (every ``.npz`` below, sorted) and glob patterns."""
    out: list[Path] = []
    for item in inputs:
        text = str(item)
        path = Path(text)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*.npz") if not p.name.startswith("."))
            if not found:
                raise UserError(f"{path}: no .npz rollout files in this folder")
            out += found
        elif glob.has_magic(text) and not path.exists():
            found = sorted(Path(p) for p in glob.glob(text, recursive=True) if p.endswith(".npz"))
            if not found:
                raise UserError(f"{text}: no .npz file matches this pattern")
            out += found
        else:
            out.append(path)
    return list(dict.fromkeys(out))  # each file once, in the order given


# ---------------------------------------------------------------------- one rollout, in a worker

_REFERENCES: dict[tuple, object] = {}


class PartialFailure(UserError):
    """Some rollouts could not be scored (``failed``: path -> message); every other one's line
    is in the JSON-lines file ``out`` (None: a file that is not kept, the caller shows them)."""

    SHOWN = 5  # failures named in the message; all of them are in ``failed``

    def __init__(self, out: Path | None, scored: int, failed: dict[str, str]) -> None:
        self.out, self.scored, self.failed = out, scored, failed
        # Loader messages already name their file; the others get it in front.
        named = [m if m.startswith(p) else f"{p}: {m}" for p, m in failed.items()]
        listed = "; ".join(named[: self.SHOWN])
        if len(failed) > self.SHOWN:
            listed += f"; and {len(failed) - self.SHOWN} more"
        others = "the other one is" if scored == 1 else f"the other {scored} are"
        where = f"in {out}" if out is not None else "shown above"
        super().__init__(
            f"{len(failed)} of {scored + len(failed)} rollouts could not be scored ({others} "
            f"{where}): {listed}"
        )


def score_job(job: Job) -> tuple[str | None, str | None]:
    """``(line, None)``, the JSON line ``{"rollout": path, "report": data}``, or ``(None,
    message)`` where the rollout cannot be scored (runs in a worker; a bad rollout among
    thousands is reported, not the end of the others)."""
    try:
        return _score_line(job), None
    except UserError as exc:
        return None, str(exc)


def _score_line(job: Job) -> str:
    from sim import plausibility
    from sim.report import json_safe

    rollout = rollouts.load(job.rollout)
    reference = None
    if job.reference is not None or job.data_dir is not None:
        sk = rollout.skeleton
        key = (job.reference, job.data_dir, sk.name, sk.parents, sk.dof, sk.offsets.tobytes())
        if key not in _REFERENCES:
            _REFERENCES[key] = plausibility.resolve_reference(sk, job.reference, job.data_dir)
        reference = _REFERENCES[key]
    report = plausibility.score(rollout, reference, spectra=job.spectra)
    line = {"rollout": job.rollout, "report": json_safe(report.data)}
    return json.dumps(line, allow_nan=False, separators=(",", ":")) + "\n"


def _init_worker() -> None:
    threads.set_for_process(1, "score")


# ---------------------------------------------------------------------- engines


Outcome = tuple[str | None, str | None]


def _local(jobs: list[Job], workers: int) -> Iterator[Outcome]:
    if workers == 1:
        with threads.using(1, "score"):
            for job in jobs:
                yield score_job(job)
        return
    import multiprocessing

    # spawn, not fork: a forked copy of a process whose torch and OpenMP thread pools already
    # ran can deadlock; spawned workers start clean and import hmrsim once each.
    context = multiprocessing.get_context("spawn")
    with (
        threads.environment(threads.ONE_THREAD_ENV),
        context.Pool(workers, initializer=_init_worker) as pool,
    ):
        yield from pool.imap(score_job, jobs, chunksize=1)


def _ray(jobs: list[Job], workers: int, address: str | None) -> Iterator[Outcome]:
    try:
        import ray
    except ImportError:
        raise UserError("--engine ray needs Ray: pip install 'hmrsim[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        env = {"env_vars": threads.ONE_THREAD_ENV}
        ray.init(address=address, runtime_env=env, log_to_driver=False,
                 include_dashboard=False, configure_logging=False)  # fmt: skip
    remote = ray.remote(num_cpus=1)(_ray_task)
    try:
        # A bounded window of tasks in flight; results are taken in input order.
        window = max(2 * workers, 2)
        pending = [remote.remote(job) for job in jobs[:window]]
        for i in range(len(jobs)):
            line = ray.get(pending[i])
            pending[i] = None  # drop the finished result
            if i + window < len(jobs):
                pending.append(remote.remote(jobs[i + window]))
            yield line
    finally:
        if started_here:
            ray.shutdown()


def _ray_task(job: Job) -> Outcome:
    threads.set_for_process(1, "score")
    return score_job(job)


# ---------------------------------------------------------------------- JSON lines


def read_lines(path: Path) -> list[dict]:
    """The complete records of a JSON-lines file; a torn last line (a crash mid-write) is cut
    off the file so that appending continues cleanly."""
    if not path.is_file():
        return []
    raw = path.read_bytes()
    records, good = [], 0
    for line in raw.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            break
        if not isinstance(record, dict) or "rollout" not in record or "report" not in record:
            raise UserError(f"{path}: line {len(records) + 1} is not a score record")
        records.append(record)
        good += len(line)
    if good < len(raw):
        with path.open("r+b") as f:
            f.truncate(good)
    return records


def score_many(
    paths: Iterable[str | Path],
    out: str | Path,
    *,
    workers: int | None = None,
    engine: str = "local",
    address: str | None = None,
    reference: str | Path | None = None,
    data_dir: str | Path | None = None,
    spectra: bool = True,
    resume: bool = False,
    progress: bool = False,
) -> Path:
    """Score ``paths`` into the JSON-lines file ``out`` (appending, when ``resume``, only the
    rollouts it does not hold yet) and return it. A rollout that cannot be read or scored is
    left out of the file, the others are scored, and :class:`PartialFailure` then names every
    one left out (a resume tries them again)."""
    from tqdm import tqdm

    if engine not in ENGINES:
        raise UserError(f"unknown engine {engine!r}; choose {' or '.join(ENGINES)}")
    workers = threads.CORES if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UserError(f"workers={workers!r}: must be a whole number of at least 1")
    out = Path(out)
    files = [str(p) for p in paths]
    if out.exists() and not resume:
        raise UserError(f"{out}: already exists; pass --resume to add to it, or remove it")
    done = {r["rollout"] for r in read_lines(out)} if resume else set()
    failed: dict[str, str] = {}
    for path in files:
        if path not in done:
            try:
                rollouts.load(path)  # read once here, so a bad file costs no worker's time
            except UserError as exc:
                failed[path] = str(exc)
    todo = [f for f in files if f not in done and f not in failed]
    jobs = [Job(f, None if reference is None else str(reference),
                None if data_dir is None else str(data_dir), spectra) for f in todo]  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = _local(jobs, workers) if engine == "local" else _ray(jobs, workers, address)
    with out.open("a") as f, tqdm(total=len(files), initial=len(files) - len(todo), unit="rollout",
                                  desc="score", disable=not progress) as bar:  # fmt: skip
        for job, (line, error) in zip(jobs, lines, strict=True):
            if line is None:
                failed[job.rollout] = str(error)
            else:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            bar.update()
    if failed:
        raise PartialFailure(out, len(files) - len(failed), {f: failed[f] for f in files
                                                             if f in failed})  # fmt: skip
    return out
