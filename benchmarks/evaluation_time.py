"""Evaluation time: a Loc-FloDiff checkpoint's default evaluation against the re-planning it replaced.

    python benchmarks/evaluation_time.py --ckpt <loc_gt run>/checkpoints/last.ckpt [--root data/small]
                                         [--episodes 240] [--settings reencode ddpm3 ddpm3_2] [--workers 0 2]
                                         [--sensor <obstacle_depth run>/checkpoints/last.ckpt]

Runs ``flona.evaluate`` (+experiment=loc_gt, GT pose, paper protocol, seed 0, bump memory) on the same first
``--episodes`` test episodes in each setting and prints the wall time, episodes per minute, the speed-up over
the first setting, and SR [95 %] / SPL at tau_c = 50, tau_d = 0.3 m:

- ``reencode``: every plan encodes its C+1 frames and the floor plan again (the policy's image inputs, as the
  agent did before it kept tokens), DDPM in 10 steps, 8 samples per plan (the evaluation before);
- ``reencode2``: the same with 2 samples per plan (not run unless named);
- ``ddpm10``: the agent keeps frame and floor-plan tokens; DDPM in 10 steps, 8 samples per plan;
- ``ddpm3``: the same with DDPM in 3 of its 10 steps (t = 6, 3, 0: the default recipe's sampler);
- ``ddpm3_2``: the same with 2 samples per plan (the default evaluation of the default recipe);
- ``ddim3``: DDIM in 3 steps (not run unless named);
- ``sensor``: ``ddpm3`` with the obstacle sensor ``--sensor`` reading every plan's frame, radius 0.4 m, looking
  first at 45 deg and a bump weighing 500 (the camera recipe of docs/evaluation.md; not run unless named).

Each setting runs once per ``--workers`` count (``evaluation.workers``: simulation worker processes, 0: in
this process; the trajectories do not depend on it) and writes a full run dir (under a temporary folder,
removed after). Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import flona.evaluate as evaluate_module
from flona.config import compose
from flona.evaluation.agents import FloDiffAgent

SETTINGS = {
    "reencode2": ["evaluation.sampler=ddpm", "evaluation.diffusion_steps=10", "evaluation.num_samples=2"],
    "reencode": ["evaluation.sampler=ddpm", "evaluation.diffusion_steps=10", "evaluation.num_samples=8"],
    "ddpm10": ["evaluation.sampler=ddpm", "evaluation.diffusion_steps=10", "evaluation.num_samples=8"],
    "ddpm3": ["evaluation.sampler=ddpm", "evaluation.diffusion_steps=3", "evaluation.num_samples=8"],
    "ddpm3_2": ["evaluation.sampler=ddpm", "evaluation.diffusion_steps=3", "evaluation.num_samples=2"],
    "ddim3": ["evaluation.sampler=ddim", "evaluation.diffusion_steps=3", "evaluation.num_samples=8"],
}
SETTINGS["sensor"] = [*SETTINGS["ddpm3"], "evaluation.obstacles.sensor=network", "evaluation.obstacles.radius=0.4",
                      "evaluation.look_first_view=45", "evaluation.bump_weight=500"]


class ReencodingAgent(FloDiffAgent):
    """The FloDiff agent encoding every frame and the floor plan at every plan (``obs_images`` and
    ``floor_plan`` in the batch instead of the kept tokens); the same route memory and route cue."""

    @classmethod
    def like(cls, agent: FloDiffAgent) -> "ReencodingAgent":
        m = agent.memory
        return cls(agent.policy, agent.context_size, agent.image_size, agent.num_samples, agent.device,
                   agent.policy_batch_size, agent.restart_after_turn, m.radius, m.weight, m.sensor)

    def batch(self, observations):
        import torch

        rows = []
        for o, grid in zip(observations, self.memory.route_grids(observations)):
            frames = [self.inputs.frame(image) for image in [*o.recent_frames, o.image][-(self.context_size + 1):]]
            frames = [frames[0]] * (self.context_size + 1 - len(frames)) + frames  # the oldest repeated
            rows.append({"obs_images": np.stack(frames),
                         **self.inputs.without_frames(o.scene, o.floor_plan, o.map_frame, o.position, o.yaw, o.goal,
                                                      route_grid=grid)})
        return {key: torch.from_numpy(np.stack([r[key] for r in rows])) for key in rows[0]}


def run(setting: str, workers: int, ckpt: str, root: str, episodes: int, out: Path, sensor: str | None = None) -> dict:
    make_agent = evaluate_module.make_agent
    if setting.startswith("reencode"):
        evaluate_module.make_agent = lambda cfg, bench=None: ReencodingAgent.like(make_agent(cfg, bench))
    run_dir = out / f"{setting}_w{workers}"
    try:
        cfg = compose("evaluate", ["+experiment=loc_gt", f"ckpt_path={ckpt}", f"data.root={root}",
                                   f"evaluation.max_episodes={episodes}", "evaluation.plots=0",
                                   "evaluation.progress=false", "logger=none", f"run_dir={run_dir}",
                                   f"evaluation.workers={workers}", *SETTINGS[setting],
                                   *([f"evaluation.obstacles.checkpoint={sensor}"] if setting == "sensor" else [])])
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # its tables: the summary below has them
            evaluate_module.evaluate(cfg)
        seconds = time.perf_counter() - t
    finally:
        evaluate_module.make_agent = make_agent
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {"seconds": seconds, "episodes": metrics["episodes"], "sr": metrics["sr"]["0.3"]["50"],
            "sr_ci": metrics["sr_ci"]["0.3"]["50"], "spl": metrics["spl"]["0.3"]["50"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True, help="a Loc-FloDiff(GT) checkpoint (+experiment=loc_gt)")
    parser.add_argument("--root", default="data/small", help="the world whose test episodes are rolled out")
    parser.add_argument("--episodes", type=int, default=240, help="the first this many test episodes")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=["reencode", "ddpm3", "ddpm3_2"])
    parser.add_argument("--workers", type=int, nargs="+", default=[0], help="evaluation.workers counts to run")
    parser.add_argument("--sensor", help="the obstacle sensor checkpoint of the sensor setting")
    args = parser.parse_args()
    if "sensor" in args.settings and not args.sensor:
        parser.error("--settings sensor needs --sensor <obstacle_depth run>/checkpoints/last.ckpt")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for setting in args.settings:
            for workers in args.workers:
                rows[setting, workers] = r = run(setting, workers, args.ckpt, args.root, args.episodes, Path(tmp),
                                                 args.sensor)
                print(f"{setting}, {workers} workers: {r['seconds'] / 60:.2f} min, SR {r['sr']:.1f}", flush=True)
    base = next(iter(rows.values()))["seconds"]
    print(f"\n{'setting':<10} {'workers':>7} {'episodes':>8} {'minutes':>8} {'episodes/min':>12} {'speed-up':>8}  "
          "SR @ 50 [95 %] / SPL")
    for (setting, workers), r in rows.items():
        lo, hi = r["sr_ci"]
        print(f"{setting:<10} {workers:>7} {r['episodes']:>8} {r['seconds'] / 60:>8.2f} "
              f"{60 * r['episodes'] / r['seconds']:>12.1f} {base / r['seconds']:>7.2f}x  "
              f"{r['sr']:.1f} [{lo:.1f}, {hi:.1f}] / {r['spl']:.1f}")


if __name__ == "__main__":
    main()
