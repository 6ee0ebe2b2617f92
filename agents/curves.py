"""Learning curves of ``agents.train`` runs from their ``monitor.csv``.

``python -m agents.curves RUN_DIR [RUN_DIR ...] --out-file curves.png`` plots the success rate over
the last ``--window`` training episodes (the exploring policy, not the deterministic one that
``agents.evaluate`` scores) against episodes and minutes; for a pick curriculum, also over the
episodes that began at the env's own start (dashed), the task as evaluated.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np


def read_monitor(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's episodes: reward ``r``, length ``l`` (steps), time ``t`` (s since
    training began), ``is_success`` and the curriculum's ``start`` ("" where not logged), from
    ``monitor.csv`` and, after resumed sessions, the ``resumed-STEP.monitor.csv`` files in step
    order (their times continue the previous)."""
    first = Path(run_dir) / "monitor.csv"
    if not first.is_file():
        raise ValueError(f"{first} is missing: not a folder written by agents.train")
    columns: dict[str, list] = {"r": [], "l": [], "t": [], "is_success": [], "start": []}
    for path in [first, *sorted(Path(run_dir).glob("resumed-*.monitor.csv"))]:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
        if rows and "is_success" not in rows[0]:
            raise ValueError(f"{path}: no is_success column")
        offset = columns["t"][-1] if columns["t"] else 0.0
        columns["r"] += [float(r["r"]) for r in rows]
        columns["l"] += [int(r["l"]) for r in rows]
        columns["t"] += [offset + float(r["t"]) for r in rows]
        columns["is_success"] += [r["is_success"] == "True" for r in rows]
        columns["start"] += [r.get("start", "") for r in rows]
    if not columns["r"]:
        raise ValueError(f"{first}: no episodes")
    return {"r": np.array(columns["r"]), "l": np.array(columns["l"]), "t": np.array(columns["t"]),
            "is_success": np.array(columns["is_success"], dtype=float),
            "start": np.array(columns["start"], dtype=str)}


def rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean over the last ``window`` values at each index (fewer at the start)."""
    sums = np.cumsum(np.concatenate([[0.0], values]))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (sums[1:] - sums[np.arange(1, len(values) + 1) - counts]) / counts


def plot_curves(run_dirs: list[str], path: str | Path, window: int = 100) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for run in run_dirs:
        m = read_monitor(run)
        curve = 100 * rolling_mean(m["is_success"], window)
        line = axes[0].plot(np.arange(1, len(curve) + 1), curve, label=Path(run).name)[0]
        axes[1].plot(m["t"] / 60, curve, label=Path(run).name, color=line.get_color())
        own = np.flatnonzero(m["start"] == "env")
        if len(own) and len(own) < len(curve):  # a curriculum: the env's own starts apart
            own_curve = 100 * rolling_mean(m["is_success"][own], window)
            for ax, x in zip(axes, (own + 1, m["t"][own] / 60)):
                ax.plot(x, own_curve, "--", color=line.get_color(),
                        label=f"{Path(run).name} (env starts)")
    axes[0].set(xlabel="training episodes", ylabel=f"success, last {window} episodes (%)")
    axes[1].set(xlabel="minutes")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 100)
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.curves",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="agents.train output folders")
    parser.add_argument("--out-file", default="outputs/agents/curves.png")
    parser.add_argument("--window", type=int, default=100)
    args = parser.parse_args(argv)
    if args.window < 1:
        parser.error("--window must be >= 1")
    try:
        plot_curves(args.runs, args.out_file, args.window)
    except ValueError as error:
        parser.error(str(error))
    print(f"wrote {args.out_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
