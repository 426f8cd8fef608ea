"""``kill -9`` in the middle of generate, train and evaluate, then the same command again: nothing is lost
and the result matches an uninterrupted run."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

import corruptions as C
from flona.config import compose
from flona.data.generation import generate_world, plan_world
from flona.evaluate import evaluate
from flona.train import train
from test_train import TINY_MODEL


def _command(name, *args):
    return [sys.executable, "-m", f"flona.{name}", *args]


def _run(cmd, cwd):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def kill_once(cmd, cwd, ready, timeout=120.0):
    """Start ``cmd`` and SIGKILL it (its whole process group) as soon as ``ready()`` holds."""
    with open(cwd / "killed.out", "wb") as out:
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout
        while not ready():
            if proc.poll() is not None:
                pytest.fail(f"finished (status {proc.returncode}) before it could be killed:\n"
                            f"{(cwd / 'killed.out').read_text()[-3000:]}")
            if time.monotonic() > deadline:
                os.killpg(proc.pid, signal.SIGKILL)
                pytest.fail("the point to kill it at never came")
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL


@pytest.mark.slow
def test_generation_resumes_with_nothing_lost(tmp_path):
    reference = tmp_path / "reference"
    world = compose("generate", ["world=tiny"]).world
    generate_world(reference, world, seed=0, workers=1, show_progress=False)
    n = len(plan_world(world, 0))  # the val scene included
    out = tmp_path / "out"
    cmd = _command("generate", "world=tiny", "seed=0", "workers=1", "progress=false", f"out_dir={out}",
                   f"hydra.run.dir={tmp_path / 'run'}")
    scenes = out / f"scenes_{n}"  # a scene folder appears there only once the scene is complete
    kill_once(cmd, tmp_path, lambda: any(scenes.glob("*/*")))
    done = sorted(scenes.glob("*/*"))
    kept = {p: p.stat().st_mtime_ns for d in done for p in d.rglob("*") if p.is_file()}
    assert 0 < len(done) < n
    finish = _run(cmd, tmp_path)
    assert f"{n - len(done)} generated now" in finish.stdout
    assert C.snapshot(out) == C.snapshot(reference)  # byte for byte what an uninterrupted run writes
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # the scenes finished before were kept


@pytest.mark.slow
def test_training_resumes_from_its_last_checkpoint(micro_world, tmp_path):
    args = ["+experiment=loc_gt", *TINY_MODEL, f"data.root={micro_world}", "trainer.max_epochs=2", "ckpt_path=last"]
    train(compose("train", [*args, f"run_dir={tmp_path / 'reference'}"]))
    reference = torch.load(tmp_path / "reference" / "checkpoints" / "last.ckpt", weights_only=False)
    run_dir = tmp_path / "run"
    cmd = _command("train", *args, f"hydra.run.dir={run_dir}")
    last = run_dir / "checkpoints" / "last.ckpt"
    kill_once(cmd, tmp_path, last.is_file)
    at_kill = torch.load(last, weights_only=False)  # whole: checkpoints are renamed into place
    assert at_kill["epoch"] < reference["epoch"]
    finish = _run(cmd, tmp_path)
    assert f"resuming from {last}" in finish.stdout and "Restored all states from the checkpoint" in finish.stderr
    final = torch.load(last, weights_only=False)
    assert (final["epoch"], final["global_step"]) == (reference["epoch"], reference["global_step"])
    assert (run_dir / "train_metrics.json").is_file()


@pytest.mark.slow
def test_evaluation_continues_from_the_episodes_written(micro_world, tmp_path):
    args = ["+experiment=loc_astar_gt", f"data.root={micro_world}", "evaluation.batch_size=1", "evaluation.plots=0",
            "evaluation.progress=false"]
    reference = evaluate(compose("evaluate", [*args, f"run_dir={tmp_path / 'reference'}"]))
    run_dir = tmp_path / "run"
    cmd = _command("evaluate", *args, f"hydra.run.dir={run_dir}")
    episodes = run_dir / "episodes.jsonl"
    kill_once(cmd, tmp_path, episodes.is_file)
    written = episodes.read_text().splitlines()
    assert 0 < len(written) < reference["episodes"] and not (run_dir / "metrics.json").exists()
    finished = [run_dir / "trajectories" / f"{r['scene']}_traj_{r['traj']}.txt" for r in map(json.loads, written)]
    kept = {p: p.stat().st_mtime_ns for p in finished}
    _run(cmd, tmp_path)
    assert json.loads((run_dir / "metrics.json").read_text()) == json.loads(json.dumps(reference))
    assert episodes.read_text().splitlines()[:len(written)] == written  # not run again
    assert sorted(episodes.read_text().splitlines()) == sorted(
        (tmp_path / "reference" / "episodes.jsonl").read_text().splitlines())
    trajectories = sorted(p.name for p in (tmp_path / "reference" / "trajectories").glob("*.txt"))
    assert sorted(p.name for p in (run_dir / "trajectories").glob("*.txt")) == trajectories
    for name in trajectories:
        assert (run_dir / "trajectories" / name).read_bytes() == \
            (tmp_path / "reference" / "trajectories" / name).read_bytes()
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # the episodes finished before were kept
