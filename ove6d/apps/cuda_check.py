"""End-to-end check of the GPU path: ``python -m ove6d.apps.cuda_check``.

For a machine with a CUDA GPU (the tests and CI run on the CPU). In one process, on the same
inputs, the device under check (``--device``, ``cuda``) beside the CPU:

1. one N = ``--views`` codebook of a test-split object built on each: build time, and the
   embeddings compared row by row (cosine similarity, at least ``--min-cosine``);
2. ``ove6d bench`` on ``--scenes`` light scenes with OVE6D and OVE6D+ICP on each (codebooks in
   ``--out-dir``): ADD(-S) recall (within ``--max-recall-gap`` points of the CPU's) and time
   per object, median and mean;
3. ``--steps`` training steps of the ``cpu`` preset on the device: steps and images per second
   (batches rendered in the trainer's process).

Prints a table, writes ``results.json`` in ``--out-dir`` and exits 1 when the device's answers
disagree with the CPU's (2 for a device torch cannot see). Sized for a short loan of a GPU
machine: the defaults take a few minutes of a 16-core machine, most of it the CPU's bench.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.run import run_bench
from ove6d.codebook import build_codebook
from ove6d.devices import DEVICE_NAMES, resolve_device
from ove6d.objects.library import make_object
from ove6d.pretrained import load_pretrained
from ove6d.training.trainer import TrainConfig, train
from ove6d.training.triplets import TripletConfig


def check_codebook(device: str, views: int) -> dict:
    """One codebook built on the CPU and on ``device``: seconds each and the smallest cosine
    similarity between the two embeddings of a view."""
    obj = make_object("mug", 9)
    out = {}
    embeddings = {}
    for name in ("cpu", device):
        network = load_pretrained().to(resolve_device(name))
        start = time.perf_counter()
        embeddings[name] = build_codebook(network, obj, views).embeddings
        out[f"{name}_s"] = time.perf_counter() - start
    cpu, other = embeddings["cpu"], embeddings[device]
    out["min_cosine"] = float(np.min(np.sum(cpu * other, axis=1)
                                     / np.linalg.norm(cpu, axis=1)
                                     / np.linalg.norm(other, axis=1)))
    return out


def check_bench(device: str, scenes: int, views: int, out_dir: Path, per_family: int = 0
                ) -> dict:
    """The light bench on ``scenes`` scenes, on the CPU and on ``device``: ADD(-S) recall and
    time per object of each OVE6D method."""
    out = {}
    for name in ("cpu", device):
        config = BenchConfig(out_dir=str(out_dir / f"bench-{name}"),
                             db_dir=str(out_dir / f"codebooks-{name}"), scenes=scenes,
                             views=views, per_family=per_family, methods=("ove6d", "ove6d+icp"),
                             overlays=0, device=name)
        start = time.perf_counter()
        results = run_bench(config)
        out[f"{name}_s"] = time.perf_counter() - start
        for method, summary in results["methods"].items():
            every = summary["all"]
            out[f"{name}_{method}"] = {"add_recall": every["add_recall"],
                                       "ms_median": every["ms_median"],
                                       "ms_mean": every["ms_mean"]}
    out["targets"] = results["targets"]
    return out


def check_training(device: str, steps: int, out_dir: Path,
                   triplets: TripletConfig | None = None, preset: str = "cpu") -> dict:
    """``steps`` steps of the network ``preset`` on ``device`` (fp32, batches of ``triplets``
    rendered in this process): seconds and the last logged images per second."""
    run = out_dir / f"train-{device}"
    config = TrainConfig(out_dir=str(run), steps=steps, preset=preset, device=device,
                         bf16=False, workers=0,
                         per_family=2, log_every=max(1, steps // 5), val_every=10 * steps,
                         checkpoint_minutes=60.0)
    start = time.perf_counter()
    train(config, triplets or TripletConfig())
    rows = list(csv.DictReader(open(run / "train_log.csv")))
    return {"seconds": time.perf_counter() - start, "steps": int(rows[-1]["step"]),
            "images_per_s": float(rows[-1]["images_per_s"]),
            "loss_finite": all(np.isfinite(float(r["loss"])) for r in rows)}


def verdict(results: dict, device: str, min_cosine: float, max_recall_gap: float) -> list[str]:
    """What disagrees (empty: the device's path checks out)."""
    problems = []
    if results["codebook"]["min_cosine"] < min_cosine:
        problems.append(f"codebook embeddings differ: cosine {results['codebook']['min_cosine']:.5f}"
                        f" < {min_cosine}")
    bench = results["bench"]
    for method in ("ove6d", "ove6d+icp"):
        gap = 100 * abs(bench[f"{device}_{method}"]["add_recall"]
                        - bench[f"cpu_{method}"]["add_recall"])
        if gap > max_recall_gap:
            problems.append(f"{method}: ADD(-S) recall {gap:.1f} points from the CPU's")
    training = results["training"]
    if training["steps"] < 1 or not training["loss_finite"]:
        problems.append("training: no step logged, or a loss that is not finite")
    return problems


def format_table(results: dict, device: str) -> str:
    codebook, bench, training = results["codebook"], results["bench"], results["training"]
    lines = ["| check | cpu | " + device + " |", "| --- | ---: | ---: |",
             f"| codebook build, s | {codebook['cpu_s']:.2f} | {codebook[f'{device}_s']:.2f} |",
             f"| codebook embeddings, least cosine | 1 | {codebook['min_cosine']:.5f} |"]
    for method in ("ove6d", "ove6d+icp"):
        a, b = bench[f"cpu_{method}"], bench[f"{device}_{method}"]
        lines.append(f"| bench {method}: ADD(-S) % | {100 * a['add_recall']:.1f} | "
                     f"{100 * b['add_recall']:.1f} |")
        lines.append(f"| bench {method}: ms median / mean | {a['ms_median']:.0f} / "
                     f"{a['ms_mean']:.0f} | {b['ms_median']:.0f} / {b['ms_mean']:.0f} |")
    lines.append(f"| training ({training['steps']} steps): images/s | — | "
                 f"{training['images_per_s']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.cuda_check",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda", choices=DEVICE_NAMES,
                        help="device under check, beside the CPU")
    parser.add_argument("--views", type=int, default=4000, help="codebook viewpoints N")
    parser.add_argument("--scenes", type=int, default=10, help="light bench scenes")
    parser.add_argument("--steps", type=int, default=50, help="training steps")
    parser.add_argument("--min-cosine", type=float, default=0.999,
                        help="least cosine similarity of a view's two embeddings")
    parser.add_argument("--max-recall-gap", type=float, default=2.0,
                        help="most ADD(-S) points between the device's bench and the CPU's")
    parser.add_argument("--out-dir", default="outputs/cuda-check", help="output folder")
    args = parser.parse_args(argv)
    if min(args.views, args.scenes, args.steps) < 1:
        parser.error("--views, --scenes and --steps must be >= 1")
    try:
        device = resolve_device(args.device).type
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {"device": device, "codebook": check_codebook(device, args.views),
               "bench": check_bench(device, args.scenes, args.views, out),
               "training": check_training(device, args.steps, out)}
    problems = verdict(results, device, args.min_cosine, args.max_recall_gap)
    results["problems"] = problems
    (out / "results.json").write_text(json.dumps(results, indent=1))
    print(format_table(results, device))
    for problem in problems:
        print(f"FAILED: {problem}")
    print("ok" if not problems else "FAILED", f"(results in {out / 'results.json'})")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())

