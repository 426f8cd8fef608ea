"""The study's jobs, stage by stage: the worlds, the trainings, the evaluations each table needs.

Methods (the keys the tables read):
- ``loc_astar_f3``, ``loc_astar_gt``, ``naive``, ``loc_f3``, ``loc_gt``: Table 1 and 2; ``route_gt``: the route
  follower (Loc-FloDiff's route prior driven as it is), beside them as the reference of what the network adds;
  ``loc_astar_gt_bump``: Loc-A*(GT) with the same bump memory (what the memory alone gives a plain planner);
- ``noise_<std>``: Loc-FloDiff(GT) with Gaussian pose noise (Table 3); ``noisetrained_<std>``: the same policy
  trained with ``study.train_pose_noise`` metres of pose noise (``data.pose_noise_std``), at 0 and each level;
- ``loc_f3_high``: Loc-FloDiff with the localizer trained at the higher camera; ``localizer_base``,
  ``localizer_high``: both localizers' offline evaluation on the 0.85 m world (Table A1);
- ``loc_diff``: Loc-Diff(GT) (Table A2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from flona.study.jobs import Job

STAGES = ("worlds", "training", "evaluation")
LAST_CKPT = "checkpoints/last.ckpt"


@dataclasses.dataclass
class Plan:
    stages: dict[str, list[Job]]     # stage -> its jobs, in STAGES order
    methods: dict[str, Job]          # method key -> its evaluation job
    jobs_dir: Path


def _list(node) -> list[str]:
    return [str(o) for o in (OmegaConf.to_container(node, resolve=True) or [])]


def build_plan(cfg: DictConfig, jobs_dir: Path) -> Plan:
    """Every job of study ``cfg.study``; run dirs under ``jobs_dir``."""
    s = cfg.study
    root, high_root = (str(Path(p).resolve()) for p in (s.data_root, s.high_camera.data_root))
    height = f"world.camera.height={s.high_camera.height}"
    world = [f"world={s.world}", *_list(s.world_overrides)]
    paths = [f"paths.{k}={Path(v).resolve()}" for k, v in cfg.paths.items()]  # jobs may run from another cwd
    common = [*world, *paths, f"seed={s.seed}", f"logger={s.logger}"]

    def logged(label: str) -> list[str]:  # wandb groups the runs by study (CSV/TensorBoard: the jobs dir)
        if s.logger not in ("wandb", "all"):
            return []
        return [f"+logger.wandb.group=study_{s.name}", f"logger.wandb.name={label}", "+logger.wandb.tags=[study]"]

    gen = _list(s.generate_overrides)
    worlds = [Job("world_base", "generate", (*world, *paths, f"seed={s.seed}", f"out_dir={root}", *gen),
                  (f"{root}/trav_maps/floor_shapes.npy",)),
              Job("world_high", "generate", (*world, height, *paths, f"seed={s.seed}",
                      f"out_dir={high_root}", *gen),
                  (f"{high_root}/trav_maps/floor_shapes.npy",))]

    def train(label: str, experiment: str, *extra: str) -> Job:
        return Job(label, "train", (f"+experiment={experiment}", *common, *extra, "ckpt_path=last", *logged(label)),
                   ("train_metrics.json", LAST_CKPT))

    policy = _list(s.train.policy)
    trained = {role: train(f"train_{role}", s.experiments[role], f"data.root={root}", *policy, *_list(s.train[role]))
               for role in ("loc_gt", "naive", "loc_diff")}
    if s.train_pose_noise:  # the same recipe trained on noisy input poses (Table 3's second column)
        trained["loc_gt_noisy"] = train("train_loc_gt_noisy", s.experiments.loc_gt, f"data.root={root}", *policy,
                                        *_list(s.train.loc_gt), f"data.pose_noise_std={s.train_pose_noise}")
    localizer = _list(s.train.localizer)
    localizers = {"base": train("train_localizer_base", "f3loc", f"data.root={root}", *localizer),
                  "high": train("train_localizer_high", "f3loc", f"data.root={high_root}", height, *localizer)}
    ckpt = {k: str(j.run_dir(jobs_dir) / LAST_CKPT) for k, j in {**trained, **localizers}.items()}

    navigation = [f"evaluation.max_episodes={'null' if s.evaluate.episodes is None else s.evaluate.episodes}",
                  f"evaluation.plots={s.evaluate.plots}", "evaluation.progress=false",
                  *_list(s.evaluate.navigation)]
    outputs = ("metrics.json", "plots/episodes.png") if s.evaluate.plots else ("metrics.json",)

    def evaluate(method: str, experiment: str, *extra: str) -> Job:
        label = f"eval_{method}"
        return Job(label, "evaluate", (f"+experiment={experiment}", *common, f"data.root={root}", *navigation,
                                       *extra, *logged(label)), outputs)

    methods = {
        "loc_astar_f3": evaluate("loc_astar_f3", "loc_astar_f3", f"pose.checkpoint={ckpt['base']}"),
        "loc_astar_gt": evaluate("loc_astar_gt", "loc_astar_gt"),
        "loc_astar_gt_bump": evaluate("loc_astar_gt_bump", "loc_astar_gt", "evaluation.loc_astar.bump_radius=0.3"),
        "route_gt": evaluate("route_gt", "route_gt"),
        "naive": evaluate("naive", s.experiments.naive, f"ckpt_path={ckpt['naive']}"),
        "loc_f3": evaluate("loc_f3", "loc_f3", f"ckpt_path={ckpt['loc_gt']}", f"pose.checkpoint={ckpt['base']}"),
        "loc_gt": evaluate("loc_gt", s.experiments.loc_gt, f"ckpt_path={ckpt['loc_gt']}"),
        **{f"noise_{std:g}": evaluate(f"noise_{std:g}", "loc_noisy", f"ckpt_path={ckpt['loc_gt']}",
                                      f"pose.noise_std={std}") for std in s.noise_levels},
        **({f"noisetrained_{std:g}": evaluate(f"noisetrained_{std:g}", "loc_noisy",
                                              f"ckpt_path={ckpt['loc_gt_noisy']}", f"pose.noise_std={std}")
            for std in (0.0, *s.noise_levels)} if s.train_pose_noise else {}),
        "loc_f3_high": evaluate("loc_f3_high", "loc_f3", f"ckpt_path={ckpt['loc_gt']}",
                                f"pose.checkpoint={ckpt['high']}"),
        "loc_diff": evaluate("loc_diff", s.experiments.loc_diff, f"ckpt_path={ckpt['loc_diff']}"),
    }
    for h in ("base", "high"):  # both localizers on the 0.85 m world's test scenes
        label = f"eval_localizer_{h}"
        methods[f"localizer_{h}"] = Job(label, "evaluate", (
            "+experiment=f3loc", *common, f"data.root={root}", f"ckpt_path={ckpt[h]}", *_list(s.evaluate.localizer),
            *logged(label)), ("localization_metrics.json",))
    # longest first, so that the two ends of a parallel stage meet: navigation on a localizer's pose runs a
    # filter step per control step
    slow = ("loc_f3_high", "loc_f3", "loc_astar_f3")
    evaluation = [methods[m] for m in slow] + [j for m, j in methods.items() if m not in slow]
    return Plan({"worlds": worlds, "training": [*trained.values(), *localizers.values()],
                 "evaluation": evaluation}, methods, jobs_dir)
