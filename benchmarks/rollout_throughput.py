"""Rollout throughput: episodes per minute one at a time vs batched, and with worker processes.

    python benchmarks/rollout_throughput.py [--episodes 24] [--resolution 96] [--protocol paper|official]
                                            [--agent loc_astar|flodiff] [--max-plans 4]

Loc-A*(GT) on generated scenes (one furnished, one without furniture, so that episodes both reach the
goal and get stuck). Every configuration runs the very same episodes (they are deterministic), twice:
without rendering (Loc-A*(GT) needs no frames) and with FloDiff's frames rendered before every plan
(the current one and 3 context frames). Prints the rate of each configuration and its speed-up over
one episode at a time in this process; worker processes first take a start-up time, shown apart.

``--agent flodiff`` runs the default Loc-FloDiff instead (randomly initialised; 2 samples, batches of 16, as
``flona.evaluate``), on 16 episodes cut at ``--max-plans`` plans, in this process and with 2 simulation
workers, and prints the seconds spent planning (the policy and its input building) and the rest
(simulation, rendering and, with workers, their messages). The rounds are lockstep: the policy waits
for the simulation and the simulation for the policy, so workers can only shorten the simulation part.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from flona.config import compose, to_dataclass
from flona.evaluation.agents import LocAStarAgent
from flona.evaluation.episode import EpisodeSpec
from flona.evaluation.pose_sources import GroundTruthPose
from flona.evaluation.protocol import RolloutProtocol
from flona.evaluation.rollout import SceneAssets, SimPool, run_episodes
from flona.planning.grid import PlanningGrid, free_space, largest_component
from flona.planning.paths import path_length, plan_path
from flona.scenes import FurnitureConfig, LayoutConfig, Scene, generate_scene
from flona.sim.camera import CameraConfig

OFFICIAL = dict(executed_steps=20, turn_direction="random", max_path_length=None, max_replans=90,
                max_stalled_plans=None, collision_check="traversability")


class SeeingLocAStar(LocAStarAgent):
    """Loc-A*, asking for the frames FloDiff gets (so that the rollout renders them) and ignoring them."""

    uses_images, context_size = True, 3


def open_pool(workers: int, scenes: dict[str, SceneAssets], protocol: RolloutProtocol,
              camera: CameraConfig) -> tuple[SimPool, float]:
    """Spawned workers that have answered one call (so that timings below leave their start-up out)."""
    t = time.perf_counter()
    pool = SimPool(workers, camera, protocol, 0)
    name = next(iter(scenes))
    spec = EpisodeSpec(name, 0, (0.0, 0.0, 0.0), (0.0, 0.0), 0.0)  # ends at once: the start is the goal
    pool.call([(slot, "start", (spec, False, 0)) for slot in range(workers)], scenes)
    return pool, time.perf_counter() - t


def make_scenes() -> dict[str, SceneAssets]:
    world = compose("generate", ["world=small"]).world
    layout = to_dataclass(LayoutConfig, world.layout, "world.layout")
    furniture = to_dataclass(FurnitureConfig, world.furniture, "world.furniture")
    furnished = generate_scene("Bench_0", "medium", 11, layout, furniture)
    bare = generate_scene("Bench_1", "medium", 12, layout, furniture)
    bare = Scene(bare.name, bare.size_class, bare.seed, bare.layout, [p for p in bare.parts if p.kind != "furniture"])
    return {s.name: SceneAssets.build(s) for s in (furnished, bare)}


def make_episodes(scenes: dict[str, SceneAssets], per_scene: int) -> list[EpisodeSpec]:
    rng = np.random.default_rng(0)
    episodes = []
    for name, a in scenes.items():
        grid = PlanningGrid.from_free_space(free_space(a.trav_map, 0.18, a.frame.resolution), a.frame, 0.05)
        points = a.frame.index_to_world(*np.nonzero(largest_component(free_space(a.trav_map, 0.25, 0.01))))
        k = 0
        while k < per_scene:
            s, g = points[rng.integers(len(points), size=2)]
            path = plan_path(grid, s, g) if np.linalg.norm(s - g) >= 3.0 else None
            if path is not None:
                yaw = math.atan2(path[1, 1] - path[0, 1], path[1, 0] - path[0, 0])
                episodes.append(EpisodeSpec(name, k, (s[0], s[1], yaw), tuple(g), path_length(path)))
                k += 1
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=48, help="episodes, half in each scene")
    parser.add_argument("--resolution", type=int, default=96, help="camera resolution of the rendered frames")
    parser.add_argument("--protocol", choices=("paper", "official"), default="paper")
    parser.add_argument("--agent", choices=("loc_astar", "flodiff"), default="loc_astar")
    parser.add_argument("--max-plans", type=int, default=4, help="--agent flodiff: plans per episode at most")
    args = parser.parse_args()
    scenes = make_scenes()
    episodes = make_episodes(scenes, args.episodes // 2)
    protocol = RolloutProtocol() if args.protocol == "paper" else RolloutProtocol(**OFFICIAL)
    camera = CameraConfig(resolution=args.resolution)
    if args.agent == "flodiff":
        return flodiff_split(scenes, episodes[:16], protocol, camera, args.max_plans)
    print(f"{len(episodes)} episodes, {args.protocol} protocol ({protocol.collision_check} collisions), "
          f"camera {args.resolution} px")
    configs = [(1, 0), (4, 0), (8, 0), (16, 0), (8, 1), (8, 2)]
    pools = {w: open_pool(w, scenes, protocol, camera) for w in sorted({w for _, w in configs} - {0})}
    print("worker start-up (spawn, imports; left out below): "
          + ", ".join(f"{w} worker(s) {s:.1f} s" for w, (_, s) in pools.items()))
    for render in (False, True):
        base = None
        print(f"\n{'with FloDiff frames (1 + 3 context) rendered per plan' if render else 'without rendering'}")
        print(f"{'batch':>5} {'workers':>7} {'seconds':>8} {'episodes/min':>12} {'plans/s':>8} {'states/s':>9} "
              f"{'speed-up':>8}  outcomes")
        for batch, workers in configs:
            agent = SeeingLocAStar() if render else LocAStarAgent()
            pool = pools[workers][0] if workers else None
            t = time.perf_counter()
            results = run_episodes(agent, GroundTruthPose(), episodes, scenes, protocol, camera, batch_size=batch,
                                   pool=pool)
            seconds = time.perf_counter() - t
            rate = 60 * len(results) / seconds
            base = base or rate
            plans = sum(r.replans + 1 for r in results)
            states = sum(len(r.states) for r in results)
            ends = {}
            for r in results:
                ends[r.end_reason] = ends.get(r.end_reason, 0) + 1
            print(f"{batch:>5} {workers:>7} {seconds:>8.2f} {rate:>12.0f} {plans / seconds:>8.0f} "
                  f"{states / seconds:>9.0f} {rate / base:>7.2f}x  {ends}")
    for pool, _ in pools.values():
        pool.close()


def flodiff_split(scenes, episodes, protocol: RolloutProtocol, camera: CameraConfig, replans: int) -> None:
    """Seconds in FloDiffAgent.plan vs the rest of the rollout, without and with 2 simulation workers."""
    import dataclasses

    import torch
    from hydra.utils import instantiate

    from flona.evaluation.agents import FloDiffAgent

    torch.manual_seed(0)
    policy = instantiate(compose("train", ["+experiment=loc_gt"]).model)
    protocol = dataclasses.replace(protocol, max_replans=replans - 1)
    print(f"\nLoc-FloDiff (random weights, 2 samples, policy batch 16), {len(episodes)} episodes of at most "
          f"{replans} plans, batch 16")
    print(f"{'workers':>7} {'seconds':>8} {'planning':>8} {'rest':>6} {'plans/s':>8}")
    for workers in (0, 2):
        pool = open_pool(workers, scenes, protocol, camera)[0] if workers else None
        agent = FloDiffAgent(policy, policy.context_size, policy.image_size, num_samples=2, policy_batch_size=16)
        planning = 0.0

        def timed_plan(observations, plan=agent.plan):
            nonlocal planning
            t = time.perf_counter()
            plans = plan(observations)
            planning += time.perf_counter() - t
            return plans

        agent.plan = timed_plan
        t = time.perf_counter()
        results = run_episodes(agent, GroundTruthPose(), episodes, scenes, protocol, camera, batch_size=16, pool=pool)
        seconds = time.perf_counter() - t
        plans = sum(r.replans + 1 for r in results)
        print(f"{workers:>7} {seconds:>8.2f} {planning:>8.2f} {seconds - planning:>6.2f} {plans / seconds:>8.1f}")
        if pool is not None:
            pool.close()


if __name__ == "__main__":
    main()
