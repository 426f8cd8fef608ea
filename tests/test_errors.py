"""Bad input ends every command with ``error: ...`` on stderr and exit status 2: the culprit named, no
traceback, the dataset unchanged; unexpected exceptions and HYDRA_FULL_ERROR=1 keep the traceback."""

import os
import subprocess
import sys

import hydra
import pytest
import torch

import corruptions as C
from flona import evaluate, generate, report, train
from flona.config import compose
from flona.data import validate
from flona.errors import ConfigError, DatasetError, config_errors, describe, entry_point
from flona.localization import F3LocLocalizer
from test_train import TINY_MODEL


@pytest.fixture
def world(micro_world, tmp_path):
    return C.copy_world(micro_world, tmp_path / "world")


def run(main, args, monkeypatch, capsys, argv=False) -> str:
    """Run a command's main in this process; asserts the bad-input ending and returns its stderr."""
    capsys.readouterr()
    if not argv:
        monkeypatch.setattr(sys, "argv", ["flona", *args])
    with pytest.raises(SystemExit) as exit_:
        main(args) if argv else main()
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.startswith("error: ") and "Traceback" not in err and "Error executing job" not in err, err
    assert os.environ.get("HYDRA_FULL_ERROR") is None  # put back as it was
    return err


def train_args(root, tmp_path, *extra):
    return ["+experiment=loc_gt", *TINY_MODEL, f"data.root={root}", f"hydra.run.dir={tmp_path / 'run'}", *extra]


def eval_args(root, tmp_path, *extra):
    return [f"data.root={root}", f"hydra.run.dir={tmp_path / 'run'}", "evaluation.progress=false",
            "evaluation.plots=0", *extra]


# ---------------------------------------------------------------- the boundary itself

def test_bad_input_in_the_run_and_in_the_command_line(micro_world, tmp_path, monkeypatch, capsys):
    err = run(train.main, ["+experiment=nope"], monkeypatch, capsys)
    assert "experiment/nope" in err and "loc_gt" in err  # the options are listed
    err = run(train.main, train_args(micro_world, tmp_path, "data.foo=1"), monkeypatch, capsys)
    assert "data.foo" in err and len(err.strip().splitlines()) == 1
    err = run(train.main, train_args(micro_world, tmp_path, "data.distance_unit=miles"), monkeypatch, capsys)
    assert err == "error: data.distance_unit must be 'frames' or 'metres', got 'miles'\n"
    err = run(train.main, train_args(micro_world, tmp_path, "data.batch_size=abc"), monkeypatch, capsys)
    assert "data.batch_size must be an integer" in err
    err = run(train.main, train_args(micro_world, tmp_path, "+model.foo=1"), monkeypatch, capsys)
    assert err.startswith("error: model: ") and "foo" in err
    err = run(train.main, train_args(micro_world, tmp_path, "data.root=???"), monkeypatch, capsys)
    assert err == "error: Missing mandatory value: data.root\n"
    err = run(train.main, train_args(micro_world, tmp_path, "world.camera.fov=90"), monkeypatch, capsys)
    assert "holds a world rendered with a 45 deg camera" in err and "world.camera.fov is 90" in err
    err = run(train.main, ["+experiment=loc_astar_gt", f"data.root={micro_world}", f"hydra.run.dir={tmp_path / 'run'}"],
              monkeypatch, capsys)
    assert "nothing to train" in err and "python -m flona.evaluate +experiment=loc_astar_gt" in err
    err = run(train.main, train_args(micro_world, tmp_path, "trainer.max_epochs=4", "trainer.check_val_every_n_epoch=3"),
              monkeypatch, capsys)
    assert err.startswith("error: trainer.max_epochs=4 is not a multiple of trainer.check_val_every_n_epoch=3")


def test_full_error_shows_the_traceback(world, tmp_path, monkeypatch):
    C.nan(world)
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    monkeypatch.setattr(sys, "argv", ["flona", *train_args(world.root, tmp_path)])
    with pytest.raises(DatasetError, match="traj_0.npy"):
        train.main()


def test_an_unexpected_exception_keeps_its_traceback(micro_world, tmp_path, monkeypatch):
    def broken(cfg):
        raise RuntimeError("a bug")

    monkeypatch.setattr(train, "ensure_world", broken)
    monkeypatch.setattr(sys, "argv", ["flona", *train_args(micro_world, tmp_path)])
    with pytest.raises(RuntimeError, match="a bug"):
        train.main()
    assert os.environ.get("HYDRA_FULL_ERROR") is None

    @entry_point
    def plain():
        raise KeyError("another bug")

    with pytest.raises(KeyError):
        plain()


