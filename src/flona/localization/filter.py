"""Pose from predicted column depths: single-frame matching against a ray table, and a histogram filter.

Matching (F3Loc): the N column depths become rays (distance = depth / cos(column angle)), linearly
interpolated at angles 10 degrees apart across the field of view (as many as it covers, or a given odd
number); every cell x orientation of the table scores likelihood exp(-L1 / temperature), L1 = the sum of
absolute ray differences in metres; the pose is the argmax (0.1 m, 10 degrees).

Matching on depth distributions (per-column uncertainty): an observation may instead be each column's
probabilities over depth bins; the cost of a pose is then the negative log-likelihood of the table's column
depths under them (each ray's distribution the mixture of its neighbouring columns', as the depths are
interpolated; per bin, floored so that one confident wrong column cannot veto a pose), and the
likelihood exp(-cost / temperature). A column the network is unsure of (furniture in front of the wall it
must see through) then weighs little; a sharp one much.

Calibration: the temperature that makes the normalised likelihood over the table best predict the true
(cell, orientation) of held-out frames (least mean negative log-likelihood over a grid of candidates).

Fusion: frames taken at known poses relative to the current one (the robot's odometry) are matched
together: each frame's cost volume is re-indexed by the current pose it implies (``moved_to_current``) and
the volumes are summed, so a candidate pose must explain every frame (F3Loc's multi-view idea, on the table).

Filtering: a histogram over (cell, orientation); each step shifts it by the odometry (in the robot frame
of the previous pose) with Gaussian motion noise, multiplies it by the frame's likelihood and normalises.
The belief is kept as log probabilities.
"""

from __future__ import annotations

import cv2
import numpy as np

from flona.planning.raycast import column_angles
from flona.localization.table import RayTable

_TRUNCATE = 3.0  # motion kernels are cut at this many standard deviations
TEMPERATURE_CANDIDATES = tuple(float(v) for v in np.geomspace(0.05, 100.0, 23))  # metres, for calibration


