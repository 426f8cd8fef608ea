"""One navigation episode: what it is (EpisodeSpec), how a plan is executed (EpisodeRun), what came of it
(EpisodeResult). Pure logic: the collision check is a callable, so it runs the same in any process.

Execution of a plan (``RolloutProtocol`` holds the numbers):

- Agents plan in the frame of their pose estimate. The plan is executed as motion relative to the
  robot (what a robot does with a plan), so a wrong estimate gives a wrong motion: a waypoint w
  planned from the estimate (p^, yaw^) takes the robot at (p, yaw) to p + R(yaw - yaw^) (w - p^).
- The first ``executed_steps`` waypoints are reached in ``substeps`` straight sub-steps each, the
  heading along the motion (unchanged for a zero-length step). Every sub-step is collision-checked
  and logged as a state ``x y hx hy collision``; (hx, hy) lies ``look_ahead`` metres ahead.
- A sub-step that would collide is not taken: the robot stays at the last free position, a state with
  collision 1 is logged there, and it turns by ``turn_angle`` (clockwise: yaw increases, see
  ``protocol``; random: one direction drawn per collision) up to ``max_turns`` times. Each turn is a
  state, with collision 1 if a sub-step of the blocked length along the new heading would still
  collide. The first free heading ends the plan (the agent re-plans); none ends the episode ("blocked").
- The episode ends ("reached") as soon as the goal is closer than ``stop_distance``, or on the
  ``path_limit``, ``replan_limit`` and ``stuck`` limits of the protocol.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flona.evaluation.protocol import RolloutProtocol
from flona.map_frame import MapFrame

END_REASONS = ("reached", "blocked", "path_limit", "replan_limit", "stuck")


@dataclass(frozen=True)
class EpisodeSpec:
    """A test episode: start pose (x, y metres, yaw radians), goal (x, y), the geodesic shortest path length
    (m, on the traversability map dilated by the robot radius: SPL's l), optionally the expert's path ((N, 2)
    metres, for plots only) and its length (m; ``metrics.spl_length=expert``, the authors' code), and whether
    its floor-plan route runs into furniture (``route_blocked``, for the metrics' subsets; no agent reads it)."""

    scene: str
    traj: int
    start: tuple[float, float, float]
    goal: tuple[float, float]
    shortest_path_length: float
    expert_path: np.ndarray | None = field(default=None, compare=False, repr=False)
    expert_path_length: float | None = None
    route_blocked: bool | None = None

    def __post_init__(self):
        start, goal = np.asarray(self.start, float), np.asarray(self.goal, float)
        if start.shape != (3,) or goal.shape != (2,):
            raise ValueError(f"episode {self.scene}/{self.traj}: start must be (x, y, yaw) and goal (x, y), "
                             f"got {self.start} and {self.goal}")
        if not (np.isfinite(start).all() and np.isfinite(goal).all()):
            raise ValueError(f"episode {self.scene}/{self.traj}: start and goal must be finite")
        for name in ("shortest_path_length", "expert_path_length"):
            value = getattr(self, name)
            if value is not None and not (0 <= value < math.inf):
                raise ValueError(f"episode {self.scene}/{self.traj}: {name} must be a finite length >= 0 (metres), "
                                 f"got {value}")
        object.__setattr__(self, "start", tuple(float(v) for v in start))
        object.__setattr__(self, "goal", tuple(float(v) for v in goal))
        object.__setattr__(self, "traj", int(self.traj))

    @property
    def key(self) -> tuple[str, int]:
        return self.scene, self.traj


def episode_seed(seed: int, spec: EpisodeSpec, stream: str) -> list[int]:
    """Seed material of one random stream of one episode (``stream`` names what draws from it: "turns",
    "pose", ...): the same whatever the batch, order, process or resumption it runs in, and distinct
    for every (seed, scene, traj, stream)."""
    return [int(seed), zlib.crc32(spec.scene.encode("utf-8")), spec.traj % (1 << 32),
            zlib.crc32(stream.encode("utf-8"))]


def plan_seed(seed: int, spec: EpisodeSpec, plan: int) -> int:
    """The 64-bit seed of the agent's random draws for the episode's ``plan``-th plan (0: the first)."""
    state = np.random.SeedSequence([*episode_seed(seed, spec, "agent"), int(plan)]).generate_state(1, np.uint64)
    return int(state[0])


@dataclass
class EpisodeResult:
    spec: EpisodeSpec
    states: np.ndarray  # (T, 5) float64: x, y, hx, hy, collision (0 / 1)
    end_reason: str
    replans: int  # plans after the first
    path_length: float  # metres walked
    collisions: int  # states with collision 1
    final_distance: float  # metres from the last position to the goal (Euclidean)

    def record(self) -> dict:
        """The episode's line in episodes.jsonl."""
        s = self.spec
        return {"scene": s.scene, "traj": s.traj, "goal": list(s.goal), "start": list(s.start),
                "shortest_path_length": s.shortest_path_length, "expert_path_length": s.expert_path_length,
                "route_blocked": s.route_blocked,
                "path_length": self.path_length,
                "collisions": self.collisions, "final_distance": self.final_distance,
                "end_reason": self.end_reason, "replans": self.replans}


class TraversabilityCheck:
    """Collision = the point lands on an obstacle pixel (0) of the traversability map or off the map."""

    def __init__(self, trav_map: np.ndarray, frame: MapFrame):
        if trav_map.shape != (frame.height, frame.width):
            raise ValueError(f"traversability map {trav_map.shape} does not match its frame "
                             f"({frame.height}, {frame.width})")
        self.free, self.frame = trav_map > 0, frame

    def __call__(self, x: float, y: float) -> bool:
        xy = np.array([x, y])
        if not self.frame.contains(xy):
            return True
        row, col = self.frame.world_to_index(xy)
        return not self.free[row, col]


class EpisodeRun:
    """The state of one running episode; ``execute`` runs one plan, ``done`` tells whether it ended."""

    def __init__(self, spec: EpisodeSpec, protocol: RolloutProtocol, collides: Callable[[float, float], bool],
                 rng: np.random.Generator):
        self.spec, self.protocol, self.collides, self.rng = spec, protocol, collides, rng
        self.x, self.y, self.yaw = spec.start
        self.goal = np.array(spec.goal)
        self.states: list[tuple[float, float, float, float, int]] = []
        self.path_length, self.plans, self.stalled = 0.0, 0, 0
        self.end_reason: str | None = None
        self.passed: list[tuple[float, float, float]] = []  # poses at the waypoints of the last plan
        self.turned = False  # the last plan ended in a recovery turn
        self.bump_bearing: float | None = None  # then: the blocked step's direction from the heading now (rad)
        self._log(0)
        if self.distance < protocol.stop_distance:
            self.end_reason = "reached"

    @property
    def done(self) -> bool:
        return self.end_reason is not None

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.yaw

    @property
    def distance(self) -> float:
        return float(math.hypot(self.goal[0] - self.x, self.goal[1] - self.y))

    def _log(self, collision: int) -> None:
        a = self.protocol.look_ahead
        self.states.append((self.x, self.y, self.x + a * math.cos(self.yaw), self.y + a * math.sin(self.yaw),
                            collision))

    def execute(self, plan: np.ndarray, estimate: tuple[float, float, float]) -> None:
        """Run one plan: (N, 2) world metres planned from the pose ``estimate`` (x, y, yaw)."""
        if self.done:
            raise RuntimeError(f"episode {self.spec.key} already ended ({self.end_reason})")
        plan = np.asarray(plan, dtype=np.float64)
        if plan.ndim != 2 or plan.shape[1] != 2 or len(plan) == 0 or not np.isfinite(plan).all():
            raise ValueError(f"a plan must be a finite (N >= 1, 2) array of world metres, got shape {plan.shape}")
        ex, ey, eyaw = (float(v) for v in estimate)
        c, s = math.cos(self.yaw - eyaw), math.sin(self.yaw - eyaw)
        d = plan[: self.protocol.executed_steps] - (ex, ey)
        targets = np.stack([self.x + c * d[:, 0] - s * d[:, 1], self.y + s * d[:, 0] + c * d[:, 1]], -1)
        self.plans += 1
        self.passed, self.turned, self.bump_bearing = [], False, None
        walked = self.path_length
        for target in targets:
            blocked_step = self._walk_to(target)
            if blocked_step is not None:
                blocked_yaw = self.yaw
                self._recover(blocked_step)
                self.turned = True
                self.bump_bearing = math.remainder(blocked_yaw - self.yaw, 2 * math.pi)
            if self.done or blocked_step is not None:
                break
            self.passed.append(self.pose)
        if self.done:
            return
        p = self.protocol
        self.stalled = self.stalled + 1 if self.path_length - walked < p.stall_distance else 0
        if p.max_stalled_plans is not None and self.stalled >= p.max_stalled_plans:
            self.end_reason = "stuck"
        elif p.max_replans is not None and self.plans > p.max_replans:
            self.end_reason = "replan_limit"

    def _walk_to(self, target: np.ndarray) -> float | None:
        """Sub-steps towards ``target``; the length of the sub-step that would collide, None if all are free."""
        p = self.protocol
        x0, y0 = self.x, self.y
        dx, dy = target[0] - x0, target[1] - y0
        step = math.hypot(dx, dy) / p.substeps
        if step > 1e-9:
            self.yaw = math.atan2(dy, dx)
        for k in range(1, p.substeps + 1):
            x, y = x0 + dx * k / p.substeps, y0 + dy * k / p.substeps
            if self.collides(x, y):
                self._log(1)
                return step
            self.x, self.y = x, y
            self.path_length += step
            self._log(0)
            if self.distance < p.stop_distance:
                self.end_reason = "reached"
            elif p.max_path_length is not None and self.path_length > p.max_path_length:
                self.end_reason = "path_limit"
            if self.done:
                return None
        return None

    def _recover(self, step: float) -> None:
        """Turn on the spot until a sub-step of ``step`` metres along the heading is free."""
        p = self.protocol
        sign = 1.0 if p.turn_direction == "clockwise" else float(self.rng.choice([-1.0, 1.0]))
        for _ in range(p.max_turns):
            self.yaw = math.remainder(self.yaw + sign * math.radians(p.turn_angle), 2 * math.pi)
            blocked = self.collides(self.x + step * math.cos(self.yaw), self.y + step * math.sin(self.yaw))
            self._log(int(blocked))
            if not blocked:
                return
        self.end_reason = "blocked"

    def result(self) -> EpisodeResult:
        if not self.done:
            raise RuntimeError(f"episode {self.spec.key} is still running")
        states = np.array(self.states, dtype=np.float64)
        return EpisodeResult(self.spec, states, self.end_reason, max(self.plans - 1, 0), float(self.path_length),
                             int(states[:, 4].sum()), self.distance)
