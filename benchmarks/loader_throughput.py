"""Can the data loader keep up with training? FloNaDataModule samples/s against what a step consumes, and the
training's own samples/s per loader-worker count and per process count.

    python benchmarks/loader_throughput.py [--root data/small] [--batches 30] [--workers 0 1 2]
    python benchmarks/loader_throughput.py --fit [--root data/small] [--workers 0 2] [--processes 1 2] [--tiny]

Iterates the training loader of ``+experiment=loc_gt`` (PNG decoding, crops, resizing, normalisation,
collation) for ``--batches`` batches with each number of loader workers and prints samples/s, next to
the samples/s that optimiser steps of the default model consume on the same machine in the same run
(fastest of ``--steps`` timed steps on a batch taken from that loader).

``--fit`` times whole trainings instead (``python -m flona.train``, a fresh process each, ``--fit-steps`` steps,
the first ``--warmup`` not timed, no validation or checkpoints in between): samples/s per loader-worker count
(``--workers``, one process), then per process count (``--processes``: ``trainer=ddp trainer.accelerator=cpu
trainer.devices=P``, gloo, each process ``data.batch_size`` samples a step and ``cores / P`` threads unless
``--threads``), counting the samples of every process. ``--tiny`` trains the test suite's tiny model at 32 px instead of the default one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import hydra
import torch
from lightning.pytorch.callbacks import Callback

from flona.config import compose

TINY = ["model.encoder.name=test_efficientnet", "model.d_model=64", "model.fusion.num_layers=1",
        "model.fusion.num_heads=2", "model.unet.down_dims=[16,32]", "model.unet.step_embed_dim=32",
        "data.image_size=32", "data.horizon=8"]


class StepTimer(Callback):
    """Times the optimiser steps after the first ``warmup``; rank 0 writes {"samples", "seconds"} to ``out``."""

    def __init__(self, out: str, warmup: int = 2):
        self.out, self.warmup = out, warmup
        self.start, self.end, self.samples = None, None, 0

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        now = time.perf_counter()
        if trainer.global_step == self.warmup:
            self.start = now
        elif trainer.global_step > self.warmup:
            self.samples += len(batch["distance"]) * trainer.world_size
            self.end = now

    def on_train_end(self, trainer, pl_module):
        if trainer.is_global_zero and self.start is not None and self.end is not None:
            Path(self.out).write_text(json.dumps({"samples": self.samples, "seconds": self.end - self.start}))


def fit_rate(root: str, overrides: list[str], steps: int, warmup: int, tmp: Path, threads: int) -> float:
    """Samples/s of ``python -m flona.train`` with ``overrides``, timed by ``StepTimer``."""
    out = tmp / f"fit_{time.monotonic_ns()}.json"
    cmd = [sys.executable, "-m", "flona.train", "+experiment=loc_gt", f"data.root={root}", *overrides,
           f"++trainer.max_steps={steps}", "trainer.max_epochs=1000", "+trainer.limit_val_batches=0",
           "+trainer.num_sanity_val_steps=0", "logger=none",
           "callbacks.checkpoint=null", "callbacks.last_checkpoint=null", "callbacks.progress=null",
           "+callbacks.step_timer._target_=loader_throughput.StepTimer", f"+callbacks.step_timer.out={out}",
           f"+callbacks.step_timer.warmup={warmup}", f"hydra.run.dir={tmp / out.stem}"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": str(threads)}
    run = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if run.returncode != 0 or not out.is_file():
        raise SystemExit(f"training failed:\n{run.stderr[-3000:]}")
    timed = json.loads(out.read_text())
    return timed["samples"] / timed["seconds"]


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


def fit_rates(args) -> None:
    cores = os.cpu_count() or 1
    model = TINY if args.tiny else []
    batch = [f"data.batch_size={args.batch_size}"] if args.batch_size else []
    common = [*model, *batch, f"data.segments_per_episode={args.segments}"]
    print(f"dataset {args.root}, {'tiny' if args.tiny else 'default'} model, {args.fit_steps} steps "
          f"({args.warmup} not timed), {cores} cores")
    with tempfile.TemporaryDirectory() as tmp:
        base = None
        for w in args.workers:
            threads = args.threads or cores
            rate = fit_rate(args.root, [*common, f"data.num_workers={w}"], args.fit_steps, args.warmup, Path(tmp),
                            threads)
            base = base or rate
            print(f"training, 1 process ({threads} thread(s)), {w} loader worker(s): {rate:.1f} samples/s "
                  f"({rate / base:.2f}x)")
        base = None
        for p in args.processes:
            threads = args.threads or max(1, cores // p)
            rate = fit_rate(args.root, [*common, f"data.num_workers={args.processes_workers}", "trainer=ddp",
                                        "trainer.accelerator=cpu", f"trainer.devices={p}"],
                            args.fit_steps, args.warmup, Path(tmp), threads)
            base = base or rate
            print(f"training, {p} DDP process(es) (gloo, {threads} thread(s) each, {args.processes_workers} loader "
                  f"workers each): {rate:.1f} samples/s ({rate / base:.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/small")
    parser.add_argument("--batches", type=int, default=30)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--fit", action="store_true", help="time whole trainings (per worker and process count)")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2], help="--fit: DDP process counts")
    parser.add_argument("--processes-workers", type=int, default=0, help="--fit: loader workers per DDP process")
    parser.add_argument("--fit-steps", type=int, default=12)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--segments", type=int, default=8,
                        help="data.segments_per_episode (samples per episode and epoch; more for a small world)")
    parser.add_argument("--batch-size", type=int, default=None, help="--fit: data.batch_size (per process)")
    parser.add_argument("--tiny", action="store_true", help="--fit: the tests' tiny model at 32 px")
    parser.add_argument("--threads", type=int, default=None,
                        help="--fit: torch threads per process (default: the cores shared out between the processes)")
    args = parser.parse_args()
    if args.fit:
        return fit_rates(args)
    cfg = compose("train", ["+experiment=loc_gt", f"data.root={args.root}",
                            f"data.segments_per_episode={args.segments}"])
    print(f"dataset {args.root}, batch {cfg.data.batch_size}, {cfg.data.image_size} px, "
          f"torch threads {torch.get_num_threads()}")
    for w in args.workers:
        print(f"loader, {w} worker(s): {loader_rate(cfg, w, args.batches):.0f} samples/s")
    print(f"training step of the default model consumes: {step_rate(cfg, args.steps):.0f} samples/s")


if __name__ == "__main__":
    main()