class TableMatcher:
    """Scores observations of one frame against every (cell, orientation) of one ray table.

    An observation is (N,) column depths in metres (cost: the rays' L1, metres) or, with ``bin_edges``,
    (N, K) probabilities of each column's depth over the K bins those (K + 1,) metres bound (cost: the
    negative log-likelihood, nats, of the table's depths; each ray's bin probabilities mixed with ``floor`` x
    uniform over the bins).

    ``fov``: horizontal field of view of the frames, degrees; ``num_columns``: columns per frame;
    ``ray_spacing``: degrees between rays (a multiple of the table's orientation step); ``num_rays``:
    an odd number of rays, or None for as many as the field of view covers; ``temperature``: lambda of
    exp(-cost / lambda) (metres or nats).
    """

    def __init__(self, table: RayTable, fov: float, num_columns: int = 40, ray_spacing: float = 10.0,
                 num_rays: int | None = None, temperature: float = 40.0, bin_edges: np.ndarray | None = None,
                 floor: float = 1e-3):
        step = 360.0 / table.n_orientations
        ratio = ray_spacing / step
        if ray_spacing <= 0 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"ray_spacing ({ray_spacing} deg) must be a positive multiple of the table's "
                             f"orientation step ({step} deg)")
        if not temperature > 0:
            raise ValueError(f"temperature must be positive, got {temperature}")
        covered = int(np.floor(fov / 2 / ray_spacing + 1e-9))
        if num_rays is None:
            num_rays = 2 * covered + 1
        if num_rays < 1 or num_rays % 2 == 0:
            raise ValueError(f"num_rays must be a positive odd number, got {num_rays}")
        half = num_rays // 2
        if half > covered:
            raise ValueError(f"{num_rays} rays {ray_spacing} deg apart span {2 * half * ray_spacing} deg, "
                             f"more than the field of view ({fov} deg) covers")
        self.table = table
        self.fov, self.num_columns, self.temperature = float(fov), int(num_columns), float(temperature)
        steps = np.arange(-half, half + 1)
        self.offsets = tuple(int(i) for i in steps * int(round(ratio)))  # table index steps, ccw positive
        self.ray_angles = np.radians(steps * ray_spacing)  # (V,) relative to the heading
        cols = column_angles(num_columns, fov)  # decreasing: left to right
        self._cos = np.cos(cols)
        ascending = np.argsort(cols)
        eye = np.eye(num_columns)
        # (V, N) linear interpolation in angle (clamped at the outermost column centres)
        self._interp = np.stack([np.interp(self.ray_angles, cols[ascending], eye[j][ascending])
                                 for j in range(num_columns)], axis=1)
        self.bin_edges = None if bin_edges is None else np.asarray(bin_edges, np.float64)
        if self.bin_edges is not None and (self.bin_edges.ndim != 1 or len(self.bin_edges) < 3
                                           or not (np.diff(self.bin_edges) > 0).all()):
            raise ValueError(f"bin_edges must be at least 3 increasing metres, got {bin_edges}")
        if not 0 < floor < 1:
            raise ValueError(f"floor must lie in (0, 1), got {floor}")
        self.floor = float(floor)

    def rays_from_depths(self, depths: np.ndarray) -> np.ndarray:
        """(..., N) column depths, metres -> (..., V) ray distances at ``ray_angles``, metres."""
        depths = np.asarray(depths, dtype=np.float64)
        if depths.shape[-1] != self.num_columns:
            raise ValueError(f"expected {self.num_columns} column depths, got shape {depths.shape}")
        if not np.isfinite(depths).all():
            raise ValueError("column depths contain NaN or inf")
        return (depths / self._cos) @ self._interp.T

    def log_likelihood(self, observation: np.ndarray) -> np.ndarray:
        """One frame's observation (see the class) -> (Gy, Gx, O) float32 log-likelihood -cost / temperature
        (-inf in skipped cells)."""
        return self.cost(observation) * np.float32(-1.0 / self.temperature)

    def cost(self, observation: np.ndarray) -> np.ndarray:
        """(Gy, Gx, O) float32 cost of every cell and orientation (+inf in skipped cells): ``ray_l1`` of (N,)
        column depths, ``bin_nll`` of (N, K) bin probabilities."""
        return self.bin_nll(observation) if np.ndim(observation) == 2 else self.ray_l1(observation)

    def bin_nll(self, probs: np.ndarray) -> np.ndarray:
        """(N, K) column depth-bin probabilities -> (Gy, Gx, O) float32 negative log-likelihood (nats, summed
        over the rays) of the column depths every cell and orientation of the table implies (+inf in skipped
        cells). A ray reaching the table's max range scores the mass at or beyond it."""
        if self.bin_edges is None:
            raise ValueError("matching bin probabilities needs the bins' edges (TableMatcher(bin_edges=...))")
        probs = np.asarray(probs, dtype=np.float64)
        n_bins = len(self.bin_edges) - 1
        if probs.shape != (self.num_columns, n_bins):
            raise ValueError(f"expected ({self.num_columns}, {n_bins}) bin probabilities, got shape {probs.shape}")
        if not (np.isfinite(probs).all() and (probs >= 0).all() and (probs.sum(-1) > 0).all()):
            raise ValueError("bin probabilities must be finite, non-negative and not all zero per column")
        rays = self._interp @ (probs / probs.sum(-1, keepdims=True))  # (V, K): neighbouring columns' mixture
        rays = (1 - self.floor) * rays + self.floor / n_bins
        scales = np.cos(self.ray_angles)  # a table ray times this is the column depth the bins describe
        centres = (self.bin_edges[:-1] + self.bin_edges[1:]) / 2
        beyond = np.stack([rays[k, centres >= self.table.max_range * scales[k]].sum() for k in range(len(rays))])
        # (V, K + 1) nats per bin and the far symbol; per bin, not per metre: the bins are even in d^exponent,
        # the measure in which the network's errors are even (a density per metre would favour near depths)
        cost = -np.log(np.concatenate([rays, np.maximum(beyond, self.floor)[:, None]], axis=1)).astype(np.float32)
        index = self.table.binned_windows(self.offsets, scales, self.bin_edges)  # (V, C, O)
        total = np.zeros(index.shape[1:], np.float32)
        for k in range(len(index)):
            total += cost[k][index[k]]
        return self._on_table(total)

    def ray_l1(self, depths: np.ndarray) -> np.ndarray:
        """(N,) column depths, metres -> (Gy, Gx, O) float32 L1 distance (metres, summed over the rays) to
        every cell and orientation of the table (+inf in skipped cells)."""
        if np.ndim(depths) != 1:
            raise ValueError(f"expected the (N,) column depths of one frame, got shape {np.shape(depths)}")
        rays = np.minimum(self.rays_from_depths(depths), self.table.max_range).astype(np.float32)
        _, windows = self.table.windows(self.offsets)  # (V, C, O)
        l1, diff = np.zeros(windows.shape[1:], np.float32), np.empty(windows.shape[1:], np.float32)
        for k, ray in enumerate(rays):  # contiguous in-place passes: far faster than a sum over a short axis
            np.subtract(windows[k], ray, out=diff)
            np.abs(diff, out=diff)
            l1 += diff
        return self._on_table(l1)

    def _on_table(self, valid_costs: np.ndarray) -> np.ndarray:
        """(C, O) costs of the table's valid cells (``RayTable.windows`` order) -> (Gy, Gx, O), +inf elsewhere."""
        flat, _ = self.table.windows(self.offsets)
        gy, gx, n_orient = self.table.shape
        out = np.full((gy * gx, n_orient), np.inf, dtype=np.float32)
        out[flat] = valid_costs
        return out.reshape(gy, gx, n_orient)

    def nll_per_temperature(self, observation: np.ndarray, pose,
                            candidates=TEMPERATURE_CANDIDATES) -> np.ndarray | None:
        """(K,) negative log-likelihood of the true ``pose`` [x, y, yaw]'s (cell, orientation) under the
        likelihood exp(-cost / lambda), normalised over the table, for each lambda in ``candidates``;
        None when the pose's cell is skipped by the table."""
        r, c = self.table.nearest_cell(np.asarray(pose[:2], dtype=np.float64))
        if not self.table.valid[r, c]:
            return None
        o = int(round(float(pose[2]) / self.table.orientation_step)) % self.table.n_orientations
        cost = self.cost(observation)
        true, seen = float(cost[r, c, o]), cost[np.isfinite(cost)].astype(np.float64)
        low = seen.min()
        excess = seen - low
        # log sum exp(-L1 / lam), shifted by the smallest L1 for stability; one candidate at a time keeps
        # memory at one table's worth (validation runs this per frame)
        return np.array([(true - low) / lam + np.log(np.exp(-excess / lam).sum()) for lam in candidates])

    def localize(self, observation: np.ndarray) -> np.ndarray:
        """One frame's observation -> (3,) most likely pose [x, y, yaw] (metres, radians)."""
        return argmax_pose(self.table, -self.cost(observation))

    def fused_cost(self, observations: np.ndarray, relative: np.ndarray) -> np.ndarray:
        """Observations of F frames ((F, N) depths or (F, N, K) bin probabilities) taken at ``relative`` (F, 3)
        poses [dx, dy, dtheta] in the robot frame of the current one (``relative_motion(current, frame)``; the
        current frame's is 0) -> (Gy, Gx, O) float32 cost summed over the frames, indexed by the current pose
        (+inf where a frame's pose is off the table's valid cells)."""
        observations, relative = np.asarray(observations), np.asarray(relative, dtype=np.float64)
        if observations.ndim not in (2, 3) or relative.shape != (len(observations), 3) or len(observations) == 0:
            raise ValueError(f"expected (F, N) depths or (F, N, K) bin probabilities and (F, 3) relative poses, got "
                             f"shapes {observations.shape} and {relative.shape}")
        total = np.zeros(self.table.shape, np.float32)
        for obs, rel in zip(observations, relative):
            total += moved_to_current(self.table, self.cost(obs), rel)
        return total

    def localize_fused(self, observations: np.ndarray, relative: np.ndarray) -> np.ndarray:
        """(3,) most likely current pose [x, y, yaw] of frames fused as ``fused_cost`` takes them."""
        return argmax_pose(self.table, -self.fused_cost(observations, relative))


