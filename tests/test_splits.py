"""Training never reads the test scenes: validation, checkpoints and the localizer's calibration come from the
val split alone, and the holdout of data without one (flona.data.splits)."""

import json
import shutil

import numpy as np
import pytest
import torch

from flona.config import compose
from flona.data.reader import FloNaDataset
from flona.data.splits import validation_holdout
from flona.io import write_png
from flona.train import train
from test_train import TINY_MODEL

TINY_LOCALIZER = ["model.backbone=test_resnet", "model.num_bins=16", "model.embed_dim=32", "model.num_heads=4",
                  "model.num_columns=8", "model.val_localize_frames=8", "data.image_size=32", "data.batch_size=4",
                  "data.num_workers=0", "data.frames_per_epoch=16", "data.max_val_frames=8", "trainer.max_epochs=1",
                  "trainer.check_val_every_n_epoch=1", "logger=csv", "data.table_cell=0.2"]
RUNS = {"loc_gt": ["+experiment=loc_gt", *TINY_MODEL, "trainer.max_epochs=1", "+trainer.limit_train_batches=3"],
        "f3loc": ["+experiment=f3loc", *TINY_LOCALIZER]}


def _blank_test_frames(root):
    """Every frame of every test scene replaced by a black image of the same size."""
    ds = FloNaDataset(root)
    blanked = 0
    for entry in ds.scenes("test"):
        for k in ds.trajectory_ids(entry.name):
            for path in ds.frame_paths(entry.name, k):
                write_png(path, np.zeros_like(ds.frame(entry.name, k, int(path.stem))))
                blanked += 1
    return blanked


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


@pytest.mark.slow
@pytest.mark.parametrize("experiment", list(RUNS))
def test_blanked_test_frames_change_nothing_in_training(micro_world, tmp_path, experiment):
    blank = tmp_path / "blank_world"
    shutil.copytree(micro_world, blank)
    assert _blank_test_frames(blank) > 0
    runs = {}
    for name, root in (("as_generated", micro_world), ("blanked", blank)):
        run_dir = tmp_path / name
        tables = [f"data.table_cache_dir={tmp_path / name / 'tables'}"] if experiment == "f3loc" else []
        metrics = train(compose("train", [*RUNS[experiment], f"data.root={root}", f"run_dir={run_dir}", *tables]))
        runs[name] = (metrics, run_dir)
    (a, dir_a), (b, dir_b) = runs["as_generated"], runs["blanked"]
    assert a == b and len(a) >= 4  # every validation metric, to the last bit
    if experiment == "f3loc":
        assert "val/temperature" in a  # the calibrated temperature with them
    wa, wb = _weights(dir_a / "checkpoints" / "last.ckpt"), _weights(dir_b / "checkpoints" / "last.ckpt")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    best = [sorted(p.name for p in (d / "checkpoints").glob("best-*.ckpt")) for d in (dir_a, dir_b)]
    assert best[0] == best[1] and best[0]
    assert json.loads((dir_a / "train_metrics.json").read_text()) == json.loads((dir_b / "train_metrics.json").read_text())


def test_holdout_is_seeded_and_named(released_pair):
    root = released_pair[1]
    assert validation_holdout(root, 1, seed=0, announce=False) == validation_holdout(root, 1, seed=0, announce=False)
    picks = {validation_holdout(root, 1, seed=s, announce=False) for s in range(8)}
    assert picks == {("Beach_0",), ("Beach_1",)}  # the seed chooses among the train scenes only
    assert validation_holdout(root, ["Beach_0"], announce=False) == ("Beach_0",)
    ds = FloNaDataset(root, holdout=("Beach_0",))
    assert [s.name for s in ds.scenes("val")] == ["Beach_0"] and ds.folders(["train", "val"]) == ["train"]
    with pytest.raises(ValueError, match="validation scene 'Adrian_0' is a test scene"):
        FloNaDataset(root, holdout=("Adrian_0",))
