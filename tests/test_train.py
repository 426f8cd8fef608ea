"""The training entry point: experiments compose, fast_dev_run, checkpoints, resume, DDP, multirun."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import MICRO_WORLD
from flona.config import compose
from flona.localization.checkpoint import load_localizer
from flona.train import train

EXPERIMENTS = ["naive", "loc_gt", "loc_gt_paper", "loc_noisy", "loc_f3", "loc_diff_gt", "f3loc", "loc_astar_gt",
               "loc_astar_f3", "route_gt", "loc_diff_seen_gt"]

# A model small enough to train in seconds on the micro world.
TINY_MODEL = ["model.encoder.name=test_efficientnet", "model.d_model=64", "model.fusion.num_layers=1",
              "model.fusion.num_heads=2", "model.unet.down_dims=[16,32]", "model.unet.step_embed_dim=32",
              "data.image_size=32", "data.horizon=8", "data.batch_size=4", "data.num_workers=0",
              "data.val_samples=8", "data.segments_per_episode=2", "logger=csv"]


def tiny_train_cfg(tmp_path: Path, root: Path, *overrides: str):
    return compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={root}", f"run_dir={tmp_path}",
                             *overrides])


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes(name):
    for entry in ("train", "evaluate"):
        cfg = compose(entry, [f"+experiment={name}"])
        assert cfg.experiment == name


def test_recipes_sample_as_documented():
    """The default recipe samples with DDPM in 3 steps, the paper's in all 10."""
    for name, sampler in (("loc_gt", ("ddpm", 3)), ("naive", ("ddpm", 3)), ("loc_gt_paper", ("ddpm", 10))):
        d = compose("train", [f"+experiment={name}"]).model.diffusion
        assert (d.inference, d.num_inference_steps) == sampler, name


def test_fast_dev_run(micro_world, tmp_path):
    metrics = train(tiny_train_cfg(tmp_path, micro_world, "+debug=fast_dev_run"))
    assert {"val/ade", "val/fde", "val/straight_ade", "val/diffusion_loss"} <= set(metrics)


def test_loc_diff_trains_on_the_route_over_what_was_seen(micro_world, tmp_path):
    """loc_diff_seen_gt: the floor plan masked, the route cue planned on a perfect sensor's sightings."""
    cfg = compose("train", ["+experiment=loc_diff_seen_gt", *TINY_MODEL, f"data.root={micro_world}",
                            f"run_dir={tmp_path}", "+debug=fast_dev_run"])
    assert (cfg.model.variant, cfg.model.action_prior, cfg.model.inputs.route_map) == ("loc_diff", "route", "seen")
    metrics = train(cfg)
    assert {"val/ade", "val/route_ade"} <= set(metrics)


def test_obstacle_sensor_trains_with_close_views(micro_world, tmp_path):
    """obstacle_depth: traversability depths, with frames rendered near obstacles among the training frames."""
    cfg = compose("train", ["+experiment=obstacle_depth", f"data.root={micro_world}", f"run_dir={tmp_path}",
                            "trainer.max_epochs=1", "trainer.check_val_every_n_epoch=1", "logger=none",
                            "+trainer.limit_train_batches=1", "+trainer.limit_val_batches=1", "data.batch_size=4",
                            "data.close_views=3", "data.num_workers=0", "data.image_size=32", "data.max_val_frames=8",
                            "model.backbone=test_resnet", "model.num_columns=8", "model.num_bins=16",
                            "model.embed_dim=32", "model.num_heads=4"])
    assert cfg.data.depth_map == "traversability" and cfg.data.close_views == 3
    assert "val/depth_l1" in train(cfg)
    sensor = load_localizer(tmp_path / "checkpoints" / "last.ckpt")  # read with weights_only: plain hparams
    assert sensor.depth_map == "traversability"


def test_nothing_to_train_is_said_clearly(tmp_path):
    with pytest.raises(ValueError, match="nothing to train"):
        train(compose("train", ["+experiment=loc_astar_gt", f"run_dir={tmp_path}"]))


@pytest.mark.slow
def test_generates_missing_world_trains_checkpoints_and_resumes(tmp_path):
    root = tmp_path / "world"
    world = [o for o in MICRO_WORLD if o != "world=tiny"]
    first = tmp_path / "first"
    train(tiny_train_cfg(first, root, "world=tiny", *world, "trainer.max_epochs=1"))
    assert (root / "world.json").is_file()  # the missing world was generated first
    last = first / "checkpoints" / "last.ckpt"
    assert last.is_file() and list((first / "checkpoints").glob("best-*.ckpt"))
    assert (first / "train_metrics.json").is_file() and (first / "csv" / "metrics.csv").is_file()
    second = tmp_path / "second"
    train(tiny_train_cfg(second, root, "world=tiny", *world, "trainer.max_epochs=2", f"ckpt_path={last}"))
    resumed = torch.load(second / "checkpoints" / "last.ckpt", weights_only=False)
    assert resumed["epoch"] == 1 and resumed["global_step"] > torch.load(last, weights_only=False)["global_step"]


def _cli(args, tmp_path, timeout=300):
    run = subprocess.run([sys.executable, "-m", "flona.train", *args], capture_output=True, text=True,
                         timeout=timeout, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    return run


@pytest.mark.slow
def test_ddp_on_cpu_with_two_processes(micro_world, tmp_path):
    args = ["+experiment=loc_gt", *[a for a in TINY_MODEL if a != "logger=csv"], "logger=none",
            f"data.root={micro_world}", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
            "+debug=fast_dev_run", f"hydra.run.dir={tmp_path / 'run'}"]
    run = _cli(args, tmp_path)
    assert "validation on held-out scenes" in run.stdout


@pytest.mark.slow
def test_multirun_through_the_joblib_launcher(micro_world, tmp_path):
    args = ["-m", "hydra/launcher=local_parallel", "+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}",
            "+debug=fast_dev_run", "seed=0,1", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    _cli(args, tmp_path)
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir() if p.is_dir()) == ["0", "1"]
    assert all((tmp_path / "sweep" / j / "train_metrics.json").is_file() for j in ("0", "1"))
