"""Calibrate the estimator's ``min_score`` from a benchmark run: how far can status "ok" be trusted.

Reads the ``targets.csv`` of an ``ove6d bench`` run and, per method, sweeps the score threshold:
the share of targets that would be "ok" (score at least the threshold), the precision of "ok"
(the share of those that are right, ADD(-S) < 0.1·d) and its recall (the share of the right
answers that are "ok"); then names the lowest threshold whose precision reaches the target.
The scores do not depend on the run's own ``min_score`` (a low-confidence pose keeps its score).

Usage::

    ove6d bench --clutter dense --scenes 40 --seed 1 --methods ove6d ove6d+icp --min-score 0 \
        --out-dir outputs/calibrate
    python -m ove6d.apps.score_threshold outputs/calibrate
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

THRESHOLDS = tuple(np.round(np.arange(0.0, 0.951, 0.05), 2))


def flag_scores(ok: np.ndarray, right: np.ndarray) -> tuple[float, float, float]:
    """(share, precision, recall) of a flag ``ok`` (N,) bool against ``right`` (N,) bool: the
    share flagged, the share of flagged that are right, the share of right that are flagged
    (NaN when there are none)."""
    return (float(ok.mean()), float(right[ok].mean()) if ok.any() else float("nan"),
            float(ok[right].mean()) if right.any() else float("nan"))


def sweep(rows: list[dict], thresholds: tuple[float, ...] = THRESHOLDS) -> list[dict]:
    """Per threshold: ``ok_share``, ``precision`` and ``recall`` of "ok" over ``rows``
    (``targets.csv`` rows of one method: ``score``, ``add_d``; no pose → never ok)."""
    score = np.array([float(r["score"]) for r in rows])
    add = np.array([float(r["add_d"]) if r["add_d"] not in ("", "nan") else np.nan for r in rows])
    has_pose, right = np.isfinite(add), add < 0.1
    out = []
    for threshold in thresholds:
        share, precision, recall = flag_scores(has_pose & (score >= threshold), right)
        out.append({"threshold": float(threshold), "ok_share": share, "precision": precision,
                    "recall": recall})
    return out


def lowest_threshold(table: list[dict], precision: float) -> float | None:
    """The lowest threshold of a :func:`sweep` whose precision reaches ``precision``."""
    return next((r["threshold"] for r in table if r["precision"] >= precision), None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.score_threshold",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="an ove6d bench --out-dir (holding targets.csv)")
    parser.add_argument("--precision", type=float, default=0.95,
                        help="precision of 'ok' to reach (default: 0.95)")
    args = parser.parse_args(argv)
    path = Path(args.run_dir) / "targets.csv"
    if not path.is_file():
        print(f"score_threshold: error: {path} not found (run ove6d bench first)",
              file=sys.stderr)
        return 2
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for method in dict.fromkeys(r["method"] for r in rows):
        table = sweep([r for r in rows if r["method"] == method])
        print(f"\n{method} ({sum(r['method'] == method for r in rows)} targets)\n")
        print("| min_score | ok share % | precision % | recall % |\n| ---: | ---: | ---: | ---: |")
        for r in table:
            print(f"| {r['threshold']:.2f} | {100 * r['ok_share']:.1f} | "
                  f"{100 * r['precision']:.1f} | {100 * r['recall']:.1f} |")
        print(f"\nlowest min_score with precision >= {args.precision:.0%}: "
              f"{lowest_threshold(table, args.precision)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
