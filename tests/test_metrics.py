import math

import numpy as np
import pytest
import torch

from flona.evaluation.metrics import TAU_C, TAU_D, NavigationMetrics, episode_outcomes


def log(points, collisions=None):
    """(T, 5) states at ``points`` heading +x, with the given collision flags."""
    points = np.asarray(points, float)
    flags = np.zeros(len(points)) if collisions is None else np.asarray(collisions, float)
    return np.column_stack([points, points + [0.27, 0.0], flags])


GOAL = np.array([0.0, 0.0])


def test_collision_budget_used_up_before_success():
    # two collisions on the way, then the goal: fails at tau_c = 1 (and 2), succeeds with a larger budget
    states = log([[3, 0], [2, 0], [2, 0], [2, 0], [1, 0], [0.1, 0]], [0, 0, 1, 1, 0, 0])
    o = episode_outcomes(states, GOAL, 2.9, tau_d=[0.3], tau_c=[1, 2, 3, math.inf])
    assert o.success[0].tolist() == [False, False, True, True]
    assert o.collisions[0].tolist() == [1, 2, 2, 2]  # counted up to where the walk stopped
    assert o.spl[0, 0] == 0.0 and o.spl[0, 2] == pytest.approx(1.0)  # p = 2.9 = l
    # the failed walks stopped at the collision state: p = 1 m walked
    assert o.path_length[0, 0] == pytest.approx(1.0)


def test_success_is_strictly_below_tau_d():
    states = log([[2, 0], [0.25, 0]])  # ends exactly 0.25 m from the goal (exact in binary)
    o = episode_outcomes(states, GOAL, 1.9, tau_d=[0.25, 0.3], tau_c=[math.inf])
    assert o.success[:, 0].tolist() == [False, True]
    assert o.spl[1, 0] == pytest.approx(1.0)  # p = 1.75 < l


def test_success_stops_the_walk_for_spl_and_collisions():
    # reaches 0.2 m after 1.8 m, then wanders off and collides: neither counts
    states = log([[2, 0], [0.2, 0], [5, 0], [5, 0]], [0, 0, 0, 1])
    o = episode_outcomes(states, GOAL, 1.2, tau_d=[0.3], tau_c=[1])
    assert o.success[0, 0] and o.collisions[0, 0] == 0
    assert o.spl[0, 0] == pytest.approx(1.2 / 1.8)
    assert o.soft_spl[0, 0] == pytest.approx((1 - 0.2 / 2) * 1.2 / 1.8)


def test_zero_length_shortest_path():
    at_goal = episode_outcomes(log([[0.1, 0]]), GOAL, 0.0, tau_d=[0.3], tau_c=[1])
    assert at_goal.success[0, 0] and at_goal.spl[0, 0] == 1.0
    detour = episode_outcomes(log([[0.1, 0], [1, 0], [0.1, 0]]), GOAL, 0.0, tau_d=[0.05], tau_c=[1])
    assert not detour.success[0, 0] and detour.spl[0, 0] == 0.0 and np.isfinite(detour.soft_spl).all()


def test_infinite_budget_and_failure_when_both_happen_at_one_state():
    states = log([[2, 0]] * 60 + [[0.1, 0]], [0] + [1] * 59 + [1])
    o = episode_outcomes(states, GOAL, 1.9, tau_d=[0.3], tau_c=[50, 60, math.inf])
    # the 60th collision happens at the state that reaches the goal: a failure at tau_c = 60
    assert o.success[0].tolist() == [False, False, True]
    assert o.collisions[0, 2] == 60