def moved_to_current(table: RayTable, volume: np.ndarray, relative, fill: float = np.inf) -> np.ndarray:
    """A (Gy, Gx, O) ``volume`` over the poses of a frame taken at ``relative`` (3,) [dx, dy, dtheta] (metres
    ahead / left of the current pose, radians) re-indexed by the current pose: ``out[r, c, o]`` = the value at
    the cell and orientation the frame was taken from if the current pose is (r, c, o), rounded to the grid;
    ``fill`` where that lies off the grid."""
    dx, dy, dtheta = (float(v) for v in relative)
    if not np.isfinite([dx, dy, dtheta]).all():
        raise ValueError(f"relative pose must be finite, got {relative}")
    gy, gx, n = table.shape
    if volume.shape != (gy, gx, n):
        raise ValueError(f"volume shape {volume.shape} does not match the table {table.shape}")
    theta = np.arange(n) * table.orientation_step
    cols = np.rint((np.cos(theta) * dx - np.sin(theta) * dy) / table.cell).astype(int)
    rows = np.rint((np.sin(theta) * dx + np.cos(theta) * dy) / table.cell).astype(int)
    turn = int(np.rint(dtheta / table.orientation_step))
    out = np.full(volume.shape, fill, volume.dtype)
    for o in range(n):
        r, c = rows[o], cols[o]
        if abs(r) < gy and abs(c) < gx:
            out[max(0, -r):gy - max(0, r), max(0, -c):gx - max(0, c), o] = \
                volume[max(0, r):gy - max(0, -r), max(0, c):gx - max(0, -c), (o + turn) % n]
    return out


