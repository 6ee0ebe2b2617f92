"""The benchmark's outputs: ``results.json``, ``targets.csv``, the plots and the terminal
table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ove6d.apps.clutter_bench.scoring import VISIBILITY_BINS


def write_outputs(out: Path, rows: list[dict], results: dict) -> None:
    """``results.json``, ``table.md`` (:func:`format_summary`, for the docs), ``targets.csv``,
    ``recall_vs_visibility.png`` and ``error_cdf.png``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "table.md").write_text(format_summary(results) + "\n")
    write_rows_csv(out / "targets.csv", rows)
    plot_recall_vs_visibility(out / "recall_vs_visibility.png", results)
    plot_error_cdfs(out / "error_cdf.png", rows, list(results["methods"]))


def write_rows_csv(path: Path, rows: list[dict]) -> None:
    """One row per dict, the columns those of the first (a header only without rows)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["scene"])
        writer.writeheader()
        writer.writerows(rows)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_recall_vs_visibility(path: Path, results: dict) -> None:
    """ADD(-S) recall per visible-fraction bin, one line per method, with binomial standard
    errors ``sqrt(p (1 - p) / n)`` as error bars and each bin's target count under it."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    centres = np.array([(lo + min(hi, 1.0)) / 2 for lo, hi in VISIBILITY_BINS])
    methods = list(results["methods"])
    for k, (m, agg) in enumerate(results["methods"].items()):
        bins = list(agg["bins"].values())
        p = np.array([b.get("add_recall", np.nan) for b in bins])
        n = np.array([max(b["targets"], 1) for b in bins])
        shift = 0.012 * (k - (len(methods) - 1) / 2)  # keep the error bars apart
        ax.errorbar(centres + shift, 100 * p, yerr=100 * np.sqrt(p * (1 - p) / n), fmt="o-",
                    capsize=3, label=m)
    counts = [b["targets"] for b in next(iter(results["methods"].values()))["bins"].values()]
    ax.set_xticks(centres, [f"{lo:.1f}-{min(hi, 1.0):.1f}\n{c} targets"
                            for (lo, hi), c in zip(VISIBILITY_BINS, counts)])
    ax.set(xlabel="visible fraction of the target", ylabel="ADD(-S) recall at 0.1·d (%)",
           title="Recall under occlusion (bars: binomial standard error)", ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_error_cdfs(path: Path, rows: list[dict], methods: list[str]) -> None:
    """Cumulative distributions of the rotation and translation errors per method."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for m in methods:
        for ax, key, limit in ((axes[0], "rotation_deg", 180), (axes[1], "translation_mm", 100)):
            values = np.sort(np.nan_to_num([r[key] for r in rows if r["method"] == m],
                                           nan=np.inf))
            if len(values):
                ax.plot(values, np.arange(1, len(values) + 1) / len(values), label=m)
                ax.set_xlim(0, limit)
    axes[0].set(xlabel="rotation error (°, symmetry-aware)", ylabel="fraction of targets")
    axes[1].set(xlabel="translation error (mm)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def format_summary(results: dict) -> str:
    """The terminal table: per method, all targets and those at least 30 % visible, then
    ADD(-S) and AR per visible-fraction bin."""
    lines = ["| method | targets | ADD(-S) | ≥30 % visible | AR | AR_VSD | AR_MSSD | AR_MSPD "
             "| rot ° | trans mm | ms median / mean / p90 / max |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for m, agg in results["methods"].items():
        a, v = agg["all"], agg["visible_0.3"]
        if not a.get("targets"):
            continue
        lines.append(f"| {m} | {a['targets']} | {100 * a['add_recall']:.1f} | "
                     f"{100 * v.get('add_recall', np.nan):.1f} | {100 * a['ar']:.1f} | "
                     f"{100 * a['ar_vsd']:.1f} | {100 * a['ar_mssd']:.1f} | "
                     f"{100 * a['ar_mspd']:.1f} | {a['rotation_median_deg']:.1f} | "
                     f"{a['translation_median_mm']:.1f} | {_times(a)} |")
    masks = results.get("masks")
    if masks:
        t = masks["segment_ms"]
        chosen = ("overlap with its true mask" if masks["identity"] == "overlap"
                  else "OVE6D's verification")
        lines += ["", f"Masks predicted by {masks['segmenter']} ({t['median']:.0f} / {t['mean']:.0f} / "
                  f"{t['p90']:.0f} ms median / mean / p90 a frame), each target's instance chosen "
                  f"by {chosen}: right instance for " + ", ".join(
                      f"{100 * r['correct']:.1f} % of {r['targets']} targets "
                      f"({100 * (r['correct_visible_0.3'] or 0):.1f} % at >= 30 % visible; {by})"
                      for by, r in masks["identity_rows"].items())]
    methods = [m for m, agg in results["methods"].items() if agg["all"].get("targets")]
    if methods:
        lines += ["", "Status ok (score >= min_score) — precision: share of ok answers that are "
                  "right (ADD(-S) < 0.1·d); recall: share of right answers that are ok: " + ", ".join(
                      f"{m} {100 * a['ok_precision']:.1f} / {100 * a['ok_recall']:.1f} %"
                      for m in methods for a in [results["methods"][m]["all"]])]
        first = results["methods"][methods[0]]["bins"]
        total = max(sum(b["targets"] for b in first.values()), 1)
        lines += ["", "Visible fractions of the targets: " + ", ".join(
            f"{label} {b['targets']} ({100 * b['targets'] / total:.0f} %)"
            for label, b in first.items())]
        lines += _bin_table(results, methods, "ADD(-S) recall / AR (%) per visible-fraction bin:",
                            lambda c: f"{100 * c['add_recall']:.0f} / {100 * c['ar']:.0f}")
        lines += _bin_table(results, methods, "Time per object (ms median / mean / p90 / max) per "
                            "visible-fraction bin:", _times)
        staged = [m for m in methods if results["methods"][m].get("stage_ms_mean")]
        if staged:
            lines += ["", "Mean ms per object by stage (where the mean goes): " + "; ".join(
                f"{m} " + ", ".join(f"{k} {v:.1f}" for k, v in
                                    results["methods"][m]["stage_ms_mean"].items() if k != "total")
                for m in staged)]
    return "\n".join(lines) + "\n"


def _bin_table(results: dict, methods: list[str], title: str, cell) -> list[str]:
    """A markdown table, one row per visible-fraction bin, one ``cell(summary)`` per method."""
    lines = ["", title, "", "| visible fraction | targets | " + " | ".join(methods) + " |",
             "| --- | ---: |" + " ---: |" * len(methods)]
    for label, b in results["methods"][methods[0]]["bins"].items():
        cells = [results["methods"][m]["bins"][label] for m in methods]
        lines.append(f"| {label} | {b['targets']} | " + " | ".join(
            cell(c) if c["targets"] else "—" for c in cells) + " |")
    return lines


def _times(summary: dict) -> str:
    return " / ".join(f"{summary[f'ms_{k}']:.0f}" for k in ("median", "mean", "p90", "max"))
