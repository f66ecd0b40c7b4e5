"""``hmrsim models list``: the pretrained checkpoints shipped inside the package, with what each
was trained on and how its validation loss compares with zero-velocity's on the same windows."""

from __future__ import annotations

from dataclasses import dataclass

from forecast.checkpoint import load_tensors
from forecast.fileio import read_json
from forecast.shipped import checkpoint_names, checkpoint_path


@dataclass(frozen=True)
class Entry:
    name: str
    model: str
    dataset: str
    skeleton: str
    fps: float
    parameters: int
    iteration: int | None
    val_loss: float | None
    zero_velocity_val_loss: float | None

    @property
    def versus_zero_velocity(self) -> float | None:
        """Validation loss over zero-velocity's (below 1: the model beats a frozen pose)."""
        if self.val_loss is None or not self.zero_velocity_val_loss:
            return None
        return self.val_loss / self.zero_velocity_val_loss


def describe(name: str) -> Entry:
    """What a shipped checkpoint's run folder records about it."""
    run = checkpoint_path(name)
    if run is None:
        raise KeyError(name)
    config = read_json(run / "config.json")
    best = read_json(run / "best.json") if (run / "best.json").is_file() else {}
    weights = load_tensors(run / ("best.pt" if (run / "best.pt").is_file() else "last.pt"))
    state = weights.get("model", weights)
    return Entry(
        name=name,
        model=config["model"]["name"],
        dataset=config["dataset"]["name"],
        skeleton=config["skeleton"]["name"],
        fps=float(config["skeleton"]["fps"]),
        parameters=sum(t.numel() for t in state.values() if hasattr(t, "numel")),
        iteration=best.get("iteration"),
        val_loss=best.get("val_loss"),
        zero_velocity_val_loss=config.get("validation", {}).get("zero_velocity_val_loss"),
    )


def catalog() -> list[Entry]:
    return [describe(name) for name in checkpoint_names()]


def _cell(x: float | None, spec: str = ".4f") -> str:
    return "n/a" if x is None else format(x, spec)


def format_table(entries: list[Entry], markdown: bool = False) -> str:
    cols = ["name", "model", "dataset", "skeleton", "fps", "parameters", "best iteration",
            "val loss", "zero-velocity val loss", "ratio"]  # fmt: skip
    rows = [
        [e.name, e.model, e.dataset, e.skeleton, f"{e.fps:g}", f"{e.parameters:,}",
         "n/a" if e.iteration is None else str(e.iteration), _cell(e.val_loss),
         _cell(e.zero_velocity_val_loss), _cell(e.versus_zero_velocity, ".3f")]
        for e in entries
    ]  # fmt: skip
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(r[i]) for r in [cols, *rows]) for i in range(len(cols))]
    lines = [
        "  ".join(
            c.ljust(w) if i < 4 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in [cols, *rows]
    ]
    return "\n".join([lines[0], "  ".join("-" * w for w in widths), *lines[1:]])
