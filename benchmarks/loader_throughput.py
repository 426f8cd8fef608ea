"""Can the data loader keep up with training? FloNaDataModule samples/s against what a step consumes.

    python benchmarks/loader_throughput.py [--root data/small] [--batches 30] [--workers 0 1 2]

Iterates the training loader of ``+experiment=loc_gt`` (PNG decoding, crops, resizing, normalisation,
collation) for ``--batches`` batches with each number of loader workers and prints samples/s, next to
the samples/s that optimiser steps of the default model consume on the same machine in the same run
(fastest of ``--steps`` timed steps on a batch taken from that loader).
"""

from __future__ import annotations

import argparse
import time

import hydra
import torch

from flona.config import compose


def loader_rate(cfg, workers: int, batches: int) -> float:
    cfg.data.num_workers = workers
    dm = hydra.utils.instantiate(cfg.data)
    dm.setup()
    it = iter(dm.train_dataloader())
    next(it)  # worker start-up is not throughput
    t, n = time.perf_counter(), 0
    for _ in range(batches):
        n += len(next(it)["distance"])
    return n / (time.perf_counter() - t)


def step_rate(cfg, steps: int) -> float:
    cfg.data.num_workers = 0
    dm = hydra.utils.instantiate(cfg.data)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    model = hydra.utils.instantiate(cfg.model)
    o = cfg.model.optimizer  # the recipe's optimiser; its schedule needs a trainer and changes no step's cost
    opt = torch.optim.AdamW(model.net.parameters(), lr=o.lr, weight_decay=o.weight_decay, fused=o.fused)
    best = float("inf")
    for i in range(steps + 1):
        t = time.perf_counter()
        loss, _ = model(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first step sets up kernels
            best = min(best, time.perf_counter() - t)
    return len(batch["distance"]) / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/small")
    parser.add_argument("--batches", type=int, default=30)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    cfg = compose("train", ["+experiment=loc_gt", f"data.root={args.root}"])
    print(f"dataset {args.root}, batch {cfg.data.batch_size}, {cfg.data.image_size} px, "
          f"torch threads {torch.get_num_threads()}")
    for w in args.workers:
        print(f"loader, {w} worker(s): {loader_rate(cfg, w, args.batches):.0f} samples/s")
    print(f"training step of the default model consumes: {step_rate(cfg, args.steps):.0f} samples/s")


if __name__ == "__main__":
    main()
