"""Navigation metrics from logged states, with the official semantics (FACTS 2, DESIGN 1.4).

A log is (T, 5) rows ``x y hx hy collision`` of every sub-step and recovery turn, the start first.
For each collision budget tau_c and goal radius tau_d the states are walked in order:

- the collision count is the number of states with collision 1 so far; once it reaches tau_c the
  walk stops with failure (the official rule: at tau_c = 10 the tenth collision fails the episode);
- otherwise the walk stops with success at the first state whose Euclidean distance to the goal is
  strictly below tau_d ("below", as the official code); a state that does both counts as a failure.

Per episode, with l = the expert's shortest path length and p = the agent's path length (the sum of
the straight steps between the states) up to the state where the walk stopped:
SPL = S * l / max(l, p); SoftSPL = max(0, 1 - d_stop / d_0) * l / max(l, p) with d the Euclidean goal
distance of a state (as habitat-lab's SoftSPL, with Euclidean instead of geodesic distances); both
are S, resp. the progress, when l = p = 0 (the start is the goal). Mean collisions: of the successful
episodes at tau_d = 0.3, counted up to their success state.

Intervals (95 %): Wilson's score interval for SR (a proportion), the normal interval of the mean for SPL
(per-episode values in [0, 1]), both clipped to [0, 100] percent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torchmetrics import Metric

TAU_D = (0.25, 0.30, 0.35)  # metres
TAU_C = (1, 10, 30, 50, math.inf)  # collisions
COLLISIONS_TAU_D = 0.30  # the goal radius of the mean-collisions table (the paper's Table 2)
Z95 = 1.959964  # two-sided 95 % normal quantile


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


def episode_outcomes(states, goal, shortest_path_length: float, tau_d: Sequence[float] = TAU_D,
                     tau_c: Sequence[float] = TAU_C) -> Outcomes:
    """Success, SPL, SoftSPL, collisions and path length of one logged episode for every (tau_d, tau_c)."""
    states = _as_states(states)
    goal = np.asarray(goal, dtype=np.float64)
    if goal.shape != (2,):
        raise ValueError(f"goal must be (x, y), got shape {goal.shape}")
    l = float(shortest_path_length)
    if not l >= 0:
        raise ValueError(f"shortest_path_length must be >= 0, got {shortest_path_length}")
    tau_d, tau_c = np.atleast_1d(np.asarray(tau_d, float)), np.atleast_1d(np.asarray(tau_c, float))
    T = len(states)
    dist = np.linalg.norm(states[:, :2] - goal, axis=1)
    count = np.cumsum(states[:, 4] > 0.5)
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(states[:, :2], axis=0), axis=1))])

    def first(mask: np.ndarray) -> int:
        return int(np.argmax(mask)) if mask.any() else T

    reach = np.array([first(dist < d) for d in tau_d])  # (n_d,) index of the first state inside tau_d
    fail = np.array([first(count >= c) for c in tau_c])  # (n_c,) index of the state using up tau_c
    success = reach[:, None] < fail[None, :]
    stop = np.minimum(np.minimum(reach[:, None], fail[None, :]), T - 1)
    p = walked[stop]
    ratio = np.where(np.maximum(l, p) > 0, l / np.maximum(np.maximum(l, p), 1e-300), 1.0)
    progress = np.clip(1.0 - dist[stop] / dist[0], 0.0, 1.0) if dist[0] > 0 else np.ones_like(p)
    return Outcomes(success, success * ratio, progress * ratio, count[stop].astype(np.int64), p)


class NavigationMetrics(Metric):
    """SR, SPL and SoftSPL (percent) on the (tau_d, tau_c) grid and mean collisions of successes.

    Its states are sums, so they reduce correctly across processes (DDP) by summation.
    ``update(states, goals, shortest_path_lengths)`` takes a batch of episodes: a sequence of (T_i, 5)
    logs, (B, 2) goals in metres and (B,) expert path lengths in metres.
    """

    full_state_update = False
    higher_is_better = True
    is_differentiable = False

    def __init__(self, tau_d: Sequence[float] = TAU_D, tau_c: Sequence[float] = TAU_C,
                 collisions_tau_d: float = COLLISIONS_TAU_D, **kwargs):
        super().__init__(**kwargs)
        self.tau_d, self.tau_c = tuple(float(d) for d in tau_d), tuple(float(c) for c in tau_c)
        if not self.tau_d or not self.tau_c or min(self.tau_d) <= 0 or min(self.tau_c) < 1:
            raise ValueError(f"tau_d must be positive and tau_c >= 1, got {self.tau_d} and {self.tau_c}")
        matches = [i for i, d in enumerate(self.tau_d) if math.isclose(d, collisions_tau_d)]
        if not matches:
            raise ValueError(f"collisions_tau_d {collisions_tau_d} is not one of tau_d {self.tau_d}")
        self.collisions_row = matches[0]
        shape = (len(self.tau_d), len(self.tau_c))
        self.add_state("episodes", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("successes", "spl_sum", "spl_sq_sum", "soft_spl_sum", "success_collisions"):
            self.add_state(name, torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, states: Sequence, goals, shortest_path_lengths) -> None:
        goals = np.asarray(goals.cpu() if isinstance(goals, torch.Tensor) else goals, dtype=np.float64)
        lengths = shortest_path_lengths
        lengths = np.asarray(lengths.cpu() if isinstance(lengths, torch.Tensor) else lengths, dtype=np.float64)
        if goals.shape != (len(states), 2) or lengths.shape != (len(states),):
            raise ValueError(f"{len(states)} logs need (B, 2) goals and (B,) shortest path lengths, "
                             f"got {goals.shape} and {lengths.shape}")
        sums = np.zeros((5, len(self.tau_d), len(self.tau_c)))
        for log, goal, l in zip(states, goals, lengths):
            o = episode_outcomes(log, goal, l, self.tau_d, self.tau_c)
            sums += np.stack([o.success, o.spl, o.spl * o.spl, o.soft_spl, o.success * o.collisions])
        t = torch.as_tensor(sums, dtype=torch.float64, device=self.successes.device)
        self.episodes += len(states)
        self.successes += t[0]
        self.spl_sum += t[1]
        self.spl_sq_sum += t[2]
        self.soft_spl_sum += t[3]
        self.success_collisions += t[4]

    def compute(self) -> dict[str, torch.Tensor]:
        """``sr``, ``spl``, ``soft_spl``: (n_d, n_c) percent; ``sr_ci``, ``spl_ci``: (n_d, n_c, 2) 95 % intervals
        in percent; ``mean_collisions``: (n_c,) at collisions_tau_d (NaN where no episode succeeded);
        ``episodes``: the count."""
        n = self.episodes.clamp(min=1)
        row = self.collisions_row
        wins = self.successes[row]
        mean = torch.where(wins > 0, self.success_collisions[row] / wins.clamp(min=1),
                           torch.full_like(wins, float("nan")))
        return {"episodes": self.episodes, "sr": 100 * self.successes / n, "spl": 100 * self.spl_sum / n,
                "soft_spl": 100 * self.soft_spl_sum / n, "mean_collisions": mean,
                "sr_ci": wilson_interval(self.successes, self.episodes),
                "spl_ci": mean_interval(self.spl_sum, self.spl_sq_sum, self.episodes)}
