"""Closed-loop rollouts: many episodes advance in lockstep so the agent plans for all of them in one call.

Per round: episodes that need a plan get a pose estimate from their pose source and become one
``Observation`` each; the agent returns one plan per observation (one batched call); each plan is
executed by the episode's ``EpisodeRun`` (see ``episode`` for the rules). The simulation (collision
checks, rendering) lives in ``SimBackend`` objects, in this process (``workers=0``) or in worker
processes (spawned) that each own a share of the running episodes; finished episodes hand their
slot to the next waiting one, so the batch stays full.

Reproducibility: every random draw of an episode comes from its own stream, seeded by the run's seed and
the episode (``episode.episode_seed``): the recovery turns, the pose source's noise and, per plan, the
agent's (``Observation.seed``). An episode's trajectory therefore does not depend on the other episodes
of its batch, the batch size, the worker processes or on whether the run was resumed (up to the last
bits of batched float arithmetic in the policy, which differ between batch sizes on some kernels).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import traceback
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from flona.evaluation.episode import (EpisodeResult, EpisodeRun, EpisodeSpec, TraversabilityCheck, episode_seed,
                                      plan_seed)
from flona.evaluation.protocol import RolloutProtocol
from flona.map_frame import DEFAULT_RESOLUTION, MapFrame
from flona.scenes import Scene, floor_plan, map_frame_for, traversability_map
from flona.sim.camera import CameraConfig

if TYPE_CHECKING:  # torch and torchmetrics stay out of the rollout workers
    from flona.evaluation.metrics import MetricsConfig

__all__ = ["EpisodeSpec", "EpisodeResult", "Observation", "SceneAssets", "SimBackend", "run_episodes",
           "evaluate_episodes"]


@dataclass
class SceneAssets:
    """What the rollout needs of one scene: its geometry, floor plan (0 = wall), traversability map
    (0 = obstacle), both (H, W) uint8 in ``frame``."""

    scene: Scene
    floor_plan: np.ndarray
    trav_map: np.ndarray
    frame: MapFrame

    def __post_init__(self):
        for name in ("floor_plan", "trav_map"):
            m = getattr(self, name)
            if m.dtype != np.uint8 or m.shape != (self.frame.height, self.frame.width):
                raise ValueError(f"scene {self.scene.name}: {name} must be uint8 of shape "
                                 f"({self.frame.height}, {self.frame.width}), got {m.dtype} {m.shape}")

    @classmethod
    def build(cls, scene: Scene, resolution: float = DEFAULT_RESOLUTION, margin: float = 0.5,
              band: tuple[float, float] = (0.15, 1.70)) -> "SceneAssets":
        """Maps rasterised from the scene itself (as the generator does)."""
        frame = map_frame_for(scene, resolution, margin)
        return cls(scene, floor_plan(scene, frame, band), traversability_map(scene, frame, band), frame)


@dataclass
class Observation:
    """What an agent gets before a plan. Positions in world metres, yaw in radians (estimates)."""

    key: int  # the episode's index in this run
    new_episode: bool  # its first observation
    scene: str
    floor_plan: np.ndarray  # (H, W) uint8, 0 = wall
    map_frame: MapFrame
    image: np.ndarray | None  # (R, R, 3) uint8 current frame; None if neither agent nor pose source uses images
    recent_frames: list[np.ndarray]  # frames at the waypoints passed since the last observation, oldest
    #                                  first, at most ``agent.context_size`` of them
    position: np.ndarray  # (2,) estimate
    yaw: float  # estimate
    goal: np.ndarray  # (2,)
    seed: int = 0  # seeds the agent's random draws for this plan (``episode.plan_seed``: run seed, episode,
    #                plan index), so a plan does not depend on the rest of the batch
    turned: bool = False  # the last plan ended in a recovery turn (the recent frames look the old way)
    bump_bearing: float | None = None  # then: where the blocked step went, radians from the heading now
    #                                    (what a bumper and the turn's odometry tell a robot)
    between: list = field(default_factory=list)  # ((x, y, yaw), frame) at waypoints passed since the last
    #   observation, oldest first, in the estimate's frame (the odometry from there to here, applied to the
    #   estimate); as many as ``agent.frames_between`` asks for


def in_estimate_frame(estimate, true, other) -> tuple[float, float, float]:
    """The pose ``other`` (x, y, yaw: true, world) seen from the estimate: the true motion from ``true`` to it
    (odometry), applied to ``estimate``."""
    (ex, ey, eyaw), (tx, ty, tyaw), (ox, oy, oyaw) = estimate, true, other
    turn = eyaw - tyaw
    c, s = math.cos(turn), math.sin(turn)
    dx, dy = ox - tx, oy - ty
    return ex + c * dx - s * dy, ey + s * dx + c * dy, oyaw + turn


class SimBackend:
    """The simulation share of one process: scenes, pybullet worlds (one per scene, a few kept), episodes."""

    def __init__(self, camera: CameraConfig, protocol: RolloutProtocol, seed: int, max_worlds: int = 4):
        self.camera, self.protocol, self.seed, self.max_worlds = camera, protocol, seed, max_worlds
        self.assets: dict[str, SceneAssets] = {}
        self.worlds: OrderedDict[str, tuple[Any, Any]] = OrderedDict()  # scene -> (SimWorld, AgentBody)
        self.runs: dict[int, EpisodeRun] = {}
        self.traversable: dict[str, TraversabilityCheck] = {}

    def add_scene(self, name: str, assets: SceneAssets) -> None:
        self.assets[name] = assets

    def _world(self, name: str):
        if name in self.worlds:
            self.worlds.move_to_end(name)
            return self.worlds[name]
        from flona.sim.agent import AgentBody
        from flona.sim.world import SimWorld

        world = SimWorld(self.camera)
        world.load_scene(self.assets[name].scene)
        self.worlds[name] = (world, AgentBody(world, self.protocol.robot_radius, self.protocol.robot_height))
        busy = {run.spec.scene for run in self.runs.values()} | {name}
        for old in [n for n in self.worlds if n not in busy][: max(0, len(self.worlds) - self.max_worlds)]:
            self.worlds.pop(old)[0].close()
        return self.worlds[name]

    def _checker(self, name: str) -> Callable[[float, float], bool]:
        if self.protocol.collision_check == "traversability":
            if name not in self.traversable:
                a = self.assets[name]
                self.traversable[name] = TraversabilityCheck(a.trav_map, a.frame)
            return self.traversable[name]
        return lambda x, y: self._world(name)[1].collides(x, y)

    def _view(self, slot: int, render: bool, context: int, between: int = 0) -> dict:
        """What the agent and the pose source get: the current frame, the last ``context`` waypoints' frames
        (the agent's) and ``between`` (true pose, frame) pairs spread evenly over the waypoints passed since
        the last view (the pose source's), oldest first."""
        run = self.runs[slot]
        if run.done:
            return {"slot": slot, "result": self.runs.pop(slot).result()}
        image, recent, seen = None, [], []
        if render:
            world = self._world(run.spec.scene)[0]
            image = world.render(*run.pose)
            recent = [world.render(*pose) for pose in run.passed[-context:]] if context else []
            n = len(run.passed) + 1  # the waypoints passed and the current pose, evenly split
            picks = sorted({n * (j + 1) // (between + 1) - 1 for j in range(between)} - {-1})
            seen = [(run.passed[i], world.render(*run.passed[i])) for i in picks]
        return {"slot": slot, "result": None, "pose": run.pose, "plans": run.plans, "image": image,
                "recent": recent, "between": seen, "turned": run.turned, "bump_bearing": run.bump_bearing}

    def start(self, slot: int, spec: EpisodeSpec, render: bool, context: int, between: int = 0) -> dict:
        rng = np.random.default_rng(episode_seed(self.seed, spec, "turns"))
        self.runs[slot] = EpisodeRun(spec, self.protocol, self._checker(spec.scene), rng)
        return self._view(slot, render, context, between)

    def step(self, slot: int, plan: np.ndarray, estimate: tuple[float, float, float], render: bool,
             context: int, between: int = 0) -> dict:
        run = self.runs[slot]
        run.execute(plan, estimate)
        if not run.done and run.passed and run.passed[-1] == run.pose:
            run.passed.pop()  # the last waypoint is where the agent stands: that is the current frame
        return self._view(slot, render, context, between)

    def close(self) -> None:
        for world, _ in self.worlds.values():
            world.close()
        self.worlds.clear()


def _serve(conn, camera: CameraConfig, protocol: RolloutProtocol, seed: int) -> None:
    """Worker process: run batches of backend calls until told to stop (None)."""
    backend = SimBackend(camera, protocol, seed)
    try:
        while (calls := conn.recv()) is not None:
            try:
                conn.send(("ok", [getattr(backend, method)(*args) for method, args in calls]))
            except Exception:
                conn.send(("error", traceback.format_exc()))
    finally:
        backend.close()


class SimPool:
    """Backends in this process (``workers=0``) or in ``workers`` spawned processes; slot s lives in
    backend s % n. ``call`` runs one list of calls, all backends at once, and returns the replies."""

    def __init__(self, workers: int, camera: CameraConfig, protocol: RolloutProtocol, seed: int):
        if workers < 0:
            raise ValueError(f"workers must be >= 0, got {workers}")
        self.camera, self.protocol, self.seed = camera, protocol, seed
        self.local = SimBackend(camera, protocol, seed) if workers == 0 else None
        self.procs, self.conns = [], []
        ctx = mp.get_context("spawn")
        for _ in range(workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(child, camera, protocol, seed), daemon=True)
            proc.start()
            child.close()
            self.procs.append(proc)
            self.conns.append(parent)
        self.size = max(workers, 1)
        self.known: list[set[str]] = [set() for _ in range(self.size)]

    def call(self, calls: list[tuple[int, str, tuple]], scenes: Mapping[str, SceneAssets]) -> list[dict]:
        """``calls``: (slot, method, args); a start's scene is sent to its backend first if it lacks it."""
        per: list[list] = [[] for _ in range(self.size)]
        for slot, method, args in calls:
            b = slot % self.size
            if method == "start" and args[0].scene not in self.known[b]:
                per[b].append(("add_scene", (args[0].scene, scenes[args[0].scene])))
                self.known[b].add(args[0].scene)
            per[b].append((method, (slot, *args)))
        if self.local is not None:
            replies = [getattr(self.local, method)(*args) for method, args in per[0]]
            return [r for r in replies if r is not None]
        busy = [b for b in range(self.size) if per[b]]
        replies = []
        try:
            for b in busy:
                self.conns[b].send(per[b])
            answers = [self.conns[b].recv() for b in busy]
        except (EOFError, BrokenPipeError, ConnectionResetError) as exc:
            raise RuntimeError(f"a rollout worker process died ({exc!r}); exit codes "
                               f"{[p.exitcode for p in self.procs]}") from None
        for b, (status, payload) in zip(busy, answers):
            if status != "ok":
                raise RuntimeError(f"rollout worker {b} failed:\n{payload}")
            replies += [r for r in payload if r is not None]
        return replies

    def close(self) -> None:
        if self.local is not None:
            self.local.close()
        for conn, proc in zip(self.conns, self.procs):
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        self.procs, self.conns = [], []

    def __enter__(self) -> "SimPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_episodes(agent, pose_source, episodes: Sequence[EpisodeSpec], scenes: Mapping[str, SceneAssets],
                 protocol: RolloutProtocol, camera: CameraConfig, batch_size: int = 8, workers: int = 0,
                 seed: int = 0, on_result: Callable[[EpisodeResult], None] | None = None,
                 progress: bool = False, pool: SimPool | None = None) -> list[EpisodeResult]:
    """Run ``episodes`` (in this order, ``batch_size`` at a time) and return their results in the same order.

    ``agent``: ``plan(list[Observation]) -> list[(N, 2) world metres]``, ``context_size``, ``uses_images``,
    ``forget(key)`` (see ``agents.Agent``); ``pose_source``: a ``pose_sources.PoseSource``; ``scenes``:
    scene name -> SceneAssets for every episode's scene; ``camera``: the frames' camera (match the training
    data); ``on_result`` is called with each result as its episode ends (to write it out). ``pool``: an
    open SimPool to use and leave open (it saves the worker start-up when rollouts repeat), made with the
    same camera, protocol and seed; ``workers`` is then ignored. ``seed``: the run's seed, from which every
    random draw of each episode is seeded (with the episode; see the module doc).
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if pool is not None and (pool.camera, pool.protocol, pool.seed) != (camera, protocol, seed):
        raise ValueError("the given SimPool was made with another camera, protocol or seed")
    if not episodes:
        return []
    missing = sorted({e.scene for e in episodes} - set(scenes))
    if missing:
        raise ValueError(f"episodes name scenes that were not given: {missing}")
    render = bool(agent.uses_images or pose_source.uses_images)
    context = int(agent.context_size) if agent.uses_images else 0
    between = max(int(getattr(agent, "frames_between", 0)) if agent.uses_images else 0,
                  int(getattr(pose_source, "frames_between", 0)) if pose_source.uses_images else 0)
    pending = deque(range(len(episodes)))
    results: list[EpisodeResult | None] = [None] * len(episodes)
    slots: dict[int, int] = {}  # slot -> episode index
    views: dict[int, dict] = {}  # slot -> last view of a running episode
    sources = [pose_source.fork() for _ in range(min(batch_size, len(episodes)))]
    bar = _progress(len(episodes)) if progress else None

    def finish(slot: int, result: EpisodeResult) -> None:
        index = slots.pop(slot)
        views.pop(slot, None)
        results[index] = result
        agent.forget(index)
        if on_result is not None:
            on_result(result)
        if bar is not None:
            bar.update(1)

    def absorb(replies: list[dict]) -> None:
        for reply in replies:
            if reply["result"] is not None:
                finish(reply["slot"], reply["result"])
            else:
                views[reply["slot"]] = reply

    owned = pool is None
    pool = SimPool(workers, camera, protocol, seed) if owned else pool
    try:
        while pending or slots:
            starts = []
            for slot in range(len(sources)):
                if slot not in slots and pending:
                    index = pending.popleft()
                    slots[slot] = index
                    sources[slot].reset(episodes[index])
                    starts.append((slot, "start", (episodes[index], render, context, between)))
            new = {slot for slot, _, _ in starts}
            absorb(pool.call(starts, scenes))
            if not views:
                continue
            order = sorted(views)
            observations, estimates = [], []
            for slot in order:
                view, spec = views[slot], episodes[slots[slot]]
                est = sources[slot].estimate(*view["pose"], view["image"], between=view["between"])
                estimates.append(est)
                assets = scenes[spec.scene]
                observations.append(Observation(slots[slot], slot in new, spec.scene, assets.floor_plan,
                                                assets.frame, view["image"], view["recent"],
                                                np.array(est[:2]), float(est[2]), np.array(spec.goal),
                                                plan_seed(seed, spec, view["plans"]), view["turned"],
                                                view["bump_bearing"],
                                                [(in_estimate_frame(est, view["pose"], pose), frame)
                                                 for pose, frame in view["between"]]))
            plans = agent.plan(observations)
            if len(plans) != len(observations):
                raise ValueError(f"the agent returned {len(plans)} plans for {len(observations)} observations")
            steps = [(slot, "step", (np.asarray(plan, dtype=np.float64), est, render, context, between))
                     for slot, plan, est in zip(order, plans, estimates)]
            views.clear()
            absorb(pool.call(steps, scenes))
    finally:
        if owned:
            pool.close()
        if bar is not None:
            bar.close()
    return results


def _progress(total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc="episodes", unit="ep")


def evaluate_episodes(agent, pose_source, episodes: Sequence[EpisodeSpec], scenes: Mapping[str, SceneAssets],
                      protocol: RolloutProtocol, run_dir: str | Path, camera: CameraConfig, method: str = "",
                      batch_size: int = 8, workers: int = 0, seed: int = 0, metrics: MetricsConfig | None = None,
                      resume: bool = True, plots: int = 4, progress: bool = False) -> dict:
    """Roll out ``episodes`` and write DESIGN 1.4's outputs to ``run_dir``; returns the metrics.json dict.

    With ``resume``, episodes already in ``run_dir/episodes.jsonl`` are not run again (their results are
    read back); without it, earlier results in ``run_dir`` are replaced. ``plots``: draw the first this
    many episodes over their floor plans (``plots/episodes.png``; 0: none). ``metrics``: how the episodes are
    scored (``MetricsConfig``; default the paper's).
    """
    from flona.evaluation.metrics import MetricsConfig
    from flona.evaluation.results import ResultsWriter, compute_metrics, write_metrics

    metrics = metrics or MetricsConfig()
    if protocol.stop_distance > min(metrics.tau_d):
        raise ValueError(f"rollout.stop_distance {protocol.stop_distance} exceeds the smallest tau_d "
                         f"{min(metrics.tau_d)}: success at that radius could not be measured")
    keys = [e.key for e in episodes]
    if len(set(keys)) != len(keys):
        raise ValueError("episodes must have distinct (scene, traj) pairs (they name the trajectory files)")
    writer = ResultsWriter(run_dir, fresh=not resume)
    todo = [e for e in episodes if e.key not in writer.done]
    run_episodes(agent, pose_source, todo, scenes, protocol, camera, batch_size, workers, seed,
                 on_result=writer.add, progress=progress)
    scores = compute_metrics(run_dir, method, metrics, keys=keys)
    write_metrics(run_dir, scores)
    if plots:
        from flona.evaluation.plots import plot_episodes

        plot_episodes(run_dir, episodes[:plots], scenes)
    return scores