def calibrated_temperature(nll: np.ndarray, candidates=TEMPERATURE_CANDIDATES) -> float:
    """The candidate lambda (metres) of least mean negative log-likelihood; ``nll`` (M, K) rows of
    ``TableMatcher.nll_per_temperature`` for M held-out frames."""
    nll = np.asarray(nll, dtype=np.float64)
    if nll.ndim != 2 or nll.shape[1] != len(candidates) or nll.shape[0] == 0:
        raise ValueError(f"nll must be (M, {len(candidates)}) with M > 0, got shape {nll.shape}")
    return float(candidates[int(np.argmin(nll.mean(axis=0)))])


def apply_motion(pose: np.ndarray, odometry) -> np.ndarray:
    """(3,) the pose reached from ``pose`` [x, y, yaw] by ``odometry`` [dx, dy, dtheta] (metres along / left of
    its heading, radians): the inverse of ``relative_motion``."""
    x, y, yaw = (float(v) for v in pose)
    dx, dy, dtheta = (float(v) for v in odometry)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, yaw + dtheta])


def relative_motion(previous: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Odometry (3,) [dx, dy, dtheta] from pose ``previous`` to ``current`` ([x, y, yaw] each): metres
    along / left of the previous heading (R(-yaw) @ (p - p_prev)), radians wrapped to [-pi, pi)."""
    previous, current = np.asarray(previous, dtype=np.float64), np.asarray(current, dtype=np.float64)
    if previous.shape != (3,) or current.shape != (3,):
        raise ValueError(f"poses must be (3,) [x, y, yaw], got {previous.shape} and {current.shape}")
    c, s = np.cos(previous[2]), np.sin(previous[2])
    dx, dy = current[:2] - previous[:2]
    dtheta = (current[2] - previous[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, dtheta])


def argmax_pose(table: RayTable, scores: np.ndarray) -> np.ndarray:
    """(3,) pose [x, y, yaw] of the largest entry of a (Gy, Gx, O) score volume on ``table``."""
    r, c, o = np.unravel_index(int(np.argmax(scores)), scores.shape)
    return table.pose_of(r, c, o)


def _gaussian_taps(offsets: np.ndarray, shift: float, sigma: float) -> np.ndarray:
    """float32 correlation taps at integer ``offsets`` that move mass by ``shift`` cells with Gaussian
    spread ``sigma`` cells (sum 1): out[i] = sum_j taps[j] * in[i + offsets[j]]."""
    logw = -0.5 * ((offsets + shift) / sigma) ** 2
    w = np.exp(logw - logw.max())
    return (w / w.sum()).astype(np.float32)


class HistogramFilter:
    """Bayes filter over the (cell, orientation) histogram of ``matcher``'s table.

    ``sigma_xy`` metres and ``sigma_theta`` radians: standard deviations of the Gaussian motion noise.
    """

    def __init__(self, matcher: TableMatcher, sigma_xy: float = 0.1, sigma_theta: float = 0.1):
        if not (sigma_xy > 0 and sigma_theta > 0):
            raise ValueError(f"motion noise must be positive, got sigma_xy={sigma_xy}, sigma_theta={sigma_theta}")
        self.matcher = matcher
        self.table = matcher.table
        self.sigma_xy, self.sigma_theta = float(sigma_xy), float(sigma_theta)
        self._valid = self.table.valid
        self.reset()

    def reset(self) -> None:
        """Uniform belief over the valid cells and all orientations."""
        n_valid = int(self._valid.sum())
        if n_valid == 0:
            raise ValueError("the ray table has no valid cells")
        uniform = -np.log(n_valid * self.table.n_orientations)
        self.log_belief = np.broadcast_to(np.where(self._valid[:, :, None], uniform, -np.inf),
                                          self.table.shape).astype(np.float32)

    def reset_around(self, pose, sigma_xy: float, sigma_theta: float) -> None:
        """Belief a Gaussian around ``pose`` (3,) [x, y, yaw] (metres, radians) with standard deviations
        ``sigma_xy`` metres and ``sigma_theta`` radians, over the valid cells and all orientations."""
        x, y, yaw = (float(v) for v in pose)
        if not np.isfinite([x, y, yaw]).all():
            raise ValueError(f"pose must be finite, got {pose}")
        if not (sigma_xy > 0 and sigma_theta > 0):
            raise ValueError(f"spread must be positive, got sigma_xy={sigma_xy}, sigma_theta={sigma_theta}")
        t = self.table
        gy, gx, n = t.shape
        xy = t.cell_xy(*np.meshgrid(np.arange(gy), np.arange(gx), indexing="ij"))  # (Gy, Gx, 2)
        d2 = ((xy[..., 0] - x) ** 2 + (xy[..., 1] - y) ** 2) / sigma_xy ** 2
        dtheta = (np.arange(n) * t.orientation_step - yaw + np.pi) % (2 * np.pi) - np.pi
        log_belief = -0.5 * (d2[:, :, None] + (dtheta / sigma_theta)[None, None, :] ** 2)
        log_belief[~self._valid] = -np.inf
        self.log_belief = log_belief.astype(np.float32)
        self._normalise()

    def predict(self, odometry) -> None:
        """Motion update by ``odometry`` (dx, dy, dtheta): metres along / left of the previous heading and
        radians counter-clockwise, with Gaussian noise."""
        dx, dy, dtheta = (float(v) for v in odometry)
        if not np.isfinite([dx, dy, dtheta]).all():
            raise ValueError(f"odometry must be finite, got {odometry}")
        t, n = self.table, self.table.n_orientations
        top = self.log_belief.max()
        planes = np.ascontiguousarray(np.exp(self.log_belief - top, dtype=np.float32).transpose(2, 0, 1))
        theta = np.arange(n) * t.orientation_step  # (O, Gy, Gx) planes: max 1
        shift_x = (np.cos(theta) * dx - np.sin(theta) * dy) / t.cell  # cells along columns, per orientation
        shift_y = (np.sin(theta) * dx + np.cos(theta) * dy) / t.cell  # cells along rows
        sigma = self.sigma_xy / t.cell
        half = int(np.ceil(max(np.abs(shift_x).max(), np.abs(shift_y).max()) + _TRUNCATE * sigma))
        offsets = np.arange(-half, half + 1, dtype=np.float64)
        moved = np.empty_like(planes)
        for o in range(n):  # OpenCV's separable correlation: zero outside the grid (mass may leave it)
            cv2.sepFilter2D(planes[o], -1, _gaussian_taps(offsets, shift_x[o], sigma),
                            _gaussian_taps(offsets, shift_y[o], sigma), dst=moved[o], borderType=cv2.BORDER_CONSTANT)
        shift_o = (dtheta / t.orientation_step + n / 2) % n - n / 2
        sigma_o = self.sigma_theta / t.orientation_step
        half_o = min(int(np.ceil(abs(shift_o) + _TRUNCATE * sigma_o)), n // 2)
        taps = _gaussian_taps(np.arange(-half_o, half_o + 1, dtype=np.float64), shift_o, sigma_o)
        flat = moved.reshape(n, -1)
        wrapped = np.concatenate([flat[n - half_o:], flat, flat[:half_o]])  # orientations are circular
        turned = cv2.sepFilter2D(wrapped, -1, np.ones(1, np.float32), taps)[half_o:half_o + n]
        belief = np.ascontiguousarray(turned.reshape(n, *t.shape[:2]).transpose(1, 2, 0))
        belief[~self._valid] = 0.0
        total = float(belief.sum(dtype=np.float64))
        if not total > 0:  # all mass moved off the grid: start over from uniform
            self.reset()
            return
        with np.errstate(divide="ignore"):
            np.log(belief, out=belief)
        belief += top - np.log(total)  # normalised
        self.log_belief = belief

    def update(self, log_likelihood: np.ndarray) -> None:
        """Measurement update by a (Gy, Gx, O) log-likelihood volume."""
        if log_likelihood.shape != self.log_belief.shape:
            raise ValueError(f"log-likelihood shape {log_likelihood.shape} does not match the belief "
                             f"{self.log_belief.shape}")
        self.log_belief = self.log_belief + log_likelihood.astype(np.float32, copy=False)
        self._normalise()

    def step(self, observation: np.ndarray, odometry=None) -> np.ndarray:
        """Predict by ``odometry`` (skipped when None, e.g. at the first frame), update by one frame's
        ``observation`` (``TableMatcher``: (N,) column depths or (N, K) bin probabilities); returns the most
        likely pose (3,) [x, y, yaw]."""
        if odometry is not None:
            self.predict(odometry)
        self.update(self.matcher.log_likelihood(observation))
        return self.estimate()

    def estimate(self) -> np.ndarray:
        """(3,) most likely pose [x, y, yaw] under the current belief."""
        return argmax_pose(self.table, self.log_belief)

    def _normalise(self) -> None:
        top = self.log_belief.max()
        if not np.isfinite(top):  # all mass lost (moved off the grid): start over from uniform
            self.reset()
            return
        self.log_belief -= np.float32(top + np.log(np.exp(self.log_belief - top).sum(dtype=np.float64)))
