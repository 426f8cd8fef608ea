"""Navigation metrics from logged states (FACTS 1, 2; DESIGN 1.4), with their intervals.

A log is (T, 5) rows ``x y hx hy collision`` of every sub-step and recovery turn, the start first. For each
collision budget tau_c and goal radius tau_d the states are walked in order:

- what counts as one collision is ``collision_unit``: ``state`` (default, the authors' code) counts every
  state with collision 1, so one bump is its blocked sub-step plus every recovery turn that is still blocked;
  ``contact`` counts one per contact event, a run of consecutive collided states;
- ``collision_rule`` ``paper`` (default; success needs at most tau_c collisions) fails the walk at the state
  where the count first exceeds tau_c, ``authors`` (their code) where it first reaches tau_c; so tau_c = 0
  under the paper's rule means no collision at all (under the authors' rule nothing succeeds at tau_c 0);
- otherwise the walk stops with success at the first state whose Euclidean distance to the goal is strictly
  below tau_d ("below", as the official code); a state that does both counts as a failure.

Per episode, with l the shortest path length (``spl_length``: ``geodesic``, the shortest path on the
traversability map dilated by the robot radius, as the paper and Anderson et al. 2018 define it; or
``expert``, the expert trajectory's length, as the authors' code) and p the agent's path length (the sum of
the straight steps between the states) up to the state where the walk stopped:
SPL = S * l / max(l, p) (so SPL <= S <= 1); SoftSPL = max(0, 1 - d_stop / d_0) * l / max(l, p) with d the
Euclidean goal distance of a state (habitat-lab's SoftSPL with Euclidean distances); both are S, resp. the
progress, when l = p = 0. Mean collisions: of the successful episodes at tau_d = 0.3, counted up to their
success state (the paper's Table 2).

Intervals (95 %): Wilson's score interval for SR, the normal interval of the mean for SPL, both treating
episodes as independent; and, since episodes of one scene are correlated, a seeded scene-level bootstrap
(scenes drawn with replacement, percentile interval) for SR, SPL and mean collisions.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
import zlib
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

TAU_D = (0.25, 0.30, 0.35)  # metres
TAU_C = (0, 1, 10, 30, 50, math.inf)  # collisions
COLLISIONS_TAU_D = 0.30  # the goal radius of the mean-collisions table (the paper's Table 2)
Z95 = 1.959964  # two-sided 95 % normal quantile
SPL_LENGTHS = ("geodesic", "expert")
COLLISION_RULES = ("paper", "authors")
COLLISION_UNITS = ("state", "contact")


@dataclass(frozen=True)
class MetricsConfig:
    """How episodes are scored (``metrics.*`` in the configs; the paper's choices are the defaults)."""

    tau_d: tuple[float, ...] = TAU_D  # metres
    tau_c: tuple[float, ...] = TAU_C  # collisions ("inf" or .inf for no budget)
    spl_length: str = "geodesic"  # geodesic | expert (the authors' code)
    collision_rule: str = "paper"  # paper: fail once collisions exceed tau_c | authors: once they reach it
    collision_unit: str = "state"  # state: every collided sub-step and turn | contact: one per contact event
    collisions_tau_d: float = COLLISIONS_TAU_D  # the goal radius of mean collisions
    bootstrap_samples: int = 2000  # scene-level bootstrap resamples (0: no clustered intervals)
    bootstrap_seed: int = 0

    def __post_init__(self):
        tau_d = tuple(float(d) for d in self.tau_d)
        tau_c = tuple(float(c) for c in self.tau_c)  # float("inf") reads "inf"
        object.__setattr__(self, "tau_d", tau_d)
        object.__setattr__(self, "tau_c", tau_c)
        if not tau_d or not tau_c or min(tau_d) <= 0 or min(tau_c) < 0:
            raise ValueError(f"metrics: tau_d must be positive and tau_c >= 0, got {tau_d} and {tau_c}")
        for name, allowed in (("spl_length", SPL_LENGTHS), ("collision_rule", COLLISION_RULES),
                              ("collision_unit", COLLISION_UNITS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"metrics.{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        if not any(math.isclose(d, self.collisions_tau_d) for d in tau_d):
            raise ValueError(f"metrics.collisions_tau_d {self.collisions_tau_d} is not one of tau_d {tau_d}")
        if self.bootstrap_samples < 0:
            raise ValueError(f"metrics.bootstrap_samples must be >= 0, got {self.bootstrap_samples}")

    @property
    def collisions_row(self) -> int:
        return next(i for i, d in enumerate(self.tau_d) if math.isclose(d, self.collisions_tau_d))

    def record(self) -> dict:
        """JSON-ready (tau_c inf as "inf"), to store beside the numbers it produced."""
        out = dataclasses.asdict(self)
        out["tau_c"] = ["inf" if math.isinf(c) else c for c in self.tau_c]
        out["tau_d"] = list(self.tau_d)
        return out


@dataclass(frozen=True)
class Estimate:
    """A number and its 95 % interval [low, high] (a percentage, a difference, a count per episode)."""

    value: float
    low: float
    high: float

    def __str__(self) -> str:
        return self.format()

    def format(self, digits: int = 1, signed: bool = False) -> str:
        f = f"{{:{'+' if signed else ''}.{digits}f}}"
        return f"{f.format(self.value)} [{f.format(self.low)}, {f.format(self.high)}]"


def wilson_interval(successes: torch.Tensor, n: torch.Tensor, z: float = Z95) -> torch.Tensor:
    """(..., 2) [low, high] percent: Wilson's score interval of ``successes`` out of ``n`` (n >= 1)."""
    n = n.clamp(min=1)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * torch.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * torch.stack([(centre - half).clamp(min=0), (centre + half).clamp(max=1)], -1)


def mean_interval(total: torch.Tensor, squares: torch.Tensor, n: torch.Tensor, z: float = Z95) -> torch.Tensor:
    """(..., 2) [low, high] percent: normal interval of the mean of n values in [0, 1] from their sums."""
    mean = total / n.clamp(min=1)
    var = ((squares - n * mean * mean) / (n - 1).clamp(min=1)).clamp(min=0)
    half = z * torch.sqrt(var / n.clamp(min=1))
    return 100 * torch.stack([(mean - half).clamp(min=0), (mean + half).clamp(max=1)], -1)


def cluster_bootstrap(numerator: np.ndarray, clusters: Sequence, samples: int, seed: int,
                      denominator: np.ndarray | None = None) -> np.ndarray:
    """(samples, ...) resampled ratios sum(numerator) / sum(denominator) (denominator 1: the mean), drawing
    the clusters (e.g. the scenes; (N,) labels) with replacement. ``numerator`` and ``denominator`` are
    (N, ...) per episode; a resample whose denominator sums to 0 gives NaN."""
    num = np.asarray(numerator, np.float64)
    den = np.ones_like(num) if denominator is None else np.broadcast_to(np.asarray(denominator, np.float64), num.shape)
    labels, index = np.unique(np.asarray(clusters), return_inverse=True)
    flat = num.reshape(len(num), -1)
    sums = np.zeros((len(labels), flat.shape[1]))
    dens = np.zeros_like(sums)
    np.add.at(sums, index, flat)
    np.add.at(dens, index, den.reshape(len(num), -1))
    draws = np.random.default_rng(seed).multinomial(len(labels), np.full(len(labels), 1 / len(labels)), samples)
    with np.errstate(invalid="ignore", divide="ignore"):
        stats = (draws @ sums) / (draws @ dens)
    return stats.reshape(samples, *num.shape[1:])


def percentile_interval(stats: np.ndarray) -> np.ndarray:
    """(..., 2) [2.5 %, 97.5 %] of bootstrap ``stats`` (samples first), NaN resamples left out."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN cell gives NaN, as it should
        return np.moveaxis(np.nanpercentile(stats, [2.5, 97.5], axis=0), 0, -1)


@dataclass
class Outcomes:
    """One episode on the (tau_d, tau_c) grid; every array is (len(tau_d), len(tau_c))."""

    success: np.ndarray  # bool
    spl: np.ndarray  # [0, 1]
    soft_spl: np.ndarray  # [0, 1]
    collisions: np.ndarray  # int, counted up to the state where the walk stopped
    path_length: np.ndarray  # metres up to that state


def _as_states(states) -> np.ndarray:
    states = np.asarray(states.cpu() if isinstance(states, torch.Tensor) else states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 5 or len(states) == 0:
        raise ValueError(f"a state log must be a (T >= 1, 5) array of x y hx hy collision, got {states.shape}")
    if not np.isfinite(states).all():
        raise ValueError("a state log contains NaN or infinite values")
    return states


def collision_counts(flags: np.ndarray, unit: str = "state") -> np.ndarray:
    """(T,) collisions so far at each state of a (T,) 0/1 collision column (``MetricsConfig.collision_unit``)."""
    hit = np.asarray(flags) > 0.5
    if unit == "contact":  # a contact event starts at a collided state that follows a free one
        hit = hit & ~np.concatenate([[False], hit[:-1]])
    elif unit != "state":
        raise ValueError(f"collision_unit must be one of {list(COLLISION_UNITS)}, got {unit!r}")
    return np.cumsum(hit)


def episode_outcomes(states, goal, shortest_path_length: float, tau_d: Sequence[float] = TAU_D,
                     tau_c: Sequence[float] = TAU_C, collision_rule: str = "paper",
                     collision_unit: str = "state") -> Outcomes:
    """Success, SPL, SoftSPL, collisions and path length of one logged episode for every (tau_d, tau_c)."""
    states = _as_states(states)
    goal = np.asarray(goal, dtype=np.float64)
    if goal.shape != (2,):
        raise ValueError(f"goal must be (x, y), got shape {goal.shape}")
    l = float(shortest_path_length)
    if not 0 <= l < math.inf:
        raise ValueError(f"shortest_path_length must be a finite length >= 0, got {shortest_path_length}")
    if collision_rule not in COLLISION_RULES:
        raise ValueError(f"collision_rule must be one of {list(COLLISION_RULES)}, got {collision_rule!r}")
    tau_d, tau_c = np.atleast_1d(np.asarray(tau_d, float)), np.atleast_1d(np.asarray(tau_c, float))
    T = len(states)
    dist = np.linalg.norm(states[:, :2] - goal, axis=1)
    count = collision_counts(states[:, 4], collision_unit)
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(states[:, :2], axis=0), axis=1))])

    def first(mask: np.ndarray) -> int:
        return int(np.argmax(mask)) if mask.any() else T

    reach = np.array([first(dist < d) for d in tau_d])  # (n_d,) index of the first state inside tau_d
    over = (lambda c: count > c) if collision_rule == "paper" else (lambda c: count >= c)
    fail = np.array([first(over(c)) for c in tau_c])  # (n_c,) index of the state that breaks the budget
    success = reach[:, None] < fail[None, :]
    stop = np.minimum(np.minimum(reach[:, None], fail[None, :]), T - 1)
    p = walked[stop]
    ratio = np.where(np.maximum(l, p) > 0, l / np.maximum(np.maximum(l, p), 1e-300), 1.0)
    progress = np.clip(1.0 - dist[stop] / dist[0], 0.0, 1.0) if dist[0] > 0 else np.ones_like(p)
    return Outcomes(success, success * ratio, progress * ratio, count[stop].astype(np.int64), p)


def cluster_id(name: str) -> int:
    """A stable integer for a scene name (the same in every process, so states concatenate across DDP)."""
    return zlib.crc32(str(name).encode("utf-8"))


class NavigationMetrics(Metric):
    """SR, SPL and SoftSPL (percent) on the (tau_d, tau_c) grid and mean collisions of successes, with
    Wilson / normal and scene-level bootstrap intervals (``MetricsConfig``).

    ``update(states, goals, shortest_path_lengths, scenes=None)`` takes a batch of episodes: a sequence of
    (T_i, 5) logs, (B, 2) goals in metres, (B,) path lengths l in metres and the (B,) scene names (the
    bootstrap's clusters; None: each episode its own). Its states are per-episode outcomes, concatenated
    across processes (DDP).
    """

    full_state_update = False
    higher_is_better = True
    is_differentiable = False

    def __init__(self, config: MetricsConfig | None = None, **kwargs):
        super().__init__(**kwargs)
        self.config = config or MetricsConfig()
        for name in ("success", "spl", "soft_spl", "collisions", "cluster"):
            self.add_state(name, default=[], dist_reduce_fx="cat")
        self._anonymous = 0  # cluster ids of episodes given without a scene

    def update(self, states: Sequence, goals, shortest_path_lengths, scenes: Sequence[str] | None = None) -> None:
        cfg = self.config
        goals = np.asarray(goals.cpu() if isinstance(goals, torch.Tensor) else goals, dtype=np.float64)
        lengths = shortest_path_lengths
        lengths = np.asarray(lengths.cpu() if isinstance(lengths, torch.Tensor) else lengths, dtype=np.float64)
        if goals.shape != (len(states), 2) or lengths.shape != (len(states),):
            raise ValueError(f"{len(states)} logs need (B, 2) goals and (B,) shortest path lengths, "
                             f"got {goals.shape} and {lengths.shape}")
        if scenes is None:
            ids = [-(self._anonymous + i + 1) for i in range(len(states))]
            self._anonymous += len(states)
        elif len(scenes) != len(states):
            raise ValueError(f"{len(states)} logs need {len(states)} scene names, got {len(scenes)}")
        else:
            ids = [cluster_id(s) for s in scenes]
        for log, goal, l, cid in zip(states, goals, lengths, ids):
            o = episode_outcomes(log, goal, l, cfg.tau_d, cfg.tau_c, cfg.collision_rule, cfg.collision_unit)
            for name in ("success", "spl", "soft_spl", "collisions"):
                getattr(self, name).append(torch.as_tensor(np.asarray(getattr(o, name), np.float64))[None])
            self.cluster.append(torch.tensor([cid], dtype=torch.int64))

    def compute(self) -> dict[str, torch.Tensor]:
        """``sr``, ``spl``, ``soft_spl``: (n_d, n_c) percent; ``sr_ci``, ``spl_ci``: (n_d, n_c, 2) 95 % Wilson /
        normal intervals; ``sr_ci_scene``, ``spl_ci_scene``: the same from the scene-level bootstrap (NaN with
        fewer than 2 scenes); ``mean_collisions``: (n_c,) at collisions_tau_d (NaN where no episode succeeded)
        and ``mean_collisions_ci`` (n_c, 2), bootstrapped; ``episodes``: the count."""
        cfg = self.config
        shape = (len(cfg.tau_d), len(cfg.tau_c))
        if not self.cluster:
            success = spl = soft = coll = torch.zeros((0, *shape), dtype=torch.float64)
            clusters = np.zeros(0, np.int64)
        else:
            success, spl, soft, coll = (dim_zero_cat(getattr(self, k)) for k in ("success", "spl", "soft_spl",
                                                                                   "collisions"))
            clusters = dim_zero_cat(self.cluster).cpu().numpy()
        n = torch.tensor(float(len(success)), dtype=torch.float64)
        row = cfg.collisions_row
        wins = success[:, row].sum(0)
        mean = torch.where(wins > 0, (success[:, row] * coll[:, row]).sum(0) / wins.clamp(min=1),
                           torch.full_like(wins, float("nan")))
        out = {"episodes": n, "sr": 100 * success.sum(0) / n.clamp(min=1), "spl": 100 * spl.sum(0) / n.clamp(min=1),
               "soft_spl": 100 * soft.sum(0) / n.clamp(min=1), "mean_collisions": mean,
               "sr_ci": wilson_interval(success.sum(0), n), "spl_ci": mean_interval(spl.sum(0), (spl ** 2).sum(0), n)}
        nan = np.full((*shape, 2), np.nan)
        sr_scene, spl_scene, coll_scene = nan, nan, np.full((shape[1], 2), np.nan)
        if cfg.bootstrap_samples and len(np.unique(clusters)) >= 2:
            boot = lambda num, den=None: percentile_interval(  # noqa: E731
                cluster_bootstrap(num, clusters, cfg.bootstrap_samples, cfg.bootstrap_seed, den))
            sr_scene, spl_scene = 100 * boot(success.numpy()), 100 * boot(spl.numpy())
            coll_scene = boot((success[:, row] * coll[:, row]).numpy(), success[:, row].numpy())
        out.update({"sr_ci_scene": torch.as_tensor(sr_scene), "spl_ci_scene": torch.as_tensor(spl_scene),
                    "mean_collisions_ci": torch.as_tensor(coll_scene)})
        return out
