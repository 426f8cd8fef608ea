import math

import numpy as np
import pytest
import torch

from flona.evaluation.metrics import (TAU_C, TAU_D, MetricsConfig, NavigationMetrics, cluster_bootstrap,
                                      collision_counts, episode_outcomes, percentile_interval)


def log(points, collisions=None):
    """(T, 5) states at ``points`` heading +x, with the given collision flags."""
    points = np.asarray(points, float)
    flags = np.zeros(len(points)) if collisions is None else np.asarray(collisions, float)
    return np.column_stack([points, points + [0.27, 0.0], flags])


GOAL = np.array([0.0, 0.0])


def test_collision_budget_used_up_before_success():
    # the authors' rule: two collisions on the way, then the goal: fails at tau_c = 1 (and 2), succeeds with more
    states = log([[3, 0], [2, 0], [2, 0], [2, 0], [1, 0], [0.1, 0]], [0, 0, 1, 1, 0, 0])
    o = episode_outcomes(states, GOAL, 2.9, tau_d=[0.3], tau_c=[1, 2, 3, math.inf], collision_rule="authors")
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
    o = episode_outcomes(states, GOAL, 1.9, tau_d=[0.3], tau_c=[50, 60, math.inf], collision_rule="authors")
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
    with pytest.raises(ValueError, match="collision_rule"):
        episode_outcomes(log([[1, 0]]), GOAL, 1.0, collision_rule="strict")
    with pytest.raises(ValueError, match="metrics.spl_length"):
        MetricsConfig(spl_length="euclidean")


@pytest.mark.parametrize("hits, paper, authors", [
    ([0, 0, 0], [True, True, True], [False, True, True]),  # no collision: only the authors' tau_c = 0 fails
    ([1, 0, 0], [False, True, True], [False, False, True]),  # one: the paper's rule allows it at tau_c = 1
    ([1, 0, 1], [False, False, True], [False, False, False]),  # two
])
def test_both_collision_rules_on_zero_one_and_two_collisions(hits, paper, authors):
    # three states on the way, then the goal; collisions at the given states, tau_c = 0, 1, 2
    states = log([[3, 0], [2, 0], [1.5, 0], [1, 0], [0.1, 0]], [0, *hits, 0])
    for rule, expected in (("paper", paper), ("authors", authors)):
        o = episode_outcomes(states, GOAL, 2.9, tau_d=[0.3], tau_c=[0, 1, 2], collision_rule=rule)
        assert o.success[0].tolist() == expected, rule
        assert (o.spl <= o.success).all()


def test_a_contact_event_counts_once():
    flags = np.array([0, 1, 1, 1, 0, 0, 1, 0, 1, 1])
    assert collision_counts(flags, "state").tolist() == [0, 1, 2, 3, 3, 3, 4, 4, 5, 6]
    assert collision_counts(flags, "contact").tolist() == [0, 1, 1, 1, 1, 1, 2, 2, 3, 3]
    # a bump with two blocked turns is 3 collisions by state, 1 by contact
    states = log([[3, 0], [2, 0], [2, 0], [2, 0], [2, 0], [0.1, 0]], [0, 1, 1, 1, 0, 0])
    by_state = episode_outcomes(states, GOAL, 2.9, tau_d=[0.3], tau_c=[1, 3])
    by_contact = episode_outcomes(states, GOAL, 2.9, tau_d=[0.3], tau_c=[1, 3], collision_unit="contact")
    assert by_state.success[0].tolist() == [False, True] and by_contact.success[0].tolist() == [True, True]


def test_spl_never_exceeds_success(rng):
    for _ in range(200):
        T = int(rng.integers(1, 30))
        states = log(rng.uniform(-2, 2, (T, 2)), rng.random(T) < 0.2)
        o = episode_outcomes(states, GOAL, float(rng.uniform(0, 5)))
        assert (o.spl <= o.success).all() and (o.spl >= 0).all() and (o.spl <= 1).all()


