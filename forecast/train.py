"""Fitting a forecaster on a dataset's training split (``hmrsim train``).

Paper defaults (docs/design.md section 4): Adam, learning rate 1e-3 decayed x0.9 every 10k
iterations, batch 16, gradient-norm clip 5, 50 observed -> 10 predicted frames, the chain loss.

Validation windows come from held-out training sequences drawn like the test set
(``val_by``, default per dataset: a whole subject for fish, mouse and H3.6M, one file per action
for CMU; see :func:`~forecast.datasets.windows.split_validation`), never from the test split:
``val_windows`` (256) seeded windows, the same number from each held-out sequence. The validation
loss is logged with its standard error over those windows and beside zero-velocity's, whose loss
on training windows is logged too: their ratio says whether the held-out windows are as hard as
the training ones. The weights with the lowest validation loss are kept as ``best.pt``.

Lie-space models see each window with the root relative to its last observed frame
(:mod:`forecast.rootframe`, ``root=relative``): no wrap of the heading at pi, and no global
position or heading to predict. Seeded and deterministic on CPU: ``N`` iterations, ``--resume``,
then ``N`` more give the same weights as ``2 N`` straight.

``--nproc N`` trains data-parallel on ``N`` processes of one thread each, the global batch split
between them (:mod:`forecast.distributed`): the same steps as one process, to float rounding;
rank 0 alone validates, logs and writes the checkpoints.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from forecast import datasets, distributed, models
from forecast import threads as torch_threads
from forecast.checkpoint import CheckpointError, RunLock, code_version, load_tensors, save_tensors
from forecast.datasets.windows import (
    Normalizer,
    TrainSampler,
    split_validation,
    validation_starts,
)
from forecast.errors import UserError
from forecast.fileio import read_json, write_atomic, write_json
from forecast.forecaster import model_arrays
from forecast.losses import LOSSES, MotionLoss, bone_weights, free_joint_index
from forecast.motion import Motion
from forecast.rollout import Space
from forecast.rootframe import ball_joint_columns, to_root_frame
from forecast.train_config import RootFrame, TrainConfig, check_model_settings, split_settings

# Training windows on which zero-velocity's reference loss is measured (seeded, fixed).
REFERENCE_WINDOWS = 1024
# Normalisation statistics come from training windows starting every this many frames.
NORMALIZER_STRIDE = 5


class Trainer:
    """One training run in ``run_dir``; ``run()`` trains to ``config.iterations``."""

    def __init__(
        self,
        config: TrainConfig,
        model_settings: dict,
        run_dir: Path,
        shard: distributed.Shard = distributed.SINGLE,
    ) -> None:
        self.config = config
        self.shard = shard
        self.run_dir = Path(run_dir)
        dataset = dataset_for(config)
        motions = dataset.sequences(config.data_dir, "train")
        if not motions:
            raise UserError(f"dataset {config.dataset!r}: no training sequences found")
        self.skeleton = motions[0].skeleton
        model_cls = models.MODELS.get(config.model)
        if model_cls is None:
            raise UserError(
                f"unknown model {config.model!r}; known: {', '.join(models.available())}"
            )
        if not model_cls.trainable:
            raise UserError(f"model {config.model!r} has no parameters to train")
        model_settings = {
            **models.skeleton_defaults(config.model, self.skeleton.name),
            **model_settings,
        }
        self.space = model_cls.space
        self.relative_root = self.space == Space.LIE and config.root == RootFrame.RELATIVE
        self.ball_joints = ball_joint_columns(self.skeleton)
        arrays = [model_arrays(m, self.space) for m in motions]
        window = config.observed + config.horizon
        self.val_by = config.val_by or dataset.validation_by
        labels = [validation_label(m, self.val_by) for m in motions]
        train_arrays, val_arrays = split_validation(
            arrays, config.val_fraction, min_length=window, by=self.val_by, labels=labels
        )
        held = [m.name for m, a in zip(motions, arrays, strict=True)
                if any(a is v for v in val_arrays)]  # fmt: skip
        self.normalizer = Normalizer.fit(
            [self._model_frames(w).reshape(-1, w.shape[-1])
             for w in strided_windows(train_arrays, window)]
        )  # fmt: skip
        dim = self.normalizer.used_dim
        torch.manual_seed(config.seed)
        try:
            self.model = models.build(config.model, dim, **model_settings)
        except (TypeError, ValueError) as exc:
            raise UserError(str(exc)) from None
        self.model_settings = dataclasses.asdict(self.model.config)
        self.sample_by = config.sample_by or dataset.sample_by
        self.sampler = TrainSampler(train_arrays, window, seed=config.seed, by=self.sample_by)
        self.val_batch = self._validation_batch(val_arrays, window)
        self.loss = self._make_loss()
        reference = TrainSampler(train_arrays, window, seed=config.seed + 2, by=self.sample_by)
        self.reference_batch = self._batch(reference.sample(REFERENCE_WINDOWS))
        self.validation_info = {
            "by": self.val_by,
            "held_out": held,
            "windows": len(self.val_batch),
            **self.zero_velocity_losses(),
        }
        # What the training step runs through (DDP's wrapper on several processes); validation
        # and the checkpoints use the model itself.
        self.trained = shard.wrap(self.model)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr)
        self.scheduler = torch.optim.lr_scheduler.StepLR(
            self.optimizer, step_size=config.lr_decay_every, gamma=config.lr_decay
        )
        self.iteration = 0
        self.best = {"iteration": 0, "val_loss": float("inf")}
        self.dataset_info = {"name": config.dataset, "train_sequences": len(motions)}

    def _make_loss(self) -> MotionLoss:
        c = self.config
        if c.loss not in LOSSES:
            raise UserError(f"unknown loss {c.loss!r}; choose one of {', '.join(LOSSES)}")
        if self.space != Space.LIE or c.loss == "l2":
            return MotionLoss("l2")  # the chain loss is defined on Lie parameters only
        joint = free_joint_index(self.skeleton)[self.normalizer.used]
        return MotionLoss("chain", joint, bone_weights(self.skeleton))

    def _model_frames(self, windows: np.ndarray) -> np.ndarray:
        """Raw ``(..., window, D)`` windows as the model sees them, before normalisation."""
        if self.relative_root:
            return to_root_frame(windows, self.config.observed - 1, self.ball_joints)
        return windows

    def _batch(self, windows: np.ndarray) -> torch.Tensor:
        frames = self.normalizer.normalize(self._model_frames(windows))
        return torch.as_tensor(frames, dtype=torch.float32)

    def _validation_batch(self, arrays: list[np.ndarray], window: int) -> torch.Tensor:
        """Fixed validation windows from the held-out sequences (seeded, reused)."""
        if not any(len(a) >= window for a in arrays):
            raise UserError(
                f"dataset {self.config.dataset!r}: no held-out sequence (val_by={self.val_by}) "
                f"holds a {window}-frame validation window"
            )
        lengths = [len(a) for a in arrays]
        chosen = validation_starts(lengths, window, self.config.val_windows, self.config.seed + 1)
        return self._batch(np.stack([arrays[i][s : s + window] for i, s in chosen]))

    def _losses(self, batch: torch.Tensor, zero_velocity: bool = False) -> torch.Tensor:
        """``(B,)`` loss of each window of ``batch``: the model's, or zero-velocity's."""
        split = self.config.observed
        obs, fut = batch[:, :split], batch[:, split:]
        if zero_velocity:
            pred = obs[:, -1:].expand_as(fut)
        else:
            self.model.eval()
            with torch.no_grad():
                pred = self.model(obs, fut.shape[1])
            self.model.train()
        with torch.no_grad():
            return self.loss.per_window(pred, fut).double()

    def zero_velocity_losses(self) -> dict:
        """Zero-velocity's loss on the validation and on training windows, and their ratio."""
        val = mean_and_error(self._losses(self.val_batch, zero_velocity=True))
        train = float(self._losses(self.reference_batch, zero_velocity=True).mean())
        return {
            "zero_velocity_val_loss": val[0],
            "zero_velocity_val_se": val[1],
            "zero_velocity_train_loss": train,
            "zero_velocity_ratio": val[0] / train,
        }

    # ------------------------------------------------------------------ state

    def _config_record(self) -> dict:
        return {
            "train": dataclasses.asdict(self.config),
            "model": {"name": self.config.model, "config": self.model_settings},
            "skeleton": self.skeleton.to_dict(),
            "normalizer": self.normalizer.state_dict(),
            "space": self.space,
            "dim": self.normalizer.used_dim,
            "dataset": self.dataset_info,
            "validation": self.validation_info,
            "hmrsim_version": code_version(),
        }

    def save(self) -> None:
        """``last.pt``: weights, optimiser, scheduler, random state and the loop's state
        (iteration, sampler, best so far) in one file, so one rename replaces all of it."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_json(self.run_dir / "config.json", self._config_record(), with_digest=True)
        state = {"iteration": self.iteration, "sampler": self.sampler.state_dict(),
                 "best": self.best}  # fmt: skip
        save_tensors(
            self.run_dir / "last.pt",
            {
                "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "state": json.dumps(state),
            },
        )

    def resume(self) -> None:
        saved = read_json(self.run_dir / "config.json")
        path = self.run_dir / "last.pt"
        data = load_tensors(path)
        try:
            if (
                saved["model"]["name"] != self.config.model
                or saved["dim"] != self.normalizer.used_dim
            ):
                raise CheckpointError(
                    f"{self.run_dir}: holds a {saved['model']['name']} run on {saved['dim']} "
                    f"inputs, not {self.config.model} on {self.normalizer.used_dim}"
                )
            # Runs written before the loop's state moved into last.pt keep it in last.json.
            state = json.loads(data["state"]) if "state" in data else read_json(
                self.run_dir / "last.json")  # fmt: skip
            self.model.load_state_dict(data["model"])
            self.optimizer.load_state_dict(data["optimizer"])
            self.scheduler.load_state_dict(data["scheduler"])
            torch.set_rng_state(data["torch_rng"])
            self.sampler.load_state_dict(state["sampler"])
            self.iteration = int(state["iteration"])
            best = dict(state["best"])
            best["iteration"], best["val_loss"] = int(best["iteration"]), float(best["val_loss"])
            self.best = best
        except CheckpointError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
            reason = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise CheckpointError(
                f"{path}: incomplete or damaged resume state ({reason})"
            ) from None

    # ------------------------------------------------------------------ loop

    def validate(self) -> tuple[float, float]:
        """The validation loss and its standard error over the validation windows."""
        return mean_and_error(self._losses(self.val_batch))

    def step(self) -> float:
        c = self.config
        # Every rank draws the whole global batch, keeping the samplers in step, and trains on
        # its share.
        batch = self._batch(self.sampler.sample(c.batch_size)[self.shard.share(c.batch_size)])
        obs, fut = batch[:, : c.observed], batch[:, c.observed :]
        if c.input_noise:
            obs = obs + c.input_noise * torch.randn_like(obs)
        pred = self.trained(obs, c.horizon)
        loss = self.loss(pred, fut)
        self.optimizer.zero_grad(set_to_none=True)
        (loss * self.shard.loss_weight(c.batch_size)).backward()
        # The norm of the gradients DDP has averaged is the same on every rank, so a diverged
        # step stops all of them together without a collective of its own.
        norm = float(torch.nn.utils.clip_grad_norm_(self.model.parameters(), c.clip))
        if not math.isfinite(norm):
            raise UserError(
                f"training diverged at iteration {self.iteration + 1}: the loss's gradient norm "
                f"is {norm} (try a lower lr than {self.config.lr:g}); {self.run_dir} keeps the "
                f"last checkpoint"
            )
        self.optimizer.step()
        self.scheduler.step()
        return float(loss.detach())

    def run(self, progress: bool = True) -> dict:
        c = self.config
        # The count is recorded, so that a resumed run computes with the same one.
        c = self.config = dataclasses.replace(c, threads=torch_threads.set_for_process(
            c.threads or None, "train"))  # fmt: skip
        main = self.shard.main
        if main:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            # Written first, so best.pt is usable as soon as it exists.
            write_json(self.run_dir / "config.json", self._config_record(), with_digest=True)
        log_path = self.run_dir / "log.jsonl"
        if main:  # drop what a killed run logged past its checkpoint (all of it, if it had none)
            _keep_log_until(log_path, self.iteration if self.iteration else -1)
        start_iteration, started = self.iteration, time.perf_counter()
        bar = tqdm(
            total=c.iterations, initial=self.iteration, desc=f"train {c.model}",
            disable=not (progress and main), dynamic_ncols=True,
        )  # fmt: skip
        recent: list[float] = []
        val = self.best["val_loss"] if self.iteration else float("nan")
        with bar, log_path.open("a") if main else contextlib.nullcontext() as log:
            if main and not self.iteration:
                log.write(json.dumps({"iteration": 0, **self.validation_info}) + "\n")
            while self.iteration < c.iterations:
                recent.append(self.step())
                self.iteration += 1
                bar.update(1)
                done = self.iteration == c.iterations
                logging = self.iteration % c.val_every == 0 or done
                if logging:  # every rank takes part: the logged loss is the global batch's
                    train_loss, recent = self.shard.global_mean(recent, c.batch_size), []
                if not main:
                    continue  # rank 0's work: validation, the log, checkpoints
                if logging:
                    val, se = self.validate()
                    if val < self.best["val_loss"]:
                        self.best = {"iteration": self.iteration, "val_loss": val, "val_se": se}
                        save_tensors(self.run_dir / "best.pt", {"model": self.model.state_dict()})
                        write_json(self.run_dir / "best.json", self.best, with_digest=True)
                    record = {
                        "iteration": self.iteration,
                        "loss": train_loss,
                        "val_loss": val,
                        "val_se": se,
                        "lr": self.scheduler.get_last_lr()[0],
                        "seconds": time.perf_counter() - started,
                    }
                    log.write(json.dumps(record) + "\n")
                    log.flush()
                    bar.set_postfix(loss=f"{record['loss']:.4f}", val=f"{val:.4f}")
                if self.iteration % c.checkpoint_every == 0 or done:
                    self.save()
        elapsed = time.perf_counter() - started
        return {
            "iterations": self.iteration,
            "trained_iterations": self.iteration - start_iteration,
            "seconds": elapsed,
            "best": self.best,
            "validation": self.validation_info,
            "run_dir": str(self.run_dir),
        }


def dataset_for(config: TrainConfig) -> datasets.Dataset:
    """The training dataset, restricted to ``config.actions`` where they are given."""
    if not config.actions:
        return datasets.get(config.dataset)
    dataset = datasets.get(config.dataset)
    known = getattr(dataset, "actions", None)
    if not isinstance(known, tuple):
        raise UserError(f"setting actions: dataset {config.dataset!r} has no actions to choose")
    chosen = tuple(a.strip() for a in config.actions.split(","))
    unknown = [a for a in chosen if a not in known]
    if unknown:
        raise UserError(
            f"setting actions: {', '.join(unknown)} not among {config.dataset!r}'s actions "
            f"({', '.join(known)})"
        )
    return datasets.get(config.dataset, actions=chosen)


def validation_label(motion: Motion, by: str) -> str:
    """What ``val_by`` groups a training sequence by: its subject (its own name when the data
    name none) or its action."""
    if by == "action":
        return str(motion.meta.get("action", motion.name))
    return str(motion.meta.get("subject", motion.name))


def strided_windows(arrays: list[np.ndarray], window: int) -> list[np.ndarray]:
    """``(n, window, D)`` training windows starting every :data:`NORMALIZER_STRIDE` frames, one
    array per sequence that holds a window."""
    return [np.stack([a[s : s + window] for s in range(0, len(a) - window + 1, NORMALIZER_STRIDE)])
            for a in arrays if len(a) >= window]  # fmt: skip


def mean_and_error(values: torch.Tensor) -> tuple[float, float]:
    """Mean and standard error of the mean of ``(n,)`` per-window values (windows taken as
    independent; overlapping windows make the true error somewhat larger)."""
    v = values.double()
    se = float(v.std(unbiased=True) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
    return float(v.mean()), se


def train(
    settings: dict,
    run_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    nproc: int | None = None,
) -> dict:
    """Train from flat ``settings`` (train keys and model keys mixed) into ``run_dir``; with
    ``nproc``, on that many processes of one thread each (module docstring)."""
    config, model_settings = split_settings(settings)
    check_model_settings(config.model, model_settings)
    run_dir = Path(run_dir)
    if resume:
        saved = read_json(run_dir / "config.json")
        try:
            # The run's own settings win, except the iteration target, which resume may extend.
            extended = {k: v for k, v in settings.items() if k in ("iterations",)}
            config, _ = split_settings({**saved["train"], **extended})
            model_settings = dict(saved["model"]["config"])
        except (KeyError, TypeError, AttributeError) as exc:
            raise CheckpointError(f"{run_dir / 'config.json'}: incomplete ({exc})") from None
    elif (run_dir / "last.pt").exists() or (run_dir / "last.json").exists():
        raise UserError(f"{run_dir}: already holds a run; use --resume or another --out")
    if nproc is None:
        trainer = Trainer(config, model_settings, run_dir)  # checks every setting; writes nothing
        with RunLock(run_dir):
            return _resume_and_run(trainer, resume, progress)
    distributed.check_nproc(nproc, config.batch_size)
    # One thread per process (forecast.distributed); the run records what it ran with.
    config = dataclasses.replace(config, threads=1)
    with RunLock(run_dir):  # held by the launcher for all its ranks
        return distributed.launch(nproc, _train_rank, config, model_settings, run_dir, resume,
                                  progress)  # fmt: skip


def _resume_and_run(trainer: Trainer, resume: bool, progress: bool) -> dict:
    if resume:
        trainer.resume()
    return trainer.run(progress=progress)


def _train_rank(
    shard: distributed.Shard,
    config: TrainConfig,
    model_settings: dict,
    run_dir: Path,
    resume: bool,
    progress: bool,
) -> dict:
    return _resume_and_run(Trainer(config, model_settings, run_dir, shard), resume, progress)


def _keep_log_until(path: Path, iteration: int) -> None:
    """Drop log records after ``iteration`` (written after the checkpoint a run resumes from),
    so the log holds each iteration once."""
    if not path.is_file():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if int(json.loads(line)["iteration"]) <= iteration:
                kept.append(line)
        except (ValueError, KeyError, TypeError):
            break  # a torn last line
    write_atomic(path, "".join(f"{line}\n" for line in kept).encode())


def validation_loss(run_dir: str | Path, data_dir: str | None = None, which: str = "best") -> float:
    """Recompute a run's validation loss from its data and saved weights (a reproducibility
    check: it must equal the value recorded in ``best.json`` for ``which='best'``)."""
    run_dir = Path(run_dir)
    saved = read_json(run_dir / "config.json")
    settings = dict(saved["train"])
    if data_dir is not None:
        settings["data_dir"] = str(data_dir)
    config, _ = split_settings(settings)
    trainer = Trainer(config, saved["model"]["config"], run_dir)
    trainer.model.load_state_dict(load_tensors(run_dir / f"{which}.pt")["model"])
    return trainer.validate()[0]


__all__ = ["TrainConfig", "Trainer", "train", "validation_loss"]
