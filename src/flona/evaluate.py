"""``python -m flona.evaluate +experiment=<name> [ckpt_path=...]``: closed-loop rollouts on the test episodes."""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from flona.checkpoints import read_checkpoint
from flona.config import hydra_main, to_dataclass
from flona.data.preflight import preflight
from flona.errors import ConfigError, config_errors
from flona.io import atomic_write_json, read_image
from flona.runs import build_loggers, ensure_world, log_images, resolve_run_dir, silence_library_noise


SENSORS = ("none", "oracle", "depth_camera", "network", "policy")


def make_sensor(cfg: DictConfig, bench, policy=None):
    """The obstacle sensor of the route memory (``evaluation.obstacles.sensor``): None, the oracle on the
    benchmark scenes' traversability maps, a perfect depth camera, a trained obstacle-depth network, or the
    obstacle head of ``policy`` (the FloDiff checkpoint ``ckpt_path``)."""
    from flona.evaluation.route_memory import DepthCameraObstacles, NetworkObstacles, OracleObstacles, PolicyObstacles

    o = cfg.evaluation.obstacles
    if o.sensor in (None, "none"):
        return None
    if o.sensor not in SENSORS:
        raise ConfigError(f"evaluation.obstacles.sensor must be one of {', '.join(SENSORS)}, got {o.sensor!r}")
    if o.columns < 1:
        raise ConfigError(f"evaluation.obstacles.columns must be >= 1, got {o.columns}")
    if o.sensor == "policy":
        if policy is None:
            raise ConfigError("evaluation.obstacles.sensor=policy reads the obstacle head of a FloDiff checkpoint: "
                              "give ckpt_path")
        with config_errors("evaluation.obstacles.sensor"):
            return PolicyObstacles(policy, bench.camera.fov)
    if o.sensor == "network":
        return NetworkObstacles(o.checkpoint, cfg.evaluation.device, key="evaluation.obstacles.checkpoint",
                                quantile=o.quantile)
    if o.sensor == "depth_camera":
        return DepthCameraObstacles({name: a.scene for name, a in bench.scenes.items()}, bench.camera,
                                    int(o.columns), tuple(o.band))
    fov = bench.camera.fov if o.fov is None else float(o.fov)
    return OracleObstacles({name: (a.trav_map, a.frame) for name, a in bench.scenes.items()}, fov, int(o.columns))


def make_agent(cfg: DictConfig, bench=None):
    """The agent of ``cfg.agent``: Loc-A* or the route follower (no checkpoint), or FloDiff (``ckpt_path``
    required, of the experiment's ``model.variant``); ``bench`` (``load_benchmark``) for an obstacle sensor."""
    from flona.data.inputs import InputConfig
    from flona.evaluation.agents import FloDiffAgent, LocAStarAgent, RouteAgent

    ev = cfg.evaluation
    policy = _policy(cfg) if cfg.agent == "flodiff" or ev.obstacles.sensor == "policy" else None
    sensor = make_sensor(cfg, bench, policy) if bench is not None else None
    if cfg.agent == "loc_astar":
        with config_errors("evaluation.loc_astar"):
            return LocAStarAgent(**OmegaConf.to_container(ev.loc_astar), horizon=int(cfg.data.horizon),
                                 spacing=float(cfg.model.get("normalizer", {}).get("spacing", 0.045)))
    if cfg.agent == "route":
        with config_errors("model.inputs"):
            inputs = to_dataclass(InputConfig, OmegaConf.to_container(cfg.model.inputs, resolve=True), "model.inputs")
        return RouteAgent(inputs, horizon=int(cfg.data.horizon), spacing=float(cfg.model.normalizer.spacing),
                          bump_radius=float(ev.bump_radius), bump_weight=float(ev.bump_weight), sensor=sensor,
                          look_first_view=ev.look_first_view, memory=_memory_options(ev))
    if cfg.agent != "flodiff":
        raise ConfigError(f"agent must be 'flodiff', 'loc_astar' or 'route', got {cfg.agent!r}")
    return FloDiffAgent(policy, context_size=policy.hparams.context_size, image_size=policy.hparams.image_size,
                        num_samples=int(ev.num_samples), device=ev.device,
                        policy_batch_size=int(ev.policy_batch_size),
                        restart_after_turn=bool(ev.restart_context_after_turn),
                        bump_radius=float(ev.bump_radius), bump_weight=float(ev.bump_weight), sensor=sensor,
                        look_first_view=ev.look_first_view, memory=_memory_options(ev),
                        sample_choice=str(ev.sample_choice), clear_margin=float(cfg.rollout.robot_radius),
                        bump_veto=bool(ev.bump_veto))


def _policy(cfg: DictConfig):
    """The FloDiff policy of ``ckpt_path`` (of the experiment's ``model.variant``), in eval mode, with the
    evaluation's sampler."""
    read_checkpoint(cfg.ckpt_path, "flodiff", "ckpt_path", variant=cfg.model.get("variant"))
    from flona.policies import FloDiffPolicy

    ev = cfg.evaluation
    # eval mode once: a plan in training mode would switch every submodule's mode twice (5 % of a rollout)
    policy = FloDiffPolicy.load_from_checkpoint(cfg.ckpt_path, map_location=ev.device).eval()
    policy.set_sampler(ev.sampler, ev.diffusion_steps, keys=("evaluation.sampler", "evaluation.diffusion_steps"))
    return policy


