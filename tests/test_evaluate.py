"""``flona.evaluate``: both kinds of agent end to end, the files of DESIGN 1.4, resume, the callback, the report."""

import json

import numpy as np
import pytest

from flona.config import compose
from flona.evaluate import evaluate
from flona.evaluation.results import recompute_metrics
from flona.report import main as report_main
from flona.train import train
from test_train import TINY_MODEL


def eval_cfg(run_dir, root, *overrides):
    return compose("evaluate", [f"data.root={root}", f"run_dir={run_dir}", "evaluation.progress=false",
                                "evaluation.plots=2", *overrides])


@pytest.fixture(scope="module")
def tiny_checkpoint(micro_world, tmp_path_factory):
    run = tmp_path_factory.mktemp("tiny_policy")
    train(compose("train", ["+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}", f"run_dir={run}",
                            "trainer.max_epochs=1"]))
    return run / "checkpoints" / "last.ckpt"


def _check_outputs(run_dir, metrics, n):
    assert metrics["episodes"] == n and set(metrics["sr"]) == {"0.25", "0.3", "0.35"}
    assert set(metrics["sr"]["0.3"]) == {"1", "10", "30", "50", "inf"}
    records = [json.loads(line) for line in (run_dir / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == n and {"scene", "traj", "goal", "shortest_path_length", "path_length", "collisions",
                                  "final_distance", "end_reason"} <= set(records[0])
    for r in records:
        states = np.loadtxt(run_dir / "trajectories" / f"{r['scene']}_traj_{r['traj']}.txt", ndmin=2)
        assert states.shape[1] == 5 and set(np.unique(states[:, 4])) <= {0.0, 1.0}
    saved = json.loads((run_dir / "metrics.json").read_text())
    assert recompute_metrics(run_dir) == saved == json.loads(json.dumps(metrics))
    assert (run_dir / "metrics.md").is_file() and (run_dir / "plots" / "episodes.png").is_file()


def test_loc_astar_evaluates_and_resumes(micro_world, tmp_path):
    metrics = evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_astar_gt", "logger=[csv,tensorboard]"))
    _check_outputs(tmp_path, metrics, 6)  # 6 pairs in the test scene (3 with frames)
    assert "rollout/sr/tau_d=0.3/tau_c=50" in (tmp_path / "csv" / "metrics.csv").read_text()
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    stamp = (tmp_path / "episodes.jsonl").stat().st_mtime_ns
    assert evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_astar_gt", "logger=[csv,tensorboard]")) == metrics
    assert (tmp_path / "episodes.jsonl").stat().st_mtime_ns == stamp  # nothing was run again
    with pytest.raises(ValueError, match="another evaluation"):
        evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_noisy", "agent=loc_astar"))


def test_flodiff_checkpoint_evaluates(micro_world, tiny_checkpoint, tmp_path):
    metrics = evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_gt", f"ckpt_path={tiny_checkpoint}",
                                "evaluation.num_samples=1", "evaluation.max_episodes=2"))
    _check_outputs(tmp_path, metrics, 2)
    assert report_main([str(tmp_path)]) == 0


def test_missing_checkpoint_is_named(micro_world, tmp_path):
    with pytest.raises(ValueError, match="ckpt_path"):
        evaluate(eval_cfg(tmp_path, micro_world, "+experiment=loc_gt"))


@pytest.mark.slow
def test_rollout_callback_logs_during_training(micro_world, tmp_path):
    train(compose("train", [
        "+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}", f"run_dir={tmp_path}", "callbacks=rollout",
        "trainer.max_epochs=1", "callbacks.rollout.every_n_epochs=1", "callbacks.rollout.max_episodes=2",
        "callbacks.rollout.num_samples=1", "logger=[csv,tensorboard]"]))
    logged = (tmp_path / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "rollout/sr/tau_d=0.3/tau_c=50" in logged and "rollout/episodes" in logged
    assert (tmp_path / "rollouts" / "epoch_000" / "metrics.json").is_file()
