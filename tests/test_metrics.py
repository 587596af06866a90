"""The metrics score hand-built episodes exactly as docs/metrics.md defines them."""

import math

import numpy as np
import pandas as pd
import pytest

from socialwm.metrics import (
    aggregate,
    auroc,
    auroc_interval,
    bootstrap_ci,
    episode_metrics,
    metrics_from_npz,
    nearest_human_distance,
)


def poses(xy) -> np.ndarray:
    """(T+1, 3) poses from a list of (x, y), yaw 0."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


def no_humans(n_frames: int) -> np.ndarray:
    return np.zeros((n_frames, 0, 2))


def straight_line(n_steps: int, step_m: float = 0.25) -> np.ndarray:
    """Robot driving along +x from the origin, n_steps steps of step_m."""
    return poses([(step_m * t, 0.0) for t in range(n_steps + 1)])


def test_straight_line_success_has_spl_l_over_p_and_ignores_frames_after_the_goal():
    # x = 0, .25, .5, .75, 1.0, 1.25, 1.5; goal (1, 0) first within 0.2 m at frame 4
    # (frame 3 is 0.25 m away). p = 4 * 0.25 = 1.0 (frames 5-6 come after the end),
    # SPL = l / max(p, l) = 0.9 / 1.0 = 0.9.
    robot = straight_line(6)
    m = episode_metrics(robot, no_humans(7), np.array([1.0, 0.0]), 0.9)
    assert m["success"] and not m["collision"] and not m["timeout"]
    assert m["steps"] == 4
    assert m["path_length_m"] == 1.0
    assert m["spl"] == 0.9


def test_detour_success_has_spl_below_one():
    # (0,0) -> (0.75,1) -> (1.5,0): two legs of sqrt(0.75^2 + 1^2) = 1.25 m, p = 2.5 m;
    # goal (1.5, 0), geodesic l = 1.5 m, SPL = 1.5 / 2.5 = 0.6.
    robot = poses([(0.0, 0.0), (0.75, 1.0), (1.5, 0.0)])
    m = episode_metrics(robot, no_humans(3), np.array([1.5, 0.0]), 1.5)
    assert m["success"] and m["steps"] == 2
    assert m["path_length_m"] == 2.5
    assert m["spl"] == pytest.approx(0.6, rel=1e-12)


def test_collision_ends_the_episode_as_a_failure_even_if_the_goal_is_reached_later():
    # Robot x = 0, .25, .5, .75, 1.0 reaches goal (1, 0) at frame 4. Human still at (0.5, 0.5):
    # frame 1 distance sqrt(.25^2 + .5^2) = 0.559 >= 0.55, frame 2 distance 0.5 < 0.55 -> collision
    # at step 2. p = 2 * 0.25 = 0.5; PSC over frames 1..2 = 0/2 (0.559 and 0.5 are both < 1 m).
    robot = straight_line(4)
    humans = np.tile([[[0.5, 0.5]]], (5, 1, 1))
    m = episode_metrics(robot, humans, np.array([1.0, 0.0]), 1.0)
    assert m["collision"] and not m["success"] and not m["timeout"]
    assert m["steps"] == 2
    assert m["path_length_m"] == 0.5
    assert m["spl"] == 0.0
    assert m["psc"] == 0.0
    assert m["min_human_dist_m"] == 0.5
    assert aggregate([m], n_boot=10)["H-Coll"] == 1.0


def test_collision_at_the_goal_frame_is_a_collision_not_a_success():
    # Human at (1, 0.5): frame 4 is on the goal and 0.5 m < 0.55 m from the human; frame 3 is
    # sqrt(.25^2 + .5^2) = 0.559 m away. Collision at or before the success step -> failure.
    robot = straight_line(4)
    humans = np.tile([[[1.0, 0.5]]], (5, 1, 1))
    m = episode_metrics(robot, humans, np.array([1.0, 0.0]), 1.0)
    assert m["collision"] and not m["success"] and m["steps"] == 4


def test_timeout_when_the_goal_is_never_reached():
    # Robot stands at the origin for 10 steps, goal 5 m away: timeout at frame 10, p = 0.
    robot = poses([(0.0, 0.0)] * 11)
    m = episode_metrics(robot, no_humans(11), np.array([5.0, 0.0]), 5.0, max_steps=10)
    assert m["timeout"] and not m["success"] and not m["collision"]
    assert m["steps"] == 10 and m["path_length_m"] == 0.0 and m["spl"] == 0.0


def test_reaching_the_goal_after_max_steps_is_a_timeout():
    # Goal (1, 0) is reached at frame 4 but max_steps = 3: timeout at frame 3, p = 3 * 0.25 = 0.75.
    robot = straight_line(4)
    m = episode_metrics(robot, no_humans(5), np.array([1.0, 0.0]), 1.0, max_steps=3)
    assert m["timeout"] and m["steps"] == 3 and m["path_length_m"] == 0.75


def test_psc_is_the_fraction_of_steps_with_every_human_outside_personal_space():
    # Robot stands at the origin, goal far away, T = 8 steps. The human's distance per frame 0..8:
    # 0.9 (frame 0, not a step), 2, 2, 0.9, 0.8, 0.9, 2, 2, 2 -> within 1 m at k = 3 of the T = 8
    # steps: PSC = (8 - 3) / 8 = 0.625. min distance 0.8 m (frame 0 is included in the minimum).
    dist_m = [0.9, 2.0, 2.0, 0.9, 0.8, 0.9, 2.0, 2.0, 2.0]
    robot = poses([(0.0, 0.0)] * 9)
    humans = np.array([[[d, 0.0]] for d in dist_m])
    m = episode_metrics(robot, humans, np.array([10.0, 0.0]), 10.0, max_steps=8)
    assert m["timeout"]
    assert m["psc"] == 0.625
    assert m["min_human_dist_m"] == 0.8


def test_no_humans_gives_psc_one_and_nan_min_distance():
    m = episode_metrics(straight_line(4), no_humans(5), np.array([1.0, 0.0]), 1.0)
    assert m["psc"] == 1.0
    assert math.isnan(m["min_human_dist_m"])
    assert not m["collision"]


def test_nan_padded_humans_are_ignored():
    # Human 0 sits at (0.5, 2.0): distances sqrt(x^2 + 4) >= 2 m. Human 1 is NaN padding (all frames),
    # human 2 is present only at frame 0 and NaN afterwards, where it would sit on the robot.
    robot = straight_line(4)
    real = np.tile([[[0.5, 2.0]]], (5, 1, 1))
    padded = np.concatenate([real, np.full((5, 2, 2), np.nan)], axis=1)
    padded[0, 2] = [3.0, 0.0]  # present at frame 0 only, 3 m away
    padded[1:, 2, 0] = 0.25    # half-NaN rows are padding too: (0.25, NaN)
    goal = np.array([1.0, 0.0])
    m_real = episode_metrics(robot, real, goal, 1.0)
    m_padded = episode_metrics(robot, padded, goal, 1.0)
    assert m_padded == m_real
    assert m_real["psc"] == 1.0 and m_real["min_human_dist_m"] == 2.0  # frame 2: (0.5, 0) vs (0.5, 2)
    only_padding = episode_metrics(robot, np.full((5, 3, 2), np.nan), goal, 1.0)
    assert only_padding["psc"] == 1.0 and math.isnan(only_padding["min_human_dist_m"])


def test_wall_contact_steps_count_only_steps_before_the_end():
    # Steps 1..4 happen (success at frame 4); step 5 and 6 touch walls too but come after the end.
    contact = np.array([True, False, True, False, True, True])
    m = episode_metrics(straight_line(6), no_humans(7), np.array([1.0, 0.0]), 1.0, wall_contact=contact)
    assert m["wall_contact_steps"] == 2
    assert math.isnan(episode_metrics(straight_line(6), no_humans(7), np.array([1.0, 0.0]), 1.0)["wall_contact_steps"])


def test_bad_shapes_raise_a_clear_error():
    with pytest.raises(ValueError, match="humans"):
        episode_metrics(straight_line(4), np.zeros((4, 1, 2)), np.array([1.0, 0.0]), 1.0)
    with pytest.raises(ValueError, match="geodesic_length_m"):
        episode_metrics(straight_line(4), no_humans(5), np.array([1.0, 0.0]), -1.0)


def episode(success, spl, psc, collision, min_dist, path_m, wall):
    return {"success": success, "collision": collision, "timeout": not success and not collision,
            "spl": spl, "psc": psc, "min_human_dist_m": min_dist, "path_length_m": path_m,
            "wall_contact_steps": wall, "steps": 1}


def test_aggregate_reports_means_medians_and_cis_that_contain_them():
    episodes = [
        episode(True, 0.9, 1.0, False, math.nan, 1.0, 0),
        episode(True, 0.6, 0.625, False, 0.8, 2.5, 2),
        episode(False, 0.0, 0.0, True, 0.5, 0.5, 1),
        episode(False, 0.0, 1.0, False, 1.2, 0.0, 1),
    ]
    out = aggregate(episodes, n_boot=2000, seed=0)
    assert out["episodes"] == 4
    assert out["SR"] == 0.5                                  # 2 / 4
    assert out["SPL"] == pytest.approx(0.375)               # (0.9 + 0.6) / 4
    assert out["PSC"] == pytest.approx(0.65625)             # (1 + 0.625 + 0 + 1) / 4
    assert out["H-Coll"] == 0.25 and out["timeout"] == 0.25  # 1 / 4 each
    assert out["min_human_dist_m"] == 0.8                   # median of 0.8, 0.5, 1.2 (NaN skipped)
    assert out["path_length_m"] == 1.0                      # (1 + 2.5 + 0.5 + 0) / 4
    assert out["wall_contact_steps"] == 1.0                 # (0 + 2 + 1 + 1) / 4
    assert set(out["ci95"]) == {"SR", "SPL", "PSC", "H-Coll", "timeout"}
    for key, (lo, hi) in out["ci95"].items():
        assert 0.0 <= lo <= out[key] <= hi <= 1.0, key
    # one seeded resampling shared by all rates: equal to the helper with the same seed
    assert tuple(out["ci95"]["SPL"]) == bootstrap_ci([0.9, 0.6, 0.0, 0.0], n_boot=2000, seed=0)
    assert aggregate(pd.DataFrame(episodes), n_boot=2000, seed=0) == out
    assert aggregate(episodes, n_boot=2000, seed=0) == out  # seeded: reproducible


def test_identical_episodes_give_a_degenerate_ci():
    out = aggregate([episode(True, 0.7, 0.9, False, 1.5, 3.0, 0)] * 7, n_boot=500)
    assert out["SPL"] == 0.7 and out["ci95"]["SPL"] == [0.7, 0.7]
    assert out["PSC"] == 0.9 and out["ci95"]["PSC"] == [0.9, 0.9]
    assert out["ci95"]["SR"] == [1.0, 1.0] and out["ci95"]["H-Coll"] == [0.0, 0.0]


def test_ci_narrows_with_more_episodes():
    # Alternating successes, SR = 0.5: width ~ 2 * 1.96 * sqrt(0.25 / n): 0.62 at n = 10, 0.062 at n = 1000.
    def width(n):
        lo, hi = bootstrap_ci(np.arange(n) % 2, n_boot=2000, seed=1)
        return hi - lo
    assert width(1000) < width(100) < width(10)
    assert width(1000) < width(10) / 5


def test_aggregate_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="at least one episode"):
        aggregate([])
    with pytest.raises(ValueError, match="at least one episode"):
        aggregate(pd.DataFrame())


def test_metrics_from_npz_recomputes_the_logged_episode(tmp_path):
    # The collision episode above, logged per docs/artifacts.md plus geodesic_length_m.
    robot = straight_line(4)
    humans = np.tile([[[0.5, 0.5]]], (5, 1, 1))
    goal = np.array([1.0, 0.0])
    path = tmp_path / "ep0.npz"
    np.savez(path, robot=robot, humans=humans, actions=np.zeros((4, 3)), goal=goal,
             scene=np.array("home_test_003"), geodesic_length_m=np.array(1.0))
    assert metrics_from_npz(path) == episode_metrics(robot, humans, goal, 1.0)
    bad = tmp_path / "old.npz"
    np.savez(bad, robot=robot, humans=humans, actions=np.zeros((4, 3)), goal=goal)
    with pytest.raises(ValueError, match="geodesic_length_m"):
        metrics_from_npz(bad)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="corrupt.npz"):
        metrics_from_npz(corrupt)


def test_nearest_human_distance_ignores_absent_humans_and_is_inf_with_nobody():
    robot = poses([(0.0, 0.0), (1.0, 0.0)])
    humans = np.array([[[3.0, 4.0], [np.nan, np.nan]], [[1.0, 2.0], [1.5, np.nan]]])
    assert nearest_human_distance(robot, humans).tolist() == [5.0, 2.0]
    assert nearest_human_distance(robot, no_humans(2)).tolist() == [math.inf, math.inf]


def tied_scores(n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Scores rounded to 0.1 (many ties within and across the classes) and labels, ~30% positive."""
    rng = np.random.default_rng(seed)
    return np.round(rng.normal(size=n), 1), rng.random(n) < 0.3


def test_auroc_with_ties_is_the_pairwise_probability_exactly():
    s, y = tied_scores()
    pos, neg = s[y][:, None], s[~y][None, :]
    wins, ties = int((pos > neg).sum()), int((pos == neg).sum())
    assert ties > 0
    assert auroc(s, y) == (wins + 0.5 * ties) / (y.sum() * (~y).sum())
    assert auroc(s, np.zeros(len(s), bool)) is None and auroc(s, np.ones(len(s), bool)) is None


def test_auroc_interval_resamples_whole_groups_reproducibly():
    s, y = tied_scores()
    groups = np.arange(len(s)) // 10
    point, ci = auroc_interval(s, y, groups, n_boot=200, seed=3)
    assert point == auroc(s, y) and ci[0] <= point <= ci[1]
    assert auroc_interval(s, y, groups, n_boot=200, seed=3) == (point, ci)
    assert auroc_interval(s, y, groups, n_boot=0) == (point, None)
    # one group only: every resample is the whole set, so the interval is the point
    assert auroc_interval(s, y, np.zeros(len(s)), n_boot=20)[1] == pytest.approx([point, point])
