"""The paired comparison of two runs (flona.evaluation.comparison, ``python -m flona.report compare``)."""

import json
import math

import numpy as np
import pytest

from flona.evaluation.comparison import compare_runs, mcnemar_exact
from flona.evaluation.episode import EpisodeResult, EpisodeSpec
from flona.evaluation.results import ResultsWriter, compute_metrics, write_metrics
from flona.report import main as report_main

GOAL = (0.0, 0.0)


def _result(scene: str, traj: int, reached: bool, bumps: int = 0, blocked: bool | None = None) -> EpisodeResult:
    """An episode from (3, 0) towards the goal: ends at it (reached) or stays 2 m away, ``bumps`` collided states;
    ``blocked``: whether its floor-plan route runs into furniture."""
    end = 0.1 if reached else 2.0
    xs = [3.0] + [3.0] * bumps + [end]
    flags = [0] + [1] * bumps + [0]
    states = np.array([[x, 0.0, x + 0.27, 0.0, f] for x, f in zip(xs, flags)])
    spec = EpisodeSpec(scene, traj, (3.0, 0.0, math.pi), GOAL, 2.9, expert_path_length=3.0, route_blocked=blocked)
    return EpisodeResult(spec, states, "reached" if reached else "stuck", 0, 3.0 - end, bumps, end)


def _run(tmp_path, name: str, outcomes: list[tuple], blocked=lambda traj: None):
    run = tmp_path / name
    writer = ResultsWriter(run)
    for scene, traj, reached, bumps in outcomes:
        writer.add(_result(scene, traj, reached, bumps, blocked(traj)))
    write_metrics(run, compute_metrics(run, name))
    return run


# 16 pairs over 4 scenes: A alone succeeds on 10, B alone on 2, both on 3, neither on 1; A bumps twice per episode
PAIRS = [(True, False)] * 10 + [(False, True)] * 2 + [(True, True)] * 3 + [(False, False)]


def _pair_runs(tmp_path, blocked=lambda traj: None):
    keys = [(f"Scene{i % 4}_0", i) for i in range(len(PAIRS))]
    a = _run(tmp_path, "a", [(s, k, ra, 2) for (s, k), (ra, _) in zip(keys, PAIRS)], blocked)
    b = _run(tmp_path, "b", [(s, k, rb, 0) for (s, k), (_, rb) in zip(keys, PAIRS)], blocked)
    return a, b


def test_subsets_of_blocked_and_clear_routes(tmp_path):
    # the first 8 pairs (A alone wins all of them) have a blocked floor-plan route
    a, b = _pair_runs(tmp_path, blocked=lambda traj: traj < 8)
    metrics = json.loads((a / "metrics.json").read_text())
    sub = metrics["subsets"]
    assert sub["route_blocked"]["episodes"] == 8 and sub["route_clear"]["episodes"] == 8
    assert sub["route_blocked"]["sr"]["0.3"]["inf"] == 100.0 and sub["route_clear"]["sr"]["0.3"]["inf"] == 62.5
    blocked = {(c.tau_d, c.tau_c): c for c in compare_runs(a, b, subset="route_blocked")}
    clear = {(c.tau_d, c.tau_c): c for c in compare_runs(a, b, subset="route_clear")}
    assert (blocked[("0.3", "inf")].wins_a, blocked[("0.3", "inf")].wins_b) == (8, 0)
    assert (clear[("0.3", "inf")].wins_a, clear[("0.3", "inf")].wins_b) == (2, 2)
    assert "route_blocked" in (a / "metrics.md").read_text()
    with pytest.raises(ValueError, match="subset must be one of"):
        compare_runs(a, b, subset="furnished")


def test_mcnemar_exact_p():
    assert mcnemar_exact(10, 2) == pytest.approx(2 * (1 + 12 + 66) / 4096)
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(3, 3) == 1.0


