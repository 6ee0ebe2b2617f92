"""``ove6d seg-eval``: instance segmentation from depth scored as UOIS does, the learned
segmenter beside the classical peer, on the bench's seeded clutter frames.

For each clutter preset, the frames are those ``ove6d bench --clutter PRESET --seed S`` draws
(same scenes, same sensor noise). Objects under ``min_visible`` are an ignore region: their
pixels count for neither the truth nor the prediction. Per method: Overlap and Boundary P/R/F
(mean over frames), the share of objects with Overlap F > 0.75, the same per visible-fraction
bin with target counts, and time per frame. Writes ``results.json``, ``table.md`` and
``segmentation_<preset>.png`` (depth, truth and each method's instances, side by side).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from envs.scene import ClutterLevel
from envs.sensor import DepthNoiseLevel
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.frames import object_pool, sim_scene_frames
from ove6d.apps.clutter_bench.scoring import VISIBILITY_BINS
from ove6d.config import check_fields
from ove6d.files import write_atomically
from ove6d.segmentation.classical import segment_classical
from ove6d.segmentation.depth_regions import DepthRegionConfig
from ove6d.segmentation.metrics import DETECTED_F, segmentation_scores
from ove6d.segmentation.planes import SupportConfig
from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER, InstanceSegmenter

SegMethod = Literal["learned", "learned-planes-kept", "learned-uncut", "classical"]
"""``learned-planes-kept``: the segmenter without clearing the support planes' pixels
(``SupportConfig(clearance_m=0)``); ``learned-uncut``: without deciding instances between depth
jumps (``DepthRegionConfig(cut_at_jumps=False)``): what each step buys."""
VARIANTS = {"learned": {},
            "learned-planes-kept": {"support": SupportConfig(clearance_m=0.0)},
            "learned-uncut": {"regions": DepthRegionConfig(cut_at_jumps=False)}}
"""The learned methods' :class:`InstanceSegmenter` settings."""
OVERALL = ("overlap_p", "overlap_r", "overlap_f", "boundary_p", "boundary_r", "boundary_f")


