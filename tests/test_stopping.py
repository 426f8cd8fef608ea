"""Whatever stops a training leaves checkpoints/last.ckpt and train_metrics.json, and ckpt_path=last resumes it to
the very weights of an uninterrupted run: max_steps, max_time, SIGTERM, SIGINT (in the process and from outside),
SLURM's requeue signal; the localizer's max_steps too."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from lightning.pytorch.callbacks import Callback

from flona.config import compose
from flona.stopping import collect_rng, restore_rng
from flona.train import exit_status, train
from test_splits import TINY_LOCALIZER
from test_train import TINY_MODEL

# 2 epochs of 5 steps on the micro world
ARGS = ["+experiment=loc_gt", *TINY_MODEL, "trainer.max_epochs=2", "ckpt_path=last", "data.segments_per_episode=6",
        "logger=none", "callbacks.progress=null"]


class RaiseSignal(Callback):
    """Raises ``signum`` in this process while step ``at_step`` (1-based) runs."""

    def __init__(self, signum: int, at_step: int):
        self.signum, self.at_step = signum, at_step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step == self.at_step - 1:
            signal.raise_signal(self.signum)


def _signal_at(signum: int, step: int) -> list[str]:
    return ["+callbacks.stop._target_=test_stopping.RaiseSignal", f"+callbacks.stop.signum={int(signum)}",
            f"+callbacks.stop.at_step={step}"]


def _cfg(root, run_dir, *extra):
    return compose("train", [*ARGS, f"data.root={root}", f"run_dir={run_dir}", *extra])


def _last(run_dir: Path) -> dict:
    return torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)


@pytest.fixture(scope="module")
def references(micro_world, tmp_path_factory):
    """The last.ckpt and metrics of uninterrupted runs, by learning-rate schedule (made on first use)."""
    made = {}

    def get(schedule: str):
        if schedule not in made:
            run_dir = tmp_path_factory.mktemp(f"reference_{schedule}")
            metrics = train(_cfg(micro_world, run_dir, f"model.lr_scheduler.name={schedule}"))
            assert metrics["stopped_by"] == "max_epochs" and metrics["global_step"] == 10
            made[schedule] = (_last(run_dir), metrics)
        return made[schedule]

    return get


def _same_weights(a: dict, b: dict) -> bool:
    sa, sb = a["state_dict"], b["state_dict"]
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


# name: (overrides that stop the run, the learning-rate schedule, the step it stops at or None, stopped_by)
STOPS = {
    # max_steps also sets the length of a cosine schedule: a constant one resumes to the same weights
    "max_steps": (["++trainer.max_steps=3"], "constant", 3, "max_steps"),
    "SIGTERM": (_signal_at(signal.SIGTERM, 3), "cosine", 3, "SIGTERM"),
    "SIGINT": (_signal_at(signal.SIGINT, 7), "cosine", 7, "SIGINT"),
    "SIGTERM at the end of an epoch": (_signal_at(signal.SIGTERM, 5), "cosine", 5, "SIGTERM"),
    "max_time": (["++trainer.max_time=00:00:00:01"], "cosine", None, "max_time"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(STOPS))
def test_a_stopped_training_resumes_to_the_weights_of_an_uninterrupted_one(micro_world, references, tmp_path, name,
                                                                         capsys):
    stop, schedule, step, reason = STOPS[name]
    reference, reference_metrics = references(schedule)
    run_dir = tmp_path / "run"
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)}
    stopped = train(_cfg(micro_world, run_dir, f"model.lr_scheduler.name={schedule}", *stop))
    assert {s: signal.getsignal(s) for s in handlers} == handlers  # the handlers are put back
    if reason == "max_time" and stopped["stopped_by"] == "max_epochs":
        pytest.skip("this machine trained the 10 steps within max_time")
    assert stopped["stopped_by"] == reason and 0 < stopped["global_step"] < 10
    assert step is None or stopped["global_step"] == step
    at_stop = _last(run_dir)  # the step it stopped at, whole
    assert at_stop["global_step"] == stopped["global_step"]
    written = json.loads((run_dir / "train_metrics.json").read_text())
    assert written == stopped and "train/loss" in written  # what was measured
    assert exit_status(stopped) == (128 + signal.Signals[reason] if reason.startswith("SIG") else 0)
    assert "continue with ckpt_path=last" in capsys.readouterr().out

    resumed = train(_cfg(micro_world, run_dir, f"model.lr_scheduler.name={schedule}"))
    assert f"resuming from {run_dir / 'checkpoints' / 'last.ckpt'}" in capsys.readouterr().out
    final = _last(run_dir)
    assert (final["epoch"], final["global_step"]) == (reference["epoch"], reference["global_step"])
    assert _same_weights(final, reference)
    assert {k: v for k, v in resumed.items() if k.startswith("val/")} == \
        {k: v for k, v in reference_metrics.items() if k.startswith("val/")}


def test_the_localizer_stopped_by_max_steps_before_any_validation_keeps_its_steps(micro_world, tmp_path):
    """The localizer validates every 3rd epoch: 3 steps end long before the first validation."""
    run_dir = tmp_path / "run"
    metrics = train(compose("train", ["+experiment=f3loc", *TINY_LOCALIZER, f"data.root={micro_world}",
                                      f"run_dir={run_dir}", f"data.table_cache_dir={tmp_path / 'tables'}",
                                      "trainer.max_epochs=3", "trainer.check_val_every_n_epoch=3",
                                      "++trainer.max_steps=3", "logger=none"]))
    assert metrics["stopped_by"] == "max_steps" and metrics["global_step"] == 3
    assert _last(run_dir)["global_step"] == 3
    written = json.loads((run_dir / "train_metrics.json").read_text())
    assert written == metrics and any(k.startswith("train/") for k in written)
    assert not any(k.startswith("val/") for k in written)  # nothing was validated yet


def test_a_completed_training_keeps_last_ckpt_at_its_end(micro_world, tmp_path):
    run_dir = tmp_path / "run"
    metrics = train(_cfg(micro_world, run_dir, "trainer.max_epochs=1"))
    assert metrics["stopped_by"] == "max_epochs" and _last(run_dir)["global_step"] == metrics["global_step"] == 5
    assert exit_status(metrics) == 0


def test_random_state_round_trips_through_a_weights_only_checkpoint(tmp_path):
    import random

    import numpy as np

    state = collect_rng()
    torch.save({"rng": state}, tmp_path / "s.pt")
    expected = (torch.rand(3), np.random.rand(3), random.random())
    restore_rng(torch.load(tmp_path / "s.pt", weights_only=True)["rng"])
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(expected[0], again[0]) and np.array_equal(expected[1], again[1]) and expected[2] == again[2]


@pytest.mark.slow
def test_requeue_signal_on_slurm_requeues_and_the_requeued_job_resumes(micro_world, references, tmp_path,
                                                                     monkeypatch, capsys):
    """SLURM's pre-emption signal (SIGUSR1): last.ckpt, ``scontrol requeue <job>`` (a stand-in here), and the job,
    started again with SLURM_RESTART_COUNT=1 and no ckpt_path, resumes to the uninterrupted weights."""
    reference, _ = references("cosine")
    bin_dir, calls = tmp_path / "bin", tmp_path / "scontrol.calls"
    bin_dir.mkdir()
    (bin_dir / "scontrol").write_text(f"#!/bin/sh\necho \"$@\" >> {calls}\n")
    (bin_dir / "scontrol").chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    for key, value in {"SLURM_JOB_ID": "4242", "SLURM_NTASKS": "1", "SLURM_JOB_NAME": "train", "SLURM_PROCID": "0",
                       "SLURM_LOCALID": "0", "SLURM_NODEID": "0", "SLURM_NNODES": "1"}.items():
        monkeypatch.setenv(key, value)
    run_dir = tmp_path / "run"
    args = [a for a in ARGS if a != "ckpt_path=last"]
    stopped = train(compose("train", [*args, f"data.root={micro_world}", f"run_dir={run_dir}",
                                      *_signal_at(signal.SIGUSR1, 4)]))
    assert stopped["stopped_by"] == "SIGUSR1" and _last(run_dir)["global_step"] == 4
    assert calls.read_text().split() == ["requeue", "4242"]
    assert "requeued SLURM job 4242" in capsys.readouterr().out
    monkeypatch.setenv("SLURM_RESTART_COUNT", "1")  # the job again, same command (ckpt_path=null)
    train(compose("train", [*args, f"data.root={micro_world}", f"run_dir={run_dir}"]))
    assert "requeued SLURM job (restart 1): resuming from" in capsys.readouterr().out
    assert _same_weights(_last(run_dir), reference)


@pytest.mark.slow
def test_sigterm_from_outside_the_command_line(micro_world, references, tmp_path):
    """The command, sent SIGTERM once its first checkpoint is there, ends after the step in progress with exit
    status 143; the same command again resumes it to the uninterrupted weights."""
    reference, _ = references("cosine")
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "flona.train", *ARGS, f"data.root={micro_world}", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # as the in-process reference (the tests' one thread)
    last = run_dir / "checkpoints" / "last.ckpt"
    with open(tmp_path / "out.txt", "wb") as out:
        proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + 240
        while not last.is_file():
            assert proc.poll() is None, (tmp_path / "out.txt").read_text()[-3000:]
            assert time.monotonic() < deadline
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(timeout=240)
    text = (tmp_path / "out.txt").read_text()
    metrics = json.loads((run_dir / "train_metrics.json").read_text())
    if metrics["stopped_by"] == "max_epochs":
        pytest.skip("the run ended before the signal came")
    assert status == 128 + signal.SIGTERM, text[-3000:]
    assert metrics["stopped_by"] == "SIGTERM" and _last(run_dir)["global_step"] == metrics["global_step"]
    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=240)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming from" in again.stdout
    assert _same_weights(_last(run_dir), reference)