def test_compare_two_hand_written_runs(tmp_path):
    a, b = _pair_runs(tmp_path)
    cells = compare_runs(a, b)
    at = {(c.tau_d, c.tau_c): c for c in cells}
    inf = at[("0.3", "inf")]
    assert (inf.wins_a, inf.wins_b) == (10, 2) and inf.p_value == pytest.approx(158 / 4096)
    assert inf.sr_a == pytest.approx(100 * 13 / 16) and inf.sr_b == pytest.approx(100 * 5 / 16)
    assert inf.sr.value == pytest.approx(50.0) and inf.sr.low <= 50.0 <= inf.sr.high
    assert inf.verdict() == "holds"
    assert inf.collisions.value == pytest.approx(2.0) and inf.collisions.low == pytest.approx(2.0)
    # under the paper's rule 2 collisions fail A at tau_c 1: then B wins those pairs
    one = at[("0.3", "1")]
    assert (one.wins_a, one.wins_b) == (0, 5) and one.verdict() == "undecided"  # p = 0.0625
    zero = at[("0.3", "0")]
    assert zero.sr_a == 0.0 and zero.wins_b == 5


def test_compare_refuses_other_episodes(tmp_path):
    a, b = _pair_runs(tmp_path)
    other = _run(tmp_path, "c", [("Scene0_0", 0, True, 0), ("Scene9_0", 99, True, 0)])
    with pytest.raises(ValueError, match=r"did not run the same episodes.*Scene0_0 traj 4 is in \S*a only"):
        compare_runs(a, other)
    records = [json.loads(line) for line in (b / "episodes.jsonl").read_text().splitlines()]
    records[0]["goal"] = [1.0, 1.0]
    (b / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in records) + "\n")
    with pytest.raises(ValueError, match="Scene0_0 traj 0 has goal"):
        compare_runs(a, b)


def test_compare_command(tmp_path, capsys):
    a, b = _pair_runs(tmp_path)
    assert report_main(["compare", str(a), str(b), "--tau-c", "inf", "--out", str(tmp_path / "cmp.md")]) == 0
    out = capsys.readouterr().out
    assert "pairs won 10 / 2, McNemar p = 0.0386" in out and "| 0.3 | inf | 81.2 | 31.2 | 10 | 2 |" in out
    assert "pairs won 10 / 2" in (tmp_path / "cmp.md").read_text()
    with pytest.raises(SystemExit) as stop:
        report_main(["compare", str(a), str(tmp_path / "nowhere")])
    assert stop.value.code == 2 and "not a directory" in capsys.readouterr().err


def test_ablation_table_pairs_each_variant_with_the_full_recipe(tmp_path, capsys):
    full, variant = _pair_runs(tmp_path)  # the full recipe wins 10 pairs, the variant 2; the full bumps twice
    (variant / ".hydra").mkdir()
    (variant / ".hydra" / "overrides.yaml").write_text("- evaluation.bump_radius=0\n- hydra.run.dir=x\n")
    assert report_main(["ablation", str(full), str(variant), "--tau-c", "inf", "0",
                        "--out", str(tmp_path / "ablation.md")]) == 0
    out = capsys.readouterr().out
    assert "16 episodes paired" in out
    assert "| full recipe | 81.2 |  |  | 0.0 |  |  |  |" in out
    # at tau_c 0 the full recipe (2 bumps each) succeeds nowhere: the variant wins all 5 of its successes
    assert "| evaluation.bump_radius=0 | 31.2 | 10 / 2 | 0.039 | 31.2 | 0 / 5 | 0.062 | -2.00 [-2.00, -2.00] |" in out
    assert "evaluation.bump_radius=0" in (tmp_path / "ablation.md").read_text()
    assert report_main(["ablation", str(full), f"no bump memory={variant}"]) == 0
    assert "| no bump memory | 31.2 | 10 / 2 |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        report_main(["ablation", str(full)])
    assert stop.value.code == 2
