"""Data-parallel training on several processes of this machine (``hmrsim train --nproc N``).

The processes are started by torch's elastic agent, the launcher behind ``torchrun
--standalone`` (:func:`torch.distributed.launcher.api.elastic_launch` with a c10d rendezvous on
a free local port), and talk over gloo, torch's CPU backend. Each runs one torch thread: ``N``
processes of one thread each are what use ``N`` cores, and more threads per process would only
compete with the other processes for them.

The global batch stays ``batch_size``: every rank draws the same seeded global batch (its
sampler is the single-process sampler, so the draws, and the sampler state in checkpoints, are
those of a one-process run) and trains on its contiguous share of it, shares differing by at
most one window when ``N`` does not divide ``batch_size``. Each share's mean loss is weighted by
its size, so the gradients that :class:`~torch.nn.parallel.DistributedDataParallel` averages
over the ranks are the gradient of the global batch's mean loss, and every rank takes the step a
single process would, up to float rounding (:data:`EQUIVALENCE_RTOL`).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from forecast import threads
from forecast.errors import UserError

EQUIVALENCE_RTOL = 1e-4
"""How close ``N``-process weights must be to one process's after the same iterations: relative
``1e-4`` plus an absolute :data:`EQUIVALENCE_ATOL` of ``1e-5``. Splitting the batch changes only
the order in which float32 losses and gradients are summed; measured on the tiny HMR of the tests
(6 and 30 iterations, batch 5 on 2 processes), the weights differed by at most 2.2e-6, as much as
one process on one thread differs from one process on two. A real fault moves weights by about the
learning rate: with the shares left unweighted the same check differed by 3.9e-3."""

EQUIVALENCE_ATOL = 1e-5


@dataclass(frozen=True)
class Shard:
    """This process's place among ``world`` training processes (``Shard()``: the only one)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        """Whether this rank validates, logs and writes the checkpoints."""
        return self.rank == 0

    def share(self, batch_size: int) -> slice:
        """This rank's windows of a global batch of ``batch_size``."""
        return slice(
            self.rank * batch_size // self.world, (self.rank + 1) * batch_size // self.world
        )

    def loss_weight(self, batch_size: int) -> float:
        """What this rank's mean loss is multiplied by before its backward pass: DDP averages the
        ranks' gradients, so a share of ``n`` windows weighs ``n * world / batch_size``."""
        part = self.share(batch_size)
        return (part.stop - part.start) * self.world / batch_size

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        """The module to train through: ``model`` itself alone, else its DDP wrapper (which also
        broadcasts rank 0's weights, so every rank starts from the same ones)."""
        if self.world == 1:
            return model
        return torch.nn.parallel.DistributedDataParallel(model)

    def global_mean(self, losses: list[float], batch_size: int) -> float:
        """The mean over iterations of the global batch's loss, from this rank's mean ``losses``
        of its share: one collective, which every rank takes at each log record."""
        mean = sum(losses) / len(losses)
        if self.world == 1:
            return mean
        total = torch.tensor(mean * self.loss_weight(batch_size) / self.world, dtype=torch.float64)
        torch.distributed.all_reduce(total)
        return float(total)


SINGLE = Shard()
"""The one process of a run without ``--nproc``."""


def check_nproc(nproc: int, batch_size: int) -> None:
    """Every process needs at least one window of the global batch."""
    if nproc < 1:
        raise UserError(f"--nproc {nproc}: must be at least 1")
    if nproc > batch_size:
        raise UserError(
            f"--nproc {nproc} with batch_size={batch_size}: each process trains on a share of "
            f"the batch, so batch_size must be at least the number of processes"
        )


def launch(nproc: int, fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn(shard, *args)`` on ``nproc`` processes of one thread each and return rank 0's
    result. ``fn`` must be importable by name (the processes are spawned). A
    :class:`~forecast.errors.UserError` raised on the ranks (bad data, a diverged loss: the
    same on every rank) is raised here with its message."""
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    config = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=nproc,
        # What `torchrun --standalone` sets up: a rendezvous of this machine only, on a free port.
        rdzv_backend="c10d",
        rdzv_endpoint="localhost:0",
        run_id=str(uuid.uuid4()),
        max_restarts=0,
        start_method="spawn",
    )
    with threads.environment(threads.ONE_THREAD_ENV):
        results = elastic_launch(config, _rank_main)(fn, args)
    ok, value = results[0]
    if not ok:
        raise UserError(value)
    return value


def _rank_main(fn: Callable[..., Any], args: tuple) -> tuple[bool, Any]:
    """One rank: join the gloo group the agent's environment describes, run ``fn``, and hand
    back ``(True, result)`` or ``(False, message)`` for a user error."""
    threads.set_for_process(1, "train")
    torch.distributed.init_process_group("gloo")
    try:
        shard = Shard(torch.distributed.get_rank(), torch.distributed.get_world_size())
        return True, fn(shard, *args)
    except UserError as exc:
        return False, str(exc)
    finally:
        torch.distributed.destroy_process_group()


__all__ = ["EQUIVALENCE_ATOL", "EQUIVALENCE_RTOL", "SINGLE", "Shard", "check_nproc", "launch"]