def test_config_errors_name_the_section():
    with pytest.raises(ConfigError, match=r"^rollout: bad$"):
        with config_errors("rollout"):
            raise ValueError("bad")
    with pytest.raises(ConfigError, match=r"^rollout.x must be positive$"):  # no second prefix
        with config_errors("rollout"):
            raise ValueError("rollout.x must be positive")
    with pytest.raises(ConfigError, match=r"^data: .*unexpected keyword argument 'nope'"):
        with config_errors("data"):
            hydra.utils.instantiate({"_target_": "flona.data.datamodule.FloNaDataModule", "root": ".", "nope": 1})
    with pytest.raises(RuntimeError):  # not about the config: left alone
        with config_errors("data"):
            raise RuntimeError("a bug")
    assert describe(RuntimeError("a bug")) is None


def test_the_command_line_shows_one_error_line(world, tmp_path):
    """Through a real process: exit status 2, nothing but the error on stderr."""
    C.missing_frame(world)
    before = C.snapshot(world.root)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    env.pop("HYDRA_FULL_ERROR", None)
    proc = subprocess.run([sys.executable, "-m", "flona.train", *train_args(world.root, tmp_path)], env=env,
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert lines[0].startswith("error: the dataset at") and "00004.png" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and "HYDRA_FULL_ERROR" not in proc.stderr
    assert C.snapshot(world.root) == before


def test_a_reader_that_stops_early_ends_the_command_quietly():
    """`python -m flona.report ... | head`: the closed pipe ends the command with status 1 and no traceback."""
    script = ("from flona.errors import entry_point\n"
              "entry_point(lambda: [print('row', i) for i in range(200000)])()\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout.readline() == b"row 0\n"
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


# ---------------------------------------------------------------- bad data: caught before training starts

@pytest.mark.parametrize("corrupt", C.READ_BY_TRAINING)
def test_training_refuses_bad_data_before_it_starts(world, corrupt, tmp_path, monkeypatch, capsys):
    culprit, message = corrupt(world)
    before = C.snapshot(world.root)
    err = run(train.main, train_args(world.root, tmp_path), monkeypatch, capsys)
    assert "pre-flight check" in err and culprit in err and message in err, err
    assert "data.check=false" in err
    assert C.snapshot(world.root) == before
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_evaluation_refuses_a_broken_test_map(world, tmp_path, monkeypatch, capsys):
    test_scene = world.ds.scenes("test")[0]
    trav = world.ds.trav_map_path(test_scene.name)
    trav.write_bytes(trav.read_bytes()[:100])
    before = C.snapshot(world.root)
    err = run(evaluate.main, eval_args(world.root, tmp_path, "+experiment=loc_astar_gt"), monkeypatch, capsys)
    assert "pre-flight check" in err and f"{trav.parent.name}/{trav.name}: unreadable image" in err
    assert C.snapshot(world.root) == before


def test_evaluation_checks_only_what_it_reads(world, tmp_path):
    C.missing_frame(world)  # a train scene's frame: rollouts read the test scenes and render their own frames
    cfg = compose("evaluate", ["+experiment=loc_astar_gt", f"data.root={world.root}", f"run_dir={tmp_path / 'run'}",
                               "evaluation.progress=false", "evaluation.plots=0", "evaluation.max_episodes=1"])
    assert evaluate.evaluate(cfg)["episodes"] == 1


def test_evaluation_needs_start_goal_pairs(world, tmp_path, monkeypatch, capsys):
    test_scene = world.ds.scenes("test")[0]
    (test_scene.dir / "test_episodes.json").unlink()
    err = run(evaluate.main, eval_args(world.root, tmp_path, "+experiment=loc_astar_gt"), monkeypatch, capsys)
    assert f"{test_scene.name}: no test_episodes.json" in err


# ---------------------------------------------------------------- checkpoints

def _save(path, model) -> str:
    """A Lightning-shaped checkpoint of ``model`` (weights and hyper-parameters)."""
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams)}, path)
    return str(path)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    folder = tmp_path_factory.mktemp("checkpoints")
    flodiff = {name: _save(folder / f"{name}.ckpt", hydra.utils.instantiate(
        compose("train", [f"+experiment={name}", *TINY_MODEL, *extra]).model))
        for name, extra in (("loc_gt", []), ("naive", []))}
    wider = _save(folder / "wider.ckpt", hydra.utils.instantiate(
        compose("train", ["+experiment=loc_gt", *TINY_MODEL, "model.d_model=32"]).model))
    localizer = _save(folder / "f3loc.ckpt", F3LocLocalizer(backbone="test_resnet", num_bins=16, embed_dim=32,
                                                             num_heads=4))
    random = folder / "random.ckpt"
    random.write_bytes(os.urandom(2048))
    truncated = folder / "truncated.ckpt"
    truncated.write_bytes((folder / "loc_gt.ckpt").read_bytes()[:5000])
    return {**flodiff, "wider": wider, "f3loc": localizer, "random": str(random), "truncated": str(truncated),
            "missing": str(folder / "missing.ckpt")}


