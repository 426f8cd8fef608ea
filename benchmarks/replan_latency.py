"""FloDiff re-planning latency and rate, stage by stage, with and without the encodings kept between re-plans.

    python benchmarks/replan_latency.py [--ckpt PATH] [--samples 1 2 8 30] [--batches 1 16] [--ddpm 3] [--ddim 3]
                                        [--repeats 3] [--threads 2] [--clock wall|cpu] [--compile]
                                        [--accuracy DATA_ROOT] [--sensor OBSTACLE_CKPT]

The model is the default Loc-FloDiff (``+experiment=loc_gt``, randomly initialised: the cost does not
depend on the weights) or the checkpoint ``--ckpt``. One re-plan of B observations, timed by stage:

  frames    the observation encoder psi on the frames it has to encode (with ``model.depth_sensor``, e2e
            also holds the depth sensor on the current frames)
  plan      the floor-plan encoder phi
  fusion    input checks, the fusion transformer and the condition c_t
  unet      the denoising U-Net, every step (B x samples chunks)
  sched     the scheduler's steps (with one noise generator per observation, as the rollout agent uses)

in three ways of feeding the policy:

  images     the images every time (C+1 frames and the floor plan per observation per re-plan)
  robot      tokens kept: one new frame per re-plan (a robot re-planning at every frame), the floor-plan
             token once per scene
  rollout    tokens kept, C+1 new frames per re-plan (the rollout protocol executes 16 waypoints per plan,
             more than C, so every context frame is new), the floor-plan token once per scene

Each stage's time is the fastest of ``--repeats`` runs (the machine may be shared: the fastest is the code's
own cost) and ``e2e`` the fastest end-to-end re-plan (the encoders on the new frames, then
``predict_action_chunk``). ``--ddpm k`` and ``--ddim k`` add DDPM and DDIM with k steps
(``evaluation.sampler=ddpm|ddim evaluation.diffusion_steps=k``) next to the model's own sampler.
``--clock wall`` (default) times latency; ``--clock cpu`` times the process's CPU time instead, which a
busy machine does not inflate (with ``--threads 1`` it is the single-core latency of an idle machine; with
more threads it adds up the threads). After the table: no_grad vs inference mode,
channels-last encoders vs not, bfloat16 autocast (for information: other numerics, not used), and with
``--compile`` the U-Net under torch.compile (compile time and step time, to see whether it pays back
within an evaluation). ``--accuracy DATA_ROOT`` (with ``--ckpt``) prints what fewer steps cost offline: the
ADE / FDE (m) of the chunks (2 samples averaged) against the expert on 128 validation samples of that
dataset, for each sampler. ``--sensor`` (an ``+experiment=obstacle_depth`` checkpoint) adds the obstacle sensor
of the camera recipe (``evaluation.obstacles.sensor=network``): its ms on the current frame of each of the B
observations (``evaluation.obstacles.frames_between=0``, the default: one frame per plan) and the re-plan's rate
with it, for every row (the route memory's A* over the sightings is not timed).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch

MODES = ("images", "robot", "rollout")
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
clock = CLOCKS["wall"]


def fastest(fn, repeats: int) -> float:
    """Milliseconds of the fastest of ``repeats`` calls, after one untimed call."""
    fn()
    times = []
    for _ in range(repeats):
        start = clock()
        fn()
        times.append(clock() - start)
    return 1e3 * min(times)


def load_policy(ckpt: str | None):
    from hydra.utils import instantiate

    from flona.config import compose
    from flona.policies import FloDiffPolicy

    if ckpt:
        return FloDiffPolicy.load_from_checkpoint(ckpt, map_location="cpu").eval()
    torch.manual_seed(0)
    return instantiate(compose("train", ["+experiment=loc_gt"]).model).eval()


def synthetic_batch(policy, b: int) -> dict:
    """B observations in the batch contract (images; relative inputs included)."""
    g = torch.Generator().manual_seed(0)
    s, t = policy.image_size, policy.context_size + 1
    position = torch.rand(b, 2, generator=g) * 8 - 4
    yaw = torch.rand(b, generator=g) * 6.28 - 3.14
    return dict(obs_images=torch.randn(b, t, 3, s, s, generator=g), floor_plan=torch.randn(b, 3, s, s, generator=g),
                position=position, yaw=yaw, heading_point=position + 0.27 * torch.stack([yaw.cos(), yaw.sin()], -1),
                goal=torch.rand(b, 2, generator=g) * 8 - 4, goal_vector=torch.rand(b, 3, generator=g) * 2 - 1,
                route=torch.rand(b, policy.inputs_cfg.route_points, 2, generator=g) * 2 - 1)


def token_batch(policy, batch: dict) -> dict:
    """The same observations with the frames and the floor plan replaced by their tokens."""
    images = batch["obs_images"]
    out = {k: v for k, v in batch.items() if k not in ("obs_images", "floor_plan")}
    out["obs_tokens"] = policy.encode_frames(images.flatten(0, 1)).view(*images.shape[:2], -1)
    if policy.sensor_columns:  # model.depth_sensor: the current frames' column depths come with the tokens
        out["camera_depths"] = policy.camera_depths(images[:, -1])
    if policy.plan_token_source is not None:
        current = images[:, -1] if policy.plan_token_source == "rgb_and_plan" else None
        out["plan_token"] = policy.encode_floor_plan(batch["floor_plan"], current)
    return out


def new_frames(batch: dict, mode: str) -> torch.Tensor:
    """(N, 3, S, S): the frames a re-plan encodes in ``mode``."""
    images = batch["obs_images"]
    return images[:, -1] if mode == "robot" else images.flatten(0, 1)


def plan_encoded(policy, mode: str) -> bool:
    """Whether a re-plan in ``mode`` runs phi: always with images; with tokens kept only where the token
    depends on the current frame (rgb_and_plan)."""
    source = policy.plan_token_source
    return source is not None and (mode == "images" or source == "rgb_and_plan")


def encode_plan(policy, batch: dict) -> torch.Tensor:
    current = batch["obs_images"][:, -1] if policy.plan_token_source == "rgb_and_plan" else None
    return policy.inference_net.encode_floor_plan(batch["floor_plan"], current)


def encoder_stages(policy, batch: dict, mode: str, repeats: int) -> dict:
    """ms of psi and phi for one re-plan in ``mode``."""
    frames = new_frames(batch, mode)
    out = {"frames": fastest(lambda: policy.inference_net.encode_frames(frames), repeats), "plan": 0.0}
    if plan_encoded(policy, mode):
        out["plan"] = fastest(lambda: encode_plan(policy, batch), repeats)
    return out


def fusion_stage(policy, tokens: dict, repeats: int) -> float:
    net = policy.inference_net
    keys = policy._input_keys(training=False, batch=tokens)
    return fastest(lambda: policy._encode(net, policy._prepare(tokens, keys)), repeats)


def denoise_stages(policy, tokens: dict, samples: int, repeats: int) -> tuple[float, float]:
    """ms of the U-Net and of the scheduler over all steps of one re-plan (the policy's ``_sample`` loop)."""
    from diffusers.utils.torch_utils import randn_tensor

    net = policy.inference_net
    keys = policy._input_keys(training=False, batch=tokens)
    cond = policy._encode(net, policy._prepare(tokens, keys)).cond.repeat_interleave(samples, dim=0)
    scheduler = policy.sample_scheduler
    best = [float("inf"), float("inf")]
    for _ in range(repeats + 1):
        b = tokens["goal"].shape[0]
        generators = [torch.Generator().manual_seed(i) for i in range(b) for _ in range(samples)]
        x = randn_tensor((b * samples, policy.horizon, 2), generator=generators, dtype=torch.float32)
        unet = sched = 0.0
        for t in scheduler.timesteps:
            start = clock()
            eps = net.unet(x, t, cond)
            middle = clock()
            x = scheduler.step(eps, t, x, generator=generators).prev_sample
            unet, sched = unet + middle - start, sched + clock() - middle
        best = [min(best[0], unet), min(best[1], sched)]
    return 1e3 * best[0], 1e3 * best[1]


def end_to_end(policy, batch: dict, tokens: dict, mode: str, samples: int, repeats: int) -> float:
    b = batch["goal"].shape[0]

    def replan():
        generators = [torch.Generator().manual_seed(i) for i in range(b)]
        if mode == "images":
            return policy.predict_action_chunk(batch, samples, generator=generators, frame="robot")
        policy.encode_frames(new_frames(batch, mode))
        if policy.sensor_columns:
            policy.camera_depths(batch["obs_images"][:, -1])
        if plan_encoded(policy, mode):
            encode_plan(policy, batch)
        return policy.predict_action_chunk(tokens, samples, generator=generators, frame="robot")

    return fastest(replan, repeats)


def sensor_stage(sensor, b: int, repeats: int) -> float:
    """ms of the obstacle sensor on B uint8 frames (the current frame of each observation)."""
    import numpy as np

    frames = np.random.default_rng(0).integers(0, 256, (b, sensor.image_size, sensor.image_size, 3), dtype=np.uint8)
    return fastest(lambda: sensor.read_frames(list(frames)), repeats)


def tricks(policy, repeats: int, compile_unet: bool) -> None:
    """no_grad vs inference mode, channels-last vs not, and optionally torch.compile, on batch 16 / 2 samples."""
    net = policy.inference_net
    batch = synthetic_batch(policy, 16)
    frames = batch["obs_images"].flatten(0, 1)
    with torch.inference_mode():
        tokens = token_batch(policy, batch)
        cond = policy._encode(net, policy._prepare(tokens, policy._input_keys(False, tokens))).cond
    cond = cond.clone().repeat_interleave(2, dim=0)
    x = torch.randn(cond.shape[0], policy.horizon, 2)
    step = policy.sample_scheduler.timesteps[0]
    rows = []
    for name, context in (("no_grad", torch.no_grad), ("inference_mode", torch.inference_mode)):
        with context():
            rows.append((f"U-Net step, 32 chunks, {name}", fastest(lambda: net.unet(x, step, cond), 3 * repeats)))
            rows.append((f"psi, 64 frames, {name}", fastest(lambda: net.encode_frames(frames), repeats)))
    encoder = net.obs_encoder.encoder
    with torch.inference_mode():
        for channels_last in (True, False):
            encoder.channels_last = channels_last
            encoder.backbone.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
            rows.append((f"psi, 64 frames, channels_last={channels_last}",
                         fastest(lambda: net.encode_frames(frames), repeats)))
    encoder.channels_last = policy.hparams.encoder["channels_last"]
    encoder.backbone.to(memory_format=torch.channels_last if encoder.channels_last else torch.contiguous_format)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):  # not used: other numerics
        rows.append(("U-Net step, 32 chunks, bfloat16 autocast", fastest(lambda: net.unet(x, step, cond), 3 * repeats)))
        rows.append(("psi, 64 frames, bfloat16 autocast", fastest(lambda: net.encode_frames(frames), repeats)))
    if compile_unet:
        compiled = torch.compile(net.unet)
        with torch.inference_mode():
            start = time.perf_counter()  # compiling runs in other processes too: wall time
            compiled(x, step, cond)
            rows.append(("torch.compile(U-Net): compile + first call (wall)", 1e3 * (time.perf_counter() - start)))
            rows.append(("U-Net step, 32 chunks, compiled", fastest(lambda: compiled(x, step, cond), 3 * repeats)))
            rows.append(("U-Net step, 32 chunks, eager", fastest(lambda: net.unet(x, step, cond), 3 * repeats)))
    print("\ninference settings (batch 16, 2 samples; ms, fastest of the repeats):")
    for name, ms in rows:
        print(f"  {name:48} {ms:9.1f}")