@dataclass(frozen=True)
class SegEvalConfig:
    out_dir: str = field(default="outputs/seg-eval", metadata={"help": "output folder"})
    objects: str = field(default="test", metadata={
        "help": "test, heldout, or a folder of mesh files (see --units)"})
    units: Literal["m", "cm", "mm"] = field(default="mm", metadata={
        "help": "units of the mesh files in a folder"})
    clutters: tuple[ClutterLevel, ...] = field(default=("light", "dense", "bin"), metadata={
        "help": "clutter presets"})
    scenes: int = field(default=30, metadata={"help": "scenes per preset"})
    seed: int = field(default=0, metadata={"help": "seed of the scenes (as ove6d bench's)"})
    depth_noise: DepthNoiseLevel = field(default="none", metadata={"help": "depth noise level"})
    min_visible: float = field(default=0.1, metadata={
        "help": "objects less visible are an ignore region"})
    weights: str = field(default=DEFAULT_SEGMENTER, metadata={
        "help": "segmenter weights: shipped name or .safetensors file"})
    methods: tuple[SegMethod, ...] = field(default=("learned", "classical"), metadata={
        "help": "segmentation methods (learned-planes-kept: the segmenter without clearing "
                "the table's and walls' pixels; learned-uncut: without deciding instances "
                "between depth jumps)"})
    pictures: int = field(default=3, metadata={"help": "frames drawn per preset"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.scenes < 1 or not self.clutters or not self.methods:
            raise ValueError("need scenes >= 1, a clutter preset and a method")

    def bench(self, clutter: str) -> BenchConfig:
        """The bench settings whose frames this evaluation scores."""
        return BenchConfig(objects=self.objects, units=self.units, clutter=clutter,
                           scenes=self.scenes, seed=self.seed, depth_noise=self.depth_noise,
                           min_visible=self.min_visible)


def evaluate(config: SegEvalConfig) -> dict:
    """Score every method on every preset's frames; returns (and writes) the results."""
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    segmenters = {m: InstanceSegmenter(config.weights, **VARIANTS[m])
                  for m in config.methods if m != "classical"}
    start = time.perf_counter()
    results = {"config": asdict(config), "presets": {}}
    for clutter in config.clutters:
        bench = config.bench(clutter)
        rows = {m: {"frames": [], "objects": [], "ms": [], "stages": []} for m in config.methods}
        drawn = []
        frames = sim_scene_frames(bench, object_pool(bench))
        for s, _, frame, depth, _ in tqdm(frames, total=config.scenes, desc=f"seg-eval {clutter}",
                                          unit="frame"):
            truth, ignore = _truth(frame.labels, frame.visible_fraction, config.min_visible)
            predictions = {}
            for method in config.methods:
                t0 = time.perf_counter()
                if method == "classical":
                    predicted = segment_classical(depth, frame.camera)
                else:
                    segmentation = segmenters[method].segment(depth, frame.camera)
                    predicted = segmentation.labels
                    rows[method]["stages"].append(segmentation.timings_ms)
                rows[method]["ms"].append(1e3 * (time.perf_counter() - t0))
                predicted = np.where(ignore, 0, predicted)
                scores = segmentation_scores(predicted, truth)
                rows[method]["frames"].append({k: float(scores[k]) for k in OVERALL})
                visible = frame.visible_fraction[scores["true_ids"] - 1]
                rows[method]["objects"] += [(float(v), float(f))
                                            for v, f in zip(visible, scores["object_f"])]
                predictions[method] = predicted
            if len(drawn) < config.pictures:
                drawn.append((s, depth, truth, predictions))
        results["presets"][clutter] = {m: _summary(r) for m, r in rows.items()}
        if drawn:
            _draw(drawn, out / f"segmentation_{clutter}.png")
    results["seconds"] = time.perf_counter() - start
    write_atomically(out / "results.json",
                     lambda p: Path(p).write_text(json.dumps(results, indent=2)))
    write_atomically(out / "table.md", lambda p: Path(p).write_text(format_table(results)))
    return results


def _truth(labels: np.ndarray, visible: np.ndarray, min_visible: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """True labels of the objects at least ``min_visible`` visible, and the ignore region."""
    seen = np.concatenate([[False], visible >= min_visible])
    keep = seen[labels]
    return np.where(keep, labels, 0).astype(np.int32), (labels > 0) & ~keep


def _summary(rows: dict) -> dict:
    frames = rows["frames"]
    objects = np.array(rows["objects"], dtype=np.float64).reshape(-1, 2)
    ms = np.array(rows["ms"])
    summary = {k: float(np.mean([f[k] for f in frames])) for k in OVERALL}
    summary["objects"] = len(objects)
    summary["detected_share"] = float(np.mean(objects[:, 1] > DETECTED_F)) if len(objects) else 0.0
    summary["bins"] = []
    for lo, hi in VISIBILITY_BINS:
        inside = objects[(objects[:, 0] >= lo) & (objects[:, 0] < hi)]
        summary["bins"].append({
            "visible": [lo, hi], "objects": len(inside),
            "mean_f": float(inside[:, 1].mean()) if len(inside) else None,
            "detected_share": float(np.mean(inside[:, 1] > DETECTED_F)) if len(inside) else None})
    summary["ms"] = {"median": float(np.median(ms)), "mean": float(ms.mean()),
                     "p90": float(np.percentile(ms, 90)), "max": float(ms.max())}
    stages = sorted({k for t in rows["stages"] for k in t})
    summary["stage_ms"] = {k: {"median": float(np.median([t.get(k, 0.0) for t in rows["stages"]])),
                               "mean": float(np.mean([t.get(k, 0.0) for t in rows["stages"]]))}
                           for k in stages}
    return summary


def format_table(results: dict) -> str:
    """Markdown: overall UOIS metrics and time, then the detected share per visible bin."""
    lines = ["| preset | method | frames | objects | Overlap P / R / F | Boundary P / R / F | "
             "F > 0.75 | ms median / mean / p90 |", "| --- | --- | ---: | ---: | ---: | ---: | "
             "---: | ---: |"]
    frames = results["config"]["scenes"]
    for clutter, methods in results["presets"].items():
        for method, s in methods.items():
            t = s["ms"]
            lines.append(
                f"| {clutter} | {method} | {frames} | {s['objects']} | "
                f"{100 * s['overlap_p']:.1f} / {100 * s['overlap_r']:.1f} / "
                f"{100 * s['overlap_f']:.1f} | {100 * s['boundary_p']:.1f} / "
                f"{100 * s['boundary_r']:.1f} / {100 * s['boundary_f']:.1f} | "
                f"{100 * s['detected_share']:.1f} % | {t['median']:.0f} / {t['mean']:.0f} / "
                f"{t['p90']:.0f} |")
    staged = [(clutter, method, s["stage_ms"]) for clutter, methods in results["presets"].items()
              for method, s in methods.items() if s.get("stage_ms")]
    if staged:
        lines += ["", "Time per stage, ms median / mean:", ""]
        lines += [f"- {clutter}, {method}: " + ", ".join(
            f"{k} {v['median']:.0f} / {v['mean']:.0f}" for k, v in stages.items())
            for clutter, method, stages in staged]
    any_preset = next(iter(results["presets"].values()))
    bins = [b["visible"] for b in next(iter(any_preset.values()))["bins"]]
    head = " | ".join(f"{lo:.1f}–{min(hi, 1.0):.1f}" for lo, hi in bins)
    lines += ["", "Objects with Overlap F > 0.75 per visible fraction (objects):", "",
              f"| preset | method | {head} |", "| --- | --- |" + " ---: |" * len(bins)]
    for clutter, methods in results["presets"].items():
        for method, s in methods.items():
            cells = " | ".join("—" if b["detected_share"] is None else
                               f"{100 * b['detected_share']:.0f} % ({b['objects']})"
                               for b in s["bins"])
            lines.append(f"| {clutter} | {method} | {cells} |")
    return "\n".join(lines) + "\n"


def _draw(drawn: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(drawn[0][3])
    columns = 2 + len(methods)
    fig, axes = plt.subplots(len(drawn), columns, figsize=(3.2 * columns, 2.5 * len(drawn)),
                             squeeze=False)
    for row, (s, depth, truth, predictions) in zip(axes, drawn):
        shown = np.where(depth > 0, depth, np.nan)
        row[0].imshow(shown, cmap="viridis")
        row[0].set_title(f"scene {s}: depth", fontsize=9)
        panels = [("truth", truth)] + [(m, predictions[m]) for m in methods]
        for ax, (title, labels) in zip(row[1:], panels):
            ax.imshow(_colour(labels), interpolation="nearest")
            scores = "" if title == "truth" else \
                f" F {100 * segmentation_scores(labels, truth)['overlap_f']:.0f}"
            ax.set_title(f"{title}: {len(np.unique(labels)) - 1} instances{scores}", fontsize=9)
        for ax in row:
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _colour(labels: np.ndarray) -> np.ndarray:
    palette = np.random.default_rng(7).uniform(0.25, 1.0, size=(int(labels.max()) + 1, 3))
    palette[0] = 0.0
    return palette[labels]