def _memory_options(ev: DictConfig) -> dict:
    """The route memory's settings of ``evaluation`` besides the bump radius and weight: its sightings'
    (``evaluation.obstacles``) and ``bump_accumulate``."""
    obstacles = ev.obstacles
    return {"sighting_radius": obstacles.radius, "frames_between": int(obstacles.frames_between),
            "min_views": int(obstacles.min_views), "pass_weight": float(obstacles.pass_weight),
            "plan_margin": None if obstacles.plan_margin is None else float(obstacles.plan_margin),
            "accumulate_bumps": bool(ev.bump_accumulate)}


def _set_threads(threads) -> None:
    """``evaluation.threads`` intra-op CPU threads for torch (None: leave its default, one per core). The kernels
    split their sums by thread, so the policy's last float bits, and through the closed loop its paths, depend
    on the count: the resume record holds it."""
    if threads is None:
        return
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ConfigError(f"evaluation.threads must be a positive integer or null, got {threads!r}")
    import torch

    torch.set_num_threads(threads)


def _check_resumable(run_dir: Path, cfg: DictConfig) -> None:
    """Episodes already in ``run_dir`` are reused only when they come from the very same method and settings."""
    import torch

    record = {"experiment": cfg.experiment, "agent": cfg.agent, "ckpt_path": cfg.ckpt_path,
              "seed": cfg.seed, "threads": torch.get_num_threads(),
              **{k: OmegaConf.to_container(cfg[k], resolve=True) for k in ("pose", "rollout")},
              **{k: OmegaConf.to_container(cfg.evaluation[k]) if k == "obstacles" else cfg.evaluation[k]
                 for k in ("num_samples", "policy_batch_size", "restart_context_after_turn", "sampler",
                           "diffusion_steps", "bump_radius", "bump_weight", "bump_accumulate", "bump_veto",
                           "obstacles", "look_first_view", "sample_choice")}}
    path = run_dir / "evaluation.json"
    if cfg.evaluation.resume and path.is_file() and (run_dir / "episodes.jsonl").is_file():
        if json.loads(path.read_text()) != json.loads(json.dumps(record)):
            raise ConfigError(f"{run_dir} holds episodes of another evaluation ({path}); use a new run dir "
                              "or evaluation.resume=false to replace them")
    atomic_write_json(path, record)


def evaluate(cfg: DictConfig) -> dict:
    """Roll out the method of ``cfg`` on every test episode; writes DESIGN 1.4's files into the run dir."""
    silence_library_noise()
    run_dir = resolve_run_dir(cfg)
    _set_threads(cfg.evaluation.threads)
    ds = ensure_world(cfg)
    if cfg.data.get("check", True):  # what the run reads: the frames only for the localizer
        localizer = cfg.task == "localizer"
        preflight(ds.root, [cfg.localization.split if localizer else cfg.evaluation.split], frames=localizer)
    if cfg.task == "localizer":
        from flona.localization.evaluation import evaluate_localizer_from_config

        return evaluate_localizer_from_config(cfg, run_dir)
    from flona.evaluation.benchmark import load_benchmark
    from flona.evaluation.metrics import MetricsConfig
    from flona.evaluation.pose_sources import make_pose_source
    from flona.evaluation.protocol import RolloutProtocol
    from flona.evaluation.results import markdown_table, scalars
    from flona.evaluation.rollout import evaluate_episodes

    ev = cfg.evaluation
    _check_resumable(run_dir, cfg)
    protocol = to_dataclass(RolloutProtocol, cfg.rollout, "rollout")
    scoring = to_dataclass(MetricsConfig, cfg.metrics, "metrics")
    bench = load_benchmark(ds, ev.split, ev.max_episodes)
    agent = make_agent(cfg, bench)
    with config_errors("pose"):
        pose_source = make_pose_source(cfg.pose)
    print(f"evaluating {cfg.experiment} on {len(bench.episodes)} episodes of {len(bench.scenes)} {ev.split} scenes")
    metrics = evaluate_episodes(agent, pose_source, bench.episodes, bench.scenes, protocol, run_dir, bench.camera,
                                method=cfg.experiment, batch_size=int(ev.batch_size), workers=int(ev.workers),
                                seed=int(cfg.seed), metrics=scoring, resume=bool(ev.resume), plots=int(ev.plots),
                                progress=bool(ev.progress))
    table = markdown_table(metrics)  # also in run_dir/metrics.md
    loggers = build_loggers(cfg)
    logged = scalars(metrics)
    share = getattr(getattr(agent, "policy", None), "clamped_share", None)
    if share is not None:  # of the plans made in this process (a resumed run: of its new episodes)
        logged["rollout/clamped_share"] = share
        atomic_write_json(run_dir / "policy_stats.json", {"clamped_share": share})
        print(f"sampled actions held at the bounds of the action range: {100 * share:.2f} %")
    for logger in loggers:
        logger.log_metrics(logged, step=0)
    plots = run_dir / "plots" / "episodes.png"
    if plots.is_file():
        log_images(loggers, {"rollout/episodes": read_image(plots)}, step=0)
    for logger in loggers:
        logger.save()
    print(table)
    print(f"run dir: {run_dir}")
    return metrics


@hydra_main("evaluate")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
