"""Open loop on the validation scenes' off-path starts: the policy's chunks and the route cue against the expert.

    python benchmarks/open_loop.py --run outputs/train/<run> [--root DATA_ROOT] [--episodes 256] [--samples 2]
                                   [--frames own|swapped] [--steps K]

The off-path episodes of a generated world start beside the expert path (displaced, turned) or on the
floor-plan route shortly before furniture blocks it (worlds.md); from there the expert goes back or round.
Each sample is such an episode's first frame with its own goal, as training draws it. Printed: the ADE / FDE
(metres) of the policy's chunk (``--samples`` averaged) and of the route cue stepped at 0.045 m (a zero
residual: planning on the floor plan), and the share of samples where the policy is nearer the expert, over
all samples and split by whether the expert ends more than 0.3 m from the route cue (the expert leaves the
route: avoidance). A policy that reads what the plan leaves out is nearer the expert there. ``--frames swapped``
gives each sample the camera frames of another start (the next one in its batch of 16) and keeps the rest of
its inputs: where the errors do not change, the policy does not read its frames. ``--steps 0`` scores a
residual-head checkpoint's mean alone (``model.heads.residual``; no denoising).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torch.utils.data import default_collate

from flona.data.datamodule import FloNaDataModule
from flona.data.segments import SegmentSampler
from flona.policies import FloDiffPolicy


def off_path_starts(run: Path, root: str | None, episodes: int, seed: int = 0) -> tuple[SegmentSampler, list]:
    """The run's data settings with off-path episodes on; up to ``episodes`` of the val split, seeded."""
    data = OmegaConf.to_container(OmegaConf.load(run / ".hydra" / "config.yaml").data, resolve=True)
    data.pop("_target_", None)
    data.update(check=False, recovery_episodes=True, **({"root": root} if root else {}))
    dm = FloNaDataModule(**data)
    sampler = SegmentSampler(dm.dataset, dm.cfg)
    starts = [e for e in sampler.episodes(dm.val_split) if e in sampler.recovery]
    if not starts:
        raise SystemExit(f"{dm.root} has no off-path episodes in its {dm.val_split} split")
    np.random.default_rng(seed).shuffle(starts)
    return sampler, starts[:episodes]


def errors(policy: FloDiffPolicy, sampler: SegmentSampler, starts: list, samples: int, batch: int = 16,
           swap_frames: bool = False) -> np.ndarray:
    """(N, 4): policy ADE, route ADE, policy FDE, route FDE in metres."""
    rows = []
    for i in range(0, len(starts), batch):
        b = default_collate([sampler.sample(s, k, 0, int(sampler.recovery[(s, k)]["frames_to_goal"]) - 1)
                             for s, k in starts[i:i + batch]])
        if swap_frames:
            b["obs_images"] = b["obs_images"].roll(1, dims=0)
        chunk = policy.predict_action_chunk(b, num_samples=samples, generator=torch.Generator().manual_seed(i),
                                            frame="robot")
        route = policy.prior({k: v.float() if torch.is_tensor(v) else v for k, v in b.items()})
        e_pol = (chunk - b["waypoints"]).norm(dim=-1)  # (B, H) metres
        e_route = (route - b["waypoints"]).norm(dim=-1)
        rows.append(torch.stack([e_pol.mean(1), e_route.mean(1), e_pol[:, -1], e_route[:, -1]], 1).numpy())
    return np.concatenate(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, type=Path, help="a training run dir (.hydra/, checkpoints/last.ckpt)")
    parser.add_argument("--root", help="dataset root (default: the run's data.root)")
    parser.add_argument("--episodes", type=int, default=256)
    parser.add_argument("--samples", type=int, default=2, help="diffusion samples averaged per chunk (rollouts: 2)")
    parser.add_argument("--frames", choices=["own", "swapped"], default="own",
                        help="swapped: each start gets another start's camera frames")
    parser.add_argument("--steps", type=int, help="denoising steps (default: the checkpoint's; 0: the residual "
                        "head's mean alone)")
    args = parser.parse_args()
    policy = FloDiffPolicy.load_from_checkpoint(args.run / "checkpoints" / "last.ckpt", map_location="cpu").eval()
    try:
        policy.set_sampler(num_inference_steps=args.steps, keys=("--sampler", "--steps"))
    except ValueError as error:
        raise SystemExit(str(error)) from None
    if policy.action_prior != "route":
        raise SystemExit("the run's policy has no route cue (model.action_prior != route): nothing to compare with")
    sampler, starts = off_path_starts(args.run, args.root, args.episodes)
    if args.frames == "swapped" and len(starts) < 2:
        raise SystemExit("--frames swapped needs at least 2 starts")
    e = errors(policy, sampler, starts, args.samples, swap_frames=args.frames == "swapped")
    steps = "the head's mean alone" if not policy.denoise else f"{policy.diffusion_cfg.num_inference_steps} steps"
    print(f"{args.run}: {len(e)} off-path starts of the validation scenes, {args.samples} samples averaged, "
          f"{args.frames} frames, {steps}")
    print("| samples | n | policy ADE / FDE m | route cue ADE / FDE m | policy nearer % |\n|---|---|---|---|---|")
    for name, m in (("all", np.ones(len(e), bool)), ("expert leaves the route (> 0.3 m at the end)", e[:, 3] > 0.3),
                    ("expert stays near the route", e[:, 3] <= 0.3)):
        print(f"| {name} | {m.sum()} | {e[m, 0].mean():.3f} / {e[m, 2].mean():.3f} | "
              f"{e[m, 1].mean():.3f} / {e[m, 3].mean():.3f} | {100 * (e[m, 0] < e[m, 1]).mean():.0f} |")


if __name__ == "__main__":
    main()