def accuracy(policy, root: str, samplers: list[tuple[str, int]]) -> None:
    """ADE / FDE (m, robot frame) of averaged chunks vs the expert on 128 validation samples of ``root``."""
    from hydra.utils import instantiate

    from flona.config import compose

    cfg = compose("train", ["+experiment=loc_gt", f"data.root={root}", "data.num_workers=0", "data.val_samples=128",
                            f"data.context_size={policy.context_size}", f"data.image_size={policy.image_size}",
                            f"data.horizon={policy.horizon}"])
    data = instantiate(cfg.data, inputs=dataclasses.asdict(policy.inputs_cfg))
    data.setup("validate")
    batches = list(data.val_dataloader())
    print(f"\noffline accuracy ({root}, 128 validation samples, 2 samples averaged per chunk):")
    for inference, steps in samplers:
        policy.set_sampler(inference, steps)
        ade = fde = n = 0.0
        for i, batch in enumerate(batches):
            b = batch["goal"].shape[0]
            generators = [torch.Generator().manual_seed(1000 * i + j) for j in range(b)]
            chunk = policy.predict_action_chunk(batch, num_samples=2, generator=generators, frame="robot")
            error = (chunk - batch["waypoints"]).norm(dim=-1)
            ade, fde, n = ade + error.mean(1).sum().item(), fde + error[:, -1].sum().item(), n + b
        print(f"  {inference} {steps:>2} steps: ADE {ade / n:.3f}  FDE {fde / n:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default=None, help="a FloDiff checkpoint (default: the default config, random)")
    parser.add_argument("--samples", type=int, nargs="+", default=[1, 2, 8, 30])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16],
                        help="observations per re-plan (16: evaluation.policy_batch_size)")
    parser.add_argument("--ddpm", type=int, nargs="*", default=[3], help="DDPM step counts to add")
    parser.add_argument("--ddim", type=int, nargs="*", default=[3], help="DDIM step counts to add")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="intra-op threads")
    parser.add_argument("--clock", choices=list(CLOCKS), default="wall", help="wall: latency; cpu: CPU time")
    parser.add_argument("--compile", action="store_true", help="also time the U-Net under torch.compile")
    parser.add_argument("--accuracy", metavar="DATA_ROOT", help="with --ckpt: validation ADE/FDE per sampler")
    parser.add_argument("--sensor", metavar="OBSTACLE_CKPT", help="also time this obstacle sensor per re-plan")
    args = parser.parse_args()
    if args.accuracy and not args.ckpt:
        parser.error("--accuracy needs --ckpt (a random model has no accuracy to lose)")
    global clock
    clock = CLOCKS[args.clock]
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    policy = load_policy(args.ckpt)
    sensor = None
    if args.sensor:
        from flona.evaluation.route_memory import NetworkObstacles

        sensor = NetworkObstacles(args.sensor, key="--sensor")
    own = (policy.diffusion_cfg.inference, policy.diffusion_cfg.num_inference_steps)
    added = [("ddpm", k) for k in args.ddpm] + [("ddim", k) for k in args.ddim]
    samplers = [own] + [s for i, s in enumerate(added) if s != own and s not in added[:i]]
    print(f"model: {args.ckpt or 'default loc_gt (random weights)'}, {policy.hparams.encoder['name']} at "
          f"{policy.image_size} px, C+1 = {policy.context_size + 1} frames, horizon {policy.horizon}, "
          f"floor plan token from {policy.plan_token_source}; {torch.get_num_threads()} threads, {args.clock} clock")
    header = (f"{'B':>3} {'mode':8} {'samples':>7} {'sampler':8} {'frames':>7} {'plan':>6} {'fusion':>6} "
              f"{'unet':>7} {'sched':>6} {'sum':>7} {'e2e ms':>7} {'Hz':>6} {'vs images':>9}"
              + (f" {'sensor':>7} {'+sensor Hz':>10}" if sensor else ""))
    print(header + "\n" + "-" * len(header))
    ratios = []
    with torch.inference_mode():
        for b in args.batches:
            batch = synthetic_batch(policy, b)
            tokens = token_batch(policy, batch)
            encoders = {mode: encoder_stages(policy, batch, mode, args.repeats) for mode in MODES}
            fusion = fusion_stage(policy, tokens, args.repeats)
            sensed = sensor_stage(sensor, b, args.repeats) if sensor else None
            for inference, steps in samplers:
                policy.set_sampler(inference, steps)
                for samples in args.samples:
                    unet, sched = denoise_stages(policy, tokens, samples, args.repeats)
                    base = None
                    for mode in MODES:
                        e = encoders[mode]
                        total = e["frames"] + e["plan"] + fusion + unet + sched
                        e2e = end_to_end(policy, batch, tokens, mode, samples, args.repeats)
                        base = e2e if mode == "images" else base
                        ratio = "" if mode == "images" else f"{base / e2e:.2f}x"
                        extra = f" {sensed:7.1f} {1e3 / (e2e + sensed):10.1f}" if sensor else ""
                        print(f"{b:>3} {mode:8} {samples:>7} {inference}{steps:<4} {e['frames']:7.1f} {e['plan']:6.1f} "
                              f"{fusion:6.1f} {unet:7.1f} {sched:6.1f} {total:7.1f} {e2e:7.1f} {1e3 / e2e:6.1f} "
                              f"{ratio:>9}{extra}", flush=True)
                        ratios.append((b, mode, samples, inference, steps, e2e))
            policy.set_sampler(*own)
    print(f"(ms per re-plan of B observations, {args.clock} clock; e2e: fastest end-to-end re-plan; "
          "Hz = 1000 / e2e; vs images: e2e speed-up over feeding the images"
          + ("; sensor: the obstacle sensor on the B current frames, +sensor Hz: 1000 / (e2e + sensor))"
             if sensor else ")"))
    e2e = {(b, m, s, i, k): ms for b, m, s, i, k, ms in ratios}
    for inference, steps in samplers[1:]:
        pairs = [(b, s, e2e[(b, "robot", s, *own)] / e2e[(b, "robot", s, inference, steps)])
                 for b in args.batches for s in args.samples]
        print(f"{inference} {steps} steps vs {own[0]} {own[1]} (robot mode, e2e): "
              + ", ".join(f"B={b} {s} samples {r:.2f}x" for b, s, r in pairs))
    tricks(policy, args.repeats, args.compile)
    if args.accuracy:
        accuracy(policy, args.accuracy, samplers)
    print(f"(total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
