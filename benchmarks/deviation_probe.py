"""Can the expert's way round furniture be read from what the camera could see? A regression probe.

    python benchmarks/deviation_probe.py [--root data/small] [--samples 20000] [--columns 40] [--fov DEG]

Draws training samples as training does (the train scenes, the default data config's off-path share and start
probability; inputs and labels only, no frames) and fits small MLPs (MSE, deterministic) to the residual of the
expert chunk to the route cue, from
  - route: the goal vector and the route cue;
  - route + depths: the same and a perfect sensor's column depths of the current frame (rays on the traversability
    map, furniture included, over the camera's field of view, capped at inputs.seen_range + plan_margin).
Scored on validation samples drawn as training draws them, and on the validation scenes' off-path starts as
benchmarks/open_loop.py scores policies (ADE / FDE, split by whether the expert leaves the route). Where the
probe with depths is nearer the expert than the route cue, the departure is learnable from one frame's depths and
a policy that fails there fails to learn it; where it is not, the labels (when and which way the expert turns),
not the learner, are what to change.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from flona.config import compose
from flona.data.datamodule import FloNaDataModule
from flona.data.segments import SegmentSampler
from flona.policies.priors import route_reference


def data_module(root: str | None, columns: int) -> tuple[FloNaDataModule, float]:
    """The default Loc-FloDiff(GT) data settings with off-path episodes on, and the chunk's step (metres)."""
    cfg = compose("train", ["+experiment=loc_gt", *([f"data.root={root}"] if root else [])])
    data = dict(cfg.data)
    data.pop("_target_", None)
    data.update(check=False, recovery_episodes=True, obstacle_columns=columns)
    dm = FloNaDataModule(**{k: (dict(v) if hasattr(v, "keys") else v) for k, v in data.items()})
    return dm, float(cfg.model.normalizer.spacing)


def features(sampler: SegmentSampler, scene: str, k: int, t: int, g: int, spacing: float,
             fov: float | None = None) -> tuple[np.ndarray, ...]:
    """(goal vector and route, flat), (columns,) depths in [0, 1] of the range over ``fov`` degrees (None: the
    camera's), (H, 2) expert residual to the cue stepped at ``spacing`` metres."""
    s = sampler.sample(scene, k, t, g, images=False)
    cfg = sampler.inputs.cfg
    route = torch.as_tensor(s["route"])[None]
    cue = route_reference(route, cfg.route_points * cfg.route_spacing, sampler.cfg.horizon, spacing)[0].numpy()
    depths = sampler.obstacle_depths(scene, k, t, fov) / (cfg.seen_range + cfg.plan_margin)
    return (np.concatenate([s["goal_vector"].ravel(), s["route"].ravel()]), depths,
            (s["waypoints"] - cue).astype(np.float32))


def training_set(sampler: SegmentSampler, episodes: list, n: int, share: float, spacing: float, fov: float | None,
                 seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    off = [e for e in episodes if e in sampler.recovery]
    on = [e for e in episodes if e not in sampler.recovery]
    rows = []
    for _ in tqdm(range(n), desc="training samples"):
        pool = off if off and rng.random() < share else on
        scene, k = pool[int(rng.integers(len(pool)))]
        t, g = sampler.draw_indices(rng, len(sampler.trajectory(scene, k)), sampler.recovery.get((scene, k)))
        rows.append(features(sampler, scene, k, t, g, spacing, fov))
    return [np.stack(c).astype(np.float32) for c in zip(*rows)]


def fit(x: np.ndarray, y: np.ndarray, epochs: int, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """An MLP from (N, F) to (N, H, 2), Adam on the mean squared error, inputs standardised; returns the fitted
    predictor (numpy in, numpy out)."""
    torch.manual_seed(seed)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y).flatten(1)
    mx, sx = xt.mean(0), xt.std(0).clamp(min=1e-3)
    net = nn.Sequential(nn.Linear(x.shape[1], 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                        nn.Linear(256, yt.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs)
    for _ in tqdm(range(epochs), desc="fit", leave=False):
        for idx in torch.randperm(len(xt)).split(256):
            loss = ((net((xt[idx] - mx) / sx) - yt[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
    net.eval()
    return lambda v: net((torch.as_tensor(v) - mx) / sx).detach().view(len(v), *y.shape[1:]).numpy()


def table(title: str, val: list[np.ndarray], predicted: dict[str, np.ndarray]) -> None:
    """ADE / FDE (metres) of each predictor on ``val``, over all samples and split by whether the expert leaves
    the route (ends more than 0.3 m from the cue)."""
    cue_fde = np.linalg.norm(val[2][:, -1], axis=-1)
    subsets = (("all", np.ones(len(cue_fde), bool)), ("expert leaves the route", cue_fde > 0.3),
               ("expert stays near it", cue_fde <= 0.3))
    print(f"\n{title}\n| predictor | " + " | ".join(f"{n} (n = {m.sum()}) ADE / FDE m" for n, m in subsets) + " |")
    print("|---|" + "---|" * len(subsets))
    for name, p in predicted.items():
        e = np.linalg.norm(p - val[2], axis=-1)  # (N, H) metres from the expert
        print(f"| {name} | " + " | ".join(f"{e[m].mean():.3f} / {e[m, -1].mean():.3f}" for _, m in subsets) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", help="dataset root (default: the default config's data.root)")
    parser.add_argument("--samples", type=int, default=20000, help="training samples drawn")
    parser.add_argument("--val-samples", type=int, default=4000, help="validation samples drawn as training draws")
    parser.add_argument("--columns", type=int, default=40, help="depth columns over the camera's field of view")
    parser.add_argument("--fov", type=float, help="degrees the depth columns span (default: the camera's)")
    parser.add_argument("--epochs", type=int, default=10, help="passes over the training samples (30: no better)")
    parser.add_argument("--episodes", type=int, default=256, help="validation off-path starts (as open_loop.py)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    dm, spacing = data_module(args.root, args.columns)
    sampler = SegmentSampler(dm.dataset, dm.cfg)
    share = dm.cfg.recovery_share
    train = training_set(sampler, sampler.episodes(dm.train_split), args.samples, share, spacing, args.fov)
    drawn = training_set(sampler, sampler.episodes(dm.val_split), args.val_samples, share, spacing, args.fov, seed=1)
    starts = [e for e in sampler.episodes(dm.val_split) if e in sampler.recovery]
    np.random.default_rng(0).shuffle(starts)  # the same starts as open_loop.py
    starts = starts[:args.episodes]
    off_path = [np.stack(c) for c in zip(*[features(sampler, s, k, 0, int(sampler.recovery[(s, k)]["frames_to_goal"])
                                                    - 1, spacing, args.fov) for s, k in starts])]
    inputs = {"route": lambda d: d[0], "route + depths": lambda d: np.concatenate([d[0], d[1]], 1)}
    probes = {name: fit(build(train), train[2], args.epochs) for name, build in inputs.items()}
    span = f"{args.fov:g} deg" if args.fov else "the camera's field of view"
    print(f"{dm.root}: {len(train[0])} training samples, {args.columns} depth columns over {span}")
    for title, val in ((f"{len(drawn[0])} validation samples drawn as training draws them", drawn),
                       (f"{len(starts)} validation off-path starts (benchmarks/open_loop.py's)", off_path)):
        predicted = {"route cue (zero residual)": np.zeros_like(val[2])}
        predicted.update({f"probe: {name}": probes[name](inputs[name](val).astype(np.float32)) for name in inputs})
        table(title, val, predicted)


if __name__ == "__main__":
    main()