def _episodes():
    good = log([[3, 0], [1.5, 0], [0.0, 0.0]], [0, 0, 0])  # straight, no collision: SPL 1
    bumpy = log([[3, 0], [3, 0], [0.28, 0]], [0, 1, 0])  # one collision, ends 0.28 m away
    lost = log([[3, 0], [4, 0]], [0, 0])
    return [good, bumpy, lost], np.zeros((3, 2)), np.array([3.0, 2.72, 3.0])


def test_navigation_metrics_grid_and_mean_collisions():
    states, goals, lengths = _episodes()
    m = NavigationMetrics(MetricsConfig(collision_rule="authors"))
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
    paper = NavigationMetrics()  # the paper's rule: the bumpy one's single collision is within tau_c 1
    paper.update(states, goals, lengths)
    assert paper.compute()["sr"][i30, c1].item() == pytest.approx(200 / 3)
    assert paper.compute()["sr"][i30, TAU_C.index(0)].item() == pytest.approx(100 / 3)
    empty = NavigationMetrics()
    empty.update(states[2:], goals[2:], lengths[2:])
    assert torch.isnan(empty.compute()["mean_collisions"]).all()


def test_navigation_metrics_states_join_across_processes():
    states, goals, lengths = _episodes()
    scenes = ["a", "b", "b"]
    whole, a, b = NavigationMetrics(), NavigationMetrics(), NavigationMetrics()
    whole.update(states, goals, lengths, scenes)
    a.update(states[:1], goals[:1], lengths[:1], scenes[:1])
    b.update(states[1:], goals[1:], lengths[1:], scenes[1:])
    a.merge_state(b)  # what DDP's concatenation does
    for key, value in whole.compute().items():
        assert torch.allclose(value, a.compute()[key], equal_nan=True), key
    with pytest.raises(ValueError, match="goals"):
        whole.update(states, goals[:1], lengths)
    with pytest.raises(ValueError, match="collisions_tau_d"):
        NavigationMetrics(MetricsConfig(tau_d=(0.25,)))


def test_scene_interval_is_wider_than_wilson_under_strong_scene_effects():
    # 8 scenes x 30 episodes: half the scenes succeed 95 %, half 45 %; episodes within a scene are alike
    success = np.concatenate([np.arange(30) < (28 if s % 2 else 14) for s in range(8)]).astype(float)
    scenes = np.repeat(np.arange(8), 30)
    n = torch.tensor(240.0, dtype=torch.float64)
    wilson = wilson_interval_of(success.sum(), n)
    clustered = 100 * percentile_interval(cluster_bootstrap(success, scenes, 4000, seed=0))
    assert clustered[0] < wilson[0] and clustered[1] > wilson[1]
    assert (clustered[1] - clustered[0]) > 1.5 * (wilson[1] - wilson[0])
    # every scene at the same 70 %: the scenes vary not at all, and neither does the clustered estimate
    even = np.concatenate([np.arange(30) < 21 for _ in range(8)]).astype(float)
    assert percentile_interval(cluster_bootstrap(even, scenes, 500, seed=0)).tolist() == [0.7, 0.7]
    # seeded: the same draw twice
    assert np.array_equal(cluster_bootstrap(success, scenes, 50, seed=3), cluster_bootstrap(success, scenes, 50, seed=3))


def wilson_interval_of(successes: float, n: torch.Tensor) -> list[float]:
    from flona.evaluation.metrics import wilson_interval

    return wilson_interval(torch.tensor(successes, dtype=torch.float64), n).tolist()


def test_navigation_metrics_give_scene_intervals_and_collision_intervals():
    states, goals, lengths = _episodes()
    m = NavigationMetrics()
    m.update(states * 1, goals, lengths, ["a", "a", "b"])
    out = m.compute()
    assert out["sr_ci_scene"].shape == (len(TAU_D), len(TAU_C), 2)
    low, high = out["sr_ci_scene"][..., 0], out["sr_ci_scene"][..., 1]
    assert (low <= out["sr"] + 1e-9).all() and (out["sr"] <= high + 1e-9).all()
    assert out["mean_collisions_ci"].shape == (len(TAU_C), 2)
    one = NavigationMetrics()
    one.update(states, goals, lengths, ["a", "a", "a"])
    assert torch.isnan(one.compute()["sr_ci_scene"]).all()  # one scene: no clustered interval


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