def test_bad_logs_are_refused():
    with pytest.raises(ValueError, match="T >= 1, 5"):
        episode_outcomes(np.zeros((3, 4)), GOAL, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        episode_outcomes(np.full((3, 5), np.nan), GOAL, 1.0)
    with pytest.raises(ValueError, match="shortest_path_length"):
        episode_outcomes(log([[1, 0]]), GOAL, -1.0)


def _episodes():
    good = log([[3, 0], [1.5, 0], [0.0, 0.0]], [0, 0, 0])  # straight, no collision: SPL 1
    bumpy = log([[3, 0], [3, 0], [0.28, 0]], [0, 1, 0])  # one collision, ends 0.28 m away
    lost = log([[3, 0], [4, 0]], [0, 0])
    return [good, bumpy, lost], np.zeros((3, 2)), np.array([3.0, 2.72, 3.0])


def test_navigation_metrics_grid_and_mean_collisions():
    states, goals, lengths = _episodes()
    m = NavigationMetrics()
    m.update(states, goals, lengths)
    out = m.compute()
    assert out["sr"].shape == (len(TAU_D), len(TAU_C)) and int(out["episodes"]) == 3
    i25, i30 = TAU_D.index(0.25), TAU_D.index(0.30)
    c1, c10 = TAU_C.index(1), TAU_C.index(10)
    assert out["sr"][i25, c10].item() == pytest.approx(100 / 3)  # the bumpy one stops 0.28 m away
    assert out["sr"][i30, c1].item() == pytest.approx(100 / 3)  # its collision fails it at tau_c 1
    assert out["sr"][i30, c10].item() == pytest.approx(200 / 3)
    assert out["spl"][i30, c10].item() == pytest.approx(100 * (1 + 1) / 3)
    assert out["mean_collisions"][c1].item() == 0.0 and out["mean_collisions"][c10].item() == 0.5
    empty = NavigationMetrics()
    empty.update(states[2:], goals[2:], lengths[2:])
    assert torch.isnan(empty.compute()["mean_collisions"]).all()


def test_navigation_metrics_states_sum_across_processes():
    states, goals, lengths = _episodes()
    whole, a, b = NavigationMetrics(), NavigationMetrics(), NavigationMetrics()
    whole.update(states, goals, lengths)
    a.update(states[:1], goals[:1], lengths[:1])
    b.update(states[1:], goals[1:], lengths[1:])
    a.merge_state(b)  # what DDP's sum reduction does
    for key, value in whole.compute().items():
        assert torch.allclose(value, a.compute()[key], equal_nan=True), key
    with pytest.raises(ValueError, match="goals"):
        whole.update(states, goals[:1], lengths)
    with pytest.raises(ValueError, match="collisions_tau_d"):
        NavigationMetrics(tau_d=(0.25,))


def test_intervals_bracket_the_estimates_and_shrink_with_more_episodes():
    import torch

    from flona.evaluation.metrics import mean_interval, wilson_interval

    ci = wilson_interval(torch.tensor(40.0, dtype=torch.float64), torch.tensor(80.0, dtype=torch.float64))
    assert ci[0] < 50 < ci[1] and float(ci[1] - ci[0]) == pytest.approx(21.4, abs=0.3)  # 80 episodes: +-10.7
    wide = wilson_interval(torch.tensor(120.0, dtype=torch.float64), torch.tensor(240.0, dtype=torch.float64))
    assert float(wide[1] - wide[0]) < float(ci[1] - ci[0]) * 0.6
    zero = wilson_interval(torch.tensor(0.0, dtype=torch.float64), torch.tensor(10.0, dtype=torch.float64))
    assert float(zero[0]) == pytest.approx(0.0, abs=1e-9) and 0 < float(zero[1]) < 35
    values = torch.tensor([0.0, 0.5, 1.0, 0.5], dtype=torch.float64)
    low, high = mean_interval(values.sum(), (values ** 2).sum(), torch.tensor(4.0, dtype=torch.float64))
    half = float(1.959964 * values.std() / 2)  # sample std / sqrt(4)
    assert float(low) == pytest.approx(100 * (0.5 - half), rel=1e-6)
    assert float(high) == pytest.approx(100 * (0.5 + half), rel=1e-6)