@pytest.mark.parametrize("experiment, key, which, says", [
    ("loc_gt", "ckpt_path", "missing", "checkpoint not found"),
    ("loc_gt", "ckpt_path", "random", "is not a checkpoint"),
    ("loc_gt", "ckpt_path", "truncated", "is not a readable checkpoint (cut short or corrupt)"),
    ("loc_gt", "ckpt_path", "f3loc", "holds an F3Loc-style localizer, expected a FloDiff policy of variant 'loc'"),
    ("loc_gt", "ckpt_path", "naive", "is a FloDiff policy of variant 'naive', this experiment needs variant 'loc'"),
    ("naive", "ckpt_path", "loc_gt", "variant 'loc', this experiment needs variant 'naive'"),
    ("f3loc", "ckpt_path", "loc_gt", "holds a FloDiff policy, expected an F3Loc-style localizer"),
    ("loc_astar_f3", "pose.checkpoint", "loc_gt", "holds a FloDiff policy, expected an F3Loc-style localizer"),
    ("loc_astar_f3", "pose.checkpoint", None, "pose.checkpoint is required"),
])
def test_evaluation_names_the_checkpoint_and_the_kind_expected(micro_world, checkpoints, tmp_path, monkeypatch,
                                                               capsys, experiment, key, which, says):
    extra = [f"{key}={checkpoints[which]}"] if which else []
    err = run(evaluate.main, eval_args(micro_world, tmp_path, f"+experiment={experiment}", *extra), monkeypatch,
              capsys)
    assert says in err and err.startswith(f"error: {key}"), err
    if which:
        assert checkpoints[which] in err


@pytest.mark.parametrize("which, says", [
    ("random", "is not a checkpoint"),
    ("naive", "variant 'naive', this experiment needs variant 'loc'"),
    ("f3loc", "expected a FloDiff policy"),
    ("wider", "belong to a model with other settings"),
])
def test_resuming_training_checks_the_checkpoint(micro_world, checkpoints, tmp_path, monkeypatch, capsys, which,
                                                 says):
    err = run(train.main, train_args(micro_world, tmp_path, f"ckpt_path={checkpoints[which]}"), monkeypatch, capsys)
    assert says in err and checkpoints[which] in err, err


# ---------------------------------------------------------------- the other commands

def test_generate_refuses_unknown_keys_and_foreign_folders(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    err = run(generate.main, ["world=tiny", f"out_dir={out}", "+world.foo=1", f"hydra.run.dir={tmp_path / 'run'}"],
              monkeypatch, capsys)
    assert "world: unknown key(s) ['foo']" in err and not out.exists()
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    err = run(generate.main, ["world=tiny", f"out_dir={out}", f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch,
              capsys)
    assert f"{out} is not empty" in err and (out / "notes.txt").read_text() == "mine"


def test_report_and_validate_name_what_is_missing(tmp_path, monkeypatch, capsys):
    err = run(report.main, [str(tmp_path)], monkeypatch, capsys, argv=True)
    assert f"no metrics.json under {tmp_path}" in err
    (tmp_path / "metrics.json").write_text("{not json")
    err = run(report.main, [str(tmp_path)], monkeypatch, capsys, argv=True)
    assert f"unreadable {tmp_path / 'metrics.json'}" in err
    err = run(validate.main, [str(tmp_path / "nowhere")], monkeypatch, capsys, argv=True)
    assert "dataset root not found" in err
