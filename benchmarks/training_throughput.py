"""FloDiff training throughput on this machine: the tuned path next to a plain baseline of the same model.

    python benchmarks/training_throughput.py [--steps 3] [--warmup 1] [--batches 32 64] [--models default paper]

Models: ``default`` is the Loc-FloDiff of ``+experiment=loc_gt`` with the default data config,
``default64`` the same at 64 px, ``paper`` EfficientNet-B0 encoders at 96 px. For each model and batch
size, one optimiser step (forward, backward, AdamW) on synthetic batches in the training contract is
timed (the fastest of the timed steps, and their median) for the plain path (fp32, channels-first,
per-tensor AdamW, no compile) and the tuned path (the config's channels-last encoders and fused
AdamW), each in a fresh process so that its peak resident memory (getrusage maxrss) is its own.
Prints seconds per step, samples/s (of the fastest step), peak RSS and the tuned/plain ratio."""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import statistics
import time

# Overrides of conf/train.yaml (what ``python -m flona.train`` builds), per model.
MODELS = {"default": [], "default64": ["data.image_size=64"],
          "paper": ["model.encoder.name=efficientnet_b0", "data.image_size=96"]}


def synthetic_batch(b: int, size: int, context: int, horizon: int):
    import torch

    g = torch.Generator().manual_seed(0)
    position = torch.rand(b, 2, generator=g) * 8 - 4
    yaw = torch.rand(b, generator=g) * 6.28 - 3.14
    waypoints = torch.cumsum(torch.tensor([0.045, 0.0]).expand(b, horizon, 2), dim=1)
    return dict(obs_images=torch.randn(b, context + 1, 3, size, size, generator=g),
                floor_plan=torch.randn(b, 3, size, size, generator=g), position=position, yaw=yaw,
                heading_point=position + 0.27 * torch.stack([yaw.cos(), yaw.sin()], -1),
                goal=torch.rand(b, 2, generator=g) * 8 - 4, waypoints=waypoints,
                distance=torch.rand(b, generator=g) * 100, goal_vector=torch.rand(b, 3, generator=g) * 2 - 1,
                route=torch.rand(b, 8, 2, generator=g) * 2 - 1)


def measure(model: str, batch_size: int, tuned: bool, steps: int, warmup: int, threads: int, queue) -> None:
    """Runs in a child process: times ``steps`` optimiser steps after ``warmup`` ones, reports to ``queue``."""
    import torch
    from hydra.utils import instantiate

    from flona.config import compose

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    # the learning-rate schedule does not change a step's cost; a constant one needs no Trainer
    overrides = ["+experiment=loc_gt", "model.lr_scheduler.name=constant", *MODELS[model]]
    if not tuned:
        overrides += ["model.encoder.channels_last=false", "model.optimizer.fused=false"]
    cfg = compose("train", overrides)
    policy = instantiate(cfg.model).train()
    optimizer = policy.configure_optimizers()
    batch = synthetic_batch(batch_size, policy.image_size, policy.context_size, policy.horizon)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    times = []
    for _ in range(warmup + steps):
        start = time.perf_counter()
        loss, _ = policy(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    timed = times[warmup:]
    seconds = min(timed)  # the machine is shared: the fastest step is the code's own speed
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    queue.put(dict(params=sum(p.numel() for p in policy.net.parameters()), step_s=seconds,
                   median_s=statistics.median(timed),
                   samples_s=batch_size / seconds, peak_mib=peak / 1024, train_mib=(peak - rss_before) / 1024,
                   threads=torch.get_num_threads(), encoder=cfg.model.encoder.name, size=cfg.model.image_size))


def run(model: str, batch_size: int, tuned: bool, args) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=measure, args=(model, batch_size, tuned, args.steps, args.warmup, args.threads, queue))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=1, help="untimed steps first (kernel set-up)")
    parser.add_argument("--batches", type=int, nargs="+", default=[32, 64])
    parser.add_argument("--models", nargs="+", default=["default", "paper"], choices=list(MODELS))
    parser.add_argument("--threads", type=int, default=0, help="intra-op threads (0: torch's default)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    header = (f"{'model':9} {'encoder':22} {'params':>7} {'px':>3} {'batch':>5} {'path':6} {'step s':>7} "
              f"{'median':>7} {'samples/s':>9} {'peak MiB':>8} {'+train MiB':>10} {'tuned/plain':>11}")
    print(header)
    print("-" * len(header))
    for model in args.models:
        for b in args.batches:
            plain = run(model, b, False, args)
            tuned = run(model, b, True, args)
            for path, r in (("plain", plain), ("tuned", tuned)):
                ratio = f"{tuned['samples_s'] / plain['samples_s']:.2f}x" if path == "tuned" else ""
                print(f"{model:9} {r['encoder']:22} {r['params'] / 1e6:6.1f}M {r['size']:>3} {b:>5} {path:6} "
                      f"{r['step_s']:7.2f} {r['median_s']:7.2f} {r['samples_s']:9.1f} {r['peak_mib']:8.0f} "
                      f"{r['train_mib']:10.0f} {ratio:>11}", flush=True)
    print(f"(plain: fp32, channels-first, per-tensor AdamW, no compile; tuned: channels-last, fused AdamW; "
          f"{plain['threads']} threads; peak = max RSS of the measuring process, +train = its growth during "
          f"the steps; total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
