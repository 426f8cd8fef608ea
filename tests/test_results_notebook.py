"""``notebooks/results.ipynb`` on a folder of tiny evaluation runs: Loc-A*(GT) and the route follower on the micro
world (no training) and a randomly initialised localizer's offline evaluation."""

from pathlib import Path

import nbformat
import pytest
import torch
from nbclient import NotebookClient

from flona import results_plots as rp
from flona.config import compose
from flona.evaluate import evaluate
from flona.localization import F3LocLocalizer
from test_localizer_integration import TINY_NET

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "results.ipynb"


def _evaluate(run_dir, root, *overrides):
    evaluate(compose("evaluate", [f"data.root={root}", f"run_dir={run_dir}", "evaluation.progress=false",
                                  "evaluation.plots=2", "logger=none", *overrides]))


@pytest.fixture(scope="module")
def results(micro_world, tmp_path_factory):
    """A folder of run dirs as ``make run`` leaves them, and a localizer evaluation beside them."""
    folder = tmp_path_factory.mktemp("results")
    for experiment in ("loc_astar_gt", "route_gt"):
        _evaluate(folder / f"eval_{experiment}", micro_world, f"+experiment={experiment}")
    torch.manual_seed(0)
    localizer = F3LocLocalizer(num_columns=8, fov=45.0, **TINY_NET)
    ckpt = tmp_path_factory.mktemp("localizer") / "localizer.ckpt"
    torch.save({"state_dict": localizer.state_dict(), "hyper_parameters": dict(localizer.hparams),
                "datamodule_hyper_parameters": {"image_size": 32, "table_cell": 0.2}}, ckpt)
    _evaluate(folder / "eval_localizer", micro_world, "+experiment=f3loc", f"ckpt_path={ckpt}", "data.image_size=32",
              f"data.table_cache_dir={folder.parent / 'tables'}", "localization.frames_per_scene=6",
              "localization.sequence_length=12", "localization.num_sequences=2")
    return folder


def test_runs_are_found_and_paired(results):
    runs = rp.find_runs(results)
    assert [r.name for r in runs.navigation] == ["eval_loc_astar_gt", "eval_route_gt"]
    assert [r.name for r in runs.localization] == ["eval_localizer"]
    a, b = rp.default_pair(runs)
    assert (a.method, b.method) == ("route_gt", "loc_astar_gt")  # the follower against Loc-A*(GT)
    a, b = rp.default_pair(runs, "eval_loc_astar_gt, eval_route_gt")
    assert (a.method, b.method) == ("loc_astar_gt", "route_gt")
    with pytest.raises(KeyError, match="no evaluation run 'eval_nope'"):
        rp.default_pair(runs, "eval_nope,eval_route_gt")
    with pytest.raises(FileNotFoundError, match="no metrics.json"):
        rp.find_runs(results / "eval_loc_astar_gt" / "trajectories")
    assert rp.results_dir({"FLONA_RESULTS": str(results)}) == results


@pytest.mark.slow
def test_results_notebook_draws_its_figures(results, micro_world, tmp_path, monkeypatch):
    figures = tmp_path / "figures"
    monkeypatch.setenv("FLONA_RESULTS", str(results))
    monkeypatch.setenv("FLONA_DATA", str(micro_world))
    monkeypatch.setenv("FLONA_FIGURES", str(figures))
    monkeypatch.delenv("FLONA_COMPARE", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()
    outputs = [o for c in nb.cells for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.get("output_type") == "error"]
    assert not errors, errors[0]["evalue"] if errors else ""
    drawn = {p.name for p in figures.glob("*.png")}
    assert drawn == {"sr_spl_against_tau_c.png", "paths_route_gt.png", "paths_loc_astar_gt.png",
                     "paired_comparison.png", "localization_recall_0.png"}
    assert all((figures / name).read_bytes()[:4] == b"\x89PNG" for name in drawn)
    assert sum("image/png" in o.get("data", {}) for o in outputs) == len(drawn)  # each one shown
    text = "".join(o.get("text", "") for o in outputs) + "".join(o.get("data", {}).get("text/markdown", "")
                                                                  for o in outputs)
    assert "route follower (GT) vs Loc-A*(GT) at tau_d = 0.3 m, tau_c = 50" in text
    assert "| 0.3 | inf |" in text  # the comparison table, every tau_c at tau_d 0.3
    assert "no localization_metrics.json" not in text
