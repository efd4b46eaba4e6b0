"""The loss curve of a run, drawn from its `metrics.jsonl` into a PNG (matplotlib, no display needed)."""

from __future__ import annotations

import io
import json
import pathlib

from rgbnir_jax.files.atomic import write_atomically

__all__ = ["read_metrics", "plot_loss_curve"]


def read_metrics(path: str | pathlib.Path) -> list[dict]:
    """Every JSON object of a `metrics.jsonl`, in order (a later resume's rows replace earlier ones of the
    same step, so a resumed run reads like one that never stopped)."""
    rows: dict[int, dict] = {}
    path = pathlib.Path(path)
    if not path.exists():
        return []
    for line in path.read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            rows[int(row["step"])] = row
    return [rows[k] for k in sorted(rows)]


def plot_loss_curve(metrics_path: str | pathlib.Path, out_path: str | pathlib.Path, *,
                    keys: tuple[str, ...] = ("loss", "epe")) -> pathlib.Path | None:
    """Plot `keys` against step (log y) into the PNG `out_path` (`write_atomically`: the old picture or the
    new one, never part of one); returns the path, or None when there is nothing to plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(metrics_path)
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for key in keys:
        pts = [(r["step"], r[key]) for r in rows if key in r and r[key] is not None and r[key] > 0]
        if pts:
            ax.plot(*zip(*pts), label=key, marker="." if len(pts) < 50 else None)
    ax.set_xlabel("step")
    ax.set_yscale("log")
    ax.set_title(pathlib.Path(out_path).parent.name or "training")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png")
    plt.close(fig)
    return write_atomically(out_path, png.getvalue())
