"""Ablation of the cascade's sizes on the clutter benchmark: codebook viewpoints N, retrieved
viewpoints K and verified hypotheses P, one varied at a time around the paper's (4000, 50, 5),
on the same seeded scenes (``ove6d.apps.clutter_bench``), OVE6D without ICP — the shape of the paper's
supplementary tables.

``python -m ove6d.apps.ablation`` prints the tables and writes them to ``OUT_DIR/ablation.md``
(and ``results.json`` per run under ``--out-dir``); ``--doc docs/ablation.md`` also writes
them there. Codebooks for each N go to their own database under ``--db-root``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.run import run_bench
from ove6d.apps.reports import command_line, write_report

GRID = {"views": (1000, 2000, 4000, 8000, 16000), "topk": (1, 10, 30, 50, 100),
        "top_p": (1, 3, 5, 10, 20)}
LABELS = {"views": "N (codebook viewpoints)", "topk": "K (retrieved)", "top_p": "P (verified)"}


def run_ablation(base: BenchConfig, db_root: str, parameters: tuple[str, ...]) -> str:
    """Run every grid value of ``parameters``; return the markdown tables. The cascade keeps
    exactly P hypotheses here (``top_p_more=0``), so that P means what it does in the paper."""
    sections = []
    for parameter in parameters:
        lines = [f"### {LABELS[parameter]}", "",
                 "| value | targets | ADD(-S) recall | ≥30 % visible | AR_MSSD | rotation median ° "
                 "| ms per object |", "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for value in GRID[parameter]:
            estimator, views = replace(base.estimator, top_p_more=0), base.views
            if parameter == "views":
                views = value
            elif parameter == "topk":  # P ≤ K
                estimator = replace(estimator, topk=value, top_p=min(estimator.top_p, value))
            else:
                estimator = replace(estimator, top_p=value)
            config = replace(base, views=views, estimator=estimator,
                             db_dir=str(Path(db_root) / f"n{views}"),
                             out_dir=str(Path(base.out_dir) / f"{parameter}-{value}"))
            a = run_bench(config)["methods"]["ove6d"]
            s, v = a["all"], a["visible_0.3"]
            lines.append(f"| {value} | {s['targets']} | {100 * s['add_recall']:.1f} | "
                         f"{100 * v['add_recall']:.1f} | {100 * s['ar_mssd']:.1f} | "
                         f"{s['rotation_median_deg']:.1f} | {s['ms_median']:.0f} |")
        sections.append("\n".join(lines))
    return "\n\n".join(sections) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.ablation", description=__doc__)
    parser.add_argument("--parameters", nargs="+", choices=list(GRID), default=list(GRID))
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--per-family", type=int, default=1, help="test objects per family")
    parser.add_argument("--db-root", default="outputs/ablation/codebooks")
    parser.add_argument("--out-dir", default="outputs/ablation")
    parser.add_argument("--doc", default="", help="also write the tables to this file "
                        "(the published ones are docs/ablation.md)")
    args = parser.parse_args(argv)
    base = BenchConfig(out_dir=args.out_dir, scenes=args.scenes, per_family=args.per_family,
                       methods=("ove6d",), overlays=0)
    tables = run_ablation(base, args.db_root, tuple(args.parameters))
    command = command_line("ove6d.apps.ablation", argv)
    text = (f"# Ablation of N, K and P on the clutter benchmark\n\n"
            f"{args.scenes} seeded clutter scenes of 6-10 test-split objects ({args.per_family} "
            f"per family), GT visible masks, no depth noise, targets at least 10 % visible, "
            f"OVE6D without ICP; one size varied at a time around N=4000, K=50, P=5 (P is "
            f"capped at K). Made by:\n\n```text\n{command}\n```\n\n{tables}")
    write_report(text, args.out_dir, "ablation.md", args.doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
