"""Benchmark: training throughput per network preset and triplet rendering rate.

    python -m ove6d.apps.train_throughput [--steps 5]

For each preset, images per second through a full training step (forward and backward of all
three losses, Adam) on a fixed batch of 8 objects × 12 views (192 crops), in fp32 and with
bfloat16 autocast; then batches per second of the MuJoCo triplet sampler at 64 px. Compare
ratios measured in one run: the machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ove6d.network import PRESETS, build_network, count_parameters
from ove6d.training.trainer import TrainConfig, compute_losses, training_objects
from ove6d.training.triplets import TripletSampler


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5, help="timed steps per measurement")
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], help="presets")
    args = parser.parse_args(argv)
    objects = training_objects(1)
    for name in args.presets:
        size = PRESETS[name].input_size
        sampler = TripletSampler(objects, size)
        batch = {k: torch.as_tensor(v) for k, v in
                 sampler.sample(np.random.default_rng(0)).to_arrays().items()}
        if name == "cpu":
            start = time.perf_counter()
            for k in range(args.steps):
                sampler.sample(np.random.default_rng(k))
            rate = args.steps / (time.perf_counter() - start)
            print(f"triplet rendering at {size} px: {rate:.2f} batches/s "
                  f"({2 * len(batch['anchors']) * rate:.0f} crops/s)")
        sampler.close()
        for bf16 in (False, True):
            model = build_network(name).to(memory_format=torch.channels_last)
            optimizer = torch.optim.Adam(model.parameters())
            config = TrainConfig(bf16=bf16)
            for i in range(args.steps + 1):
                if i == 1:  # the first step warms up kernels
                    start = time.perf_counter()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    losses = compute_losses(model, batch, config)
                optimizer.zero_grad()
                losses["loss"].backward()
                optimizer.step()
            rate = args.steps * 2 * len(batch["anchors"]) / (time.perf_counter() - start)
            print(f"{name:6s} ({count_parameters(model) / 1e6:.2f}M params, {size} px) "
                  f"{'bf16' if bf16 else 'fp32'}: {rate:7.1f} images/s")


if __name__ == "__main__":
    main()
