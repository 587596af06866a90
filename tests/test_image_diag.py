"""Image-goal diagnostics: closest approach / SR at wider radii / route progress recomputed from a hand-made
npz log, the goal-cost landscape on a test-profile scene, and the candidate-ranking summary."""
import math

import numpy as np
import pytest
import torch

from socialwm import io
from socialwm.eval import diagnostics, landscape
from socialwm.eval.config import EvalConfig
from socialwm.metrics import aggregate_approach, approach_from_npz, goal_approach, node_progress, progress_curve


def _log(tmp_path, robot, humans=None, name="ep.npz", **extra):
    robot = np.asarray(robot, np.float64)
    n = len(robot)
    humans = np.zeros((n, 0, 2)) if humans is None else np.asarray(humans, np.float64)
    path = tmp_path / name
    io.savez(path, robot=robot, humans=humans, actions=np.zeros((n - 1, 3)), goal=np.array([4.0, 0.0]),
             geodesic_length_m=np.array(4.0), scene=np.array("home-test-0000"), **extra)
    return path


# route along +x from (0, 0) to (4, 0): nodes at x = 0, 1, 2, 3, 4
ROUTE = np.array([[0.0, 0.0], [4.0, 0.0]])
XS = [0.0, 0.5, 1.0, 1.6, 2.1, 3.2, 3.3, 2.9]       # closest approach 0.7 m at x = 3.3


def test_closest_approach_and_wider_radii_from_a_hand_made_log(tmp_path):
    robot = [[x, 0.0, 0.0] for x in XS]
    sub = np.array([1, 1, 2, 3, 3, 4, 4], np.int32)       # the logged subgoal of steps 0..6
    row = approach_from_npz(_log(tmp_path, robot, route=ROUTE, subgoal_index=sub), spacing_m=1.0, max_steps=100)
    assert row["success"] is False and row["timeout"] is True and row["steps"] == 7
    assert row["closest_goal_m"] == pytest.approx(0.7)
    assert row["SR@0.5"] is False and row["SR@1.0"] is True
    # current node per frame: nearest of current .. current + 2 (x = 0, .5, 1, 1.6, 2.1, 3.2, 3.3, 2.9)
    np.testing.assert_allclose(row["progress"], np.array([0, 0, 1, 2, 2, 3, 3, 3]) / 4)
    assert row["n_nodes"] == 5 and row["subgoal_index_mismatch"] == 0
    # a logged subgoal that disagrees with the replayed memory is counted
    bad = sub.copy()
    bad[0] = 3
    row = approach_from_npz(_log(tmp_path, robot, route=ROUTE, subgoal_index=bad, name="b.npz"), spacing_m=1.0)
    assert row["subgoal_index_mismatch"] == 1


def test_frames_after_the_episode_end_are_ignored(tmp_path):
    robot = [[x, 0.0, 0.0] for x in XS]
    humans = np.full((len(XS), 1, 2), 50.0)
    humans[3, 0] = [1.6, 0.1]                               # collision at frame 3 ends the episode
    row = approach_from_npz(_log(tmp_path, robot, humans=humans), max_steps=100)
    assert row["collision"] and row["steps"] == 3
    assert row["closest_goal_m"] == pytest.approx(2.4) and not row["SR@1.0"]
    # the max_steps horizon cuts it as well
    assert goal_approach(np.asarray(robot), np.array([4.0, 0.0]), 2)["closest_goal_m"] == pytest.approx(3.0)
    # reaching the success radius ends the episode: SR and every wider radius
    robot[4] = [3.9, 0.0, 0.0]
    row = approach_from_npz(_log(tmp_path, robot, name="s.npz"), radii_m=(0.5, 2.0))
    assert row["success"] and row["steps"] == 4 and row["SR@0.5"] and row["SR@2.0"]
    assert row["closest_goal_m"] == pytest.approx(0.1)


def test_aggregate_uses_the_shared_bootstrap():
    rows = [{"success": s, "SR@0.5": a, "SR@1.0": b, "closest_goal_m": d}
            for s, a, b, d in [(1, 1, 1, 0.1), (0, 1, 1, 0.4), (0, 0, 1, 0.8), (0, 0, 0, 3.0)]]
    agg = aggregate_approach(rows, (0.5, 1.0), n_boot=200, seed=0)
    assert (agg["SR"], agg["SR@0.5"], agg["SR@1.0"]) == (0.25, 0.5, 0.75)
    assert agg["closest_goal_m"] == pytest.approx(0.6) and agg["episodes"] == 4
    for key in ("SR", "SR@0.5", "SR@1.0", "closest_goal_m"):
        lo, hi = agg["ci95"][key]
        assert lo <= agg[key] <= hi and lo < hi
    from socialwm.metrics import aggregate
    base = aggregate([{"success": r["success"], "spl": 0.0, "psc": 1.0, "collision": False, "timeout": not r["success"],
                       "min_human_dist_m": 1.0, "path_length_m": 1.0, "wall_contact_steps": 0} for r in rows],
                     n_boot=200, seed=0)
    assert agg["ci95"]["SR"] == base["ci95"]["SR"]            # the same resampling as metrics.json


def test_progress_curve_holds_the_last_value():
    curve = progress_curve([np.array([0.0, 0.5]), np.array([0.0, 0.25, 0.5])], [True, False], 3)
    np.testing.assert_allclose(curve, [0.0, 0.375, 0.75, 0.75])
    prog = node_progress(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 0.0]]), 1.0, 0)
    assert prog["n_nodes"] == 1 and prog["share"].tolist() == [1.0]


def test_grid_poses_leave_out_the_node_view_and_walls():
    node = np.array([1.0, 2.0, 0.3])
    poses = landscape.grid_poses(node, 0.5, 0.25, (-45.0, 0.0, 45.0))
    # 13 positions within 0.5 m on a 0.25 m grid, x 3 yaws, less the node's own view
    assert len(poses) == 13 * 3 - 1
    at_node = np.hypot(poses[:, 0] - 1.0, poses[:, 1] - 2.0) < 1e-9
    assert sorted(np.round(np.degrees(poses[at_node, 2] - 0.3)).tolist()) == [-45.0, 45.0]
    half = landscape.grid_poses(node, 0.5, 0.25, (0.0,), free=lambda xy: xy[:, 0] >= 1.0, include_node=True)
    assert len(half) == 9 and np.all(half[:, 0] >= 1.0 - 1e-9)


def test_costs_match_the_planner_and_are_zero_at_the_goal():
    from socialwm.planner.select import image_cost

    g = torch.randn(4, 8)
    z = torch.stack([g, g + 0.1 * torch.randn(4, 8), torch.randn(4, 8)])
    c = landscape.costs(z, g)
    np.testing.assert_allclose(c["cosine_flat"], image_cost(z[:, None], g).numpy(), rtol=1e-6)
    assert c["cosine_flat"][0] == pytest.approx(-1.0) and c["cosine_token"][0] == pytest.approx(-1.0)
    assert c["mse"][0] == 0.0
    for v in c.values():
        assert np.argmin(v) == 0 and np.argmax(v) == 2
    with pytest.raises(ValueError, match="unknown cost"):
        landscape.costs(z, g, ["l1"])
    with pytest.raises(ValueError, match="diag_costs"):
        EvalConfig(diag_costs=("l1",))


def test_summary_reports_where_the_minimum_is():
    poses = np.array([[0.3, 0.0, 0.0], [0.0, 0.1, 0.2], [1.2, 0.0, 0.0], [0.0, 1.5, 0.0], [0.7, 0.0, 0.0]])
    s = landscape.summarize(np.array([0.5, 0.1, 0.9, 1.0, 0.6]), poses, np.zeros(3))
    assert s["err_at_min_m"] == pytest.approx(0.1) and s["argmin_near"]
    assert s["yaw_err_deg"] == pytest.approx(math.degrees(0.2))
    assert s["spearman"]["1-2"] is None and s["spearman"]["0-0.5"] is None     # fewer than 3 views
    agg = landscape.aggregate([s, dict(s, err_at_min_m=0.5, argmin_near=False)], n_boot=50)
    assert agg["err_at_min_m"] == pytest.approx(0.3) and agg["argmin_near"] == 0.5


@pytest.fixture(scope="module")
def encoder():
    from socialwm.encoders.config import EncoderConfig
    from socialwm.encoders.registry import make_encoder

    enc = make_encoder(EncoderConfig(name="efficientnet_lite0", tokens=4, image_size=64, device="cpu"))
    return lambda images: enc(enc.preprocess(np.asarray(images)))


def test_a_view_at_the_node_ranks_first_and_another_room_ranks_low(encoder):
    """Test-profile scene: the node's own view, views around it, and a view from the far end of the map."""
    from socialwm.eval.topomap import TopologicalMemory, render_node_images
    from socialwm.sim.config import CameraConfig, HumanConfig, SimConfig
    from socialwm.sim.env import SocialNavEnv
    from socialwm.sim.geodesic import get_grid

    cam = CameraConfig(width=48, height=48)
    cfg = SimConfig(split="test", n_scenes=2, camera=cam, humans=HumanConfig(min_count=0, max_count=0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=True)
    _, info = env.reset(seed=0, options={"scene_index": 0})
    scene = env.scene
    memory = TopologicalMemory.from_route(info["route"], 1.0)
    node = memory.node_poses[1]
    z_goal = landscape.encode(render_node_images(memory, scene, cam, scene.family)[1:2], encoder)[0]
    grid = get_grid(scene, cfg.robot.radius_m, cfg.grid_res_m)
    near = landscape.grid_poses(node, 0.6, 0.2, (0.0,), lambda xy: grid.is_free(xy, component=True),
                                include_node=True)
    far_xy = grid.node_xy[np.argmax(np.hypot(*(grid.node_xy - node[:2]).T))]
    assert np.hypot(*(far_xy - node[:2])) > 4.0
    poses = np.vstack([near, [[far_xy[0], far_xy[1], node[2]]]])
    z = landscape.encode(landscape.render_views(poses, scene, cam, scene.family), encoder, batch_size=5)
    at_node = int(np.flatnonzero(np.hypot(poses[:, 0] - node[0], poses[:, 1] - node[1]) < 1e-9)[0])
    for name, c in landscape.costs(z, z_goal).items():
        rank = np.argsort(np.argsort(c, kind="stable"), kind="stable")
        assert rank[at_node] == 0, name
        assert rank[-1] >= len(c) // 2, (name, rank[-1], len(c))
    env.close()


def test_ranking_summary_counts_top1_agreement():
    states = [
        {"imagined": [0.1, 0.5, 0.9], "rendered": [0.2, 0.1, 0.9], "oracle_progress_m": [0.3, 0.1, -0.2]},
        {"imagined": [0.9, 0.5, 0.1], "rendered": [0.8, 0.4, 0.2], "oracle_progress_m": [0.0, 0.1, 0.4]},
    ]
    out = diagnostics.ranking_summary(states, 3, n_boot=100)
    assert out["chance"] == pytest.approx(1 / 3) and out["states"] == 2
    assert out["imagined_vs_oracle"]["top1"] == 1.0 and out["imagined_vs_oracle"]["ci95"] == [1.0, 1.0]
    assert out["imagined_vs_rendered"]["top1"] == 0.5 and out["rendered_vs_oracle"]["top1"] == 0.5
    assert out["imagined_vs_oracle"]["spearman"] == pytest.approx(1.0)


def test_sample_states_draws_distinct_logged_steps(tmp_path):
    paths = [_log(tmp_path, [[x, 0.0, 0.0] for x in XS[:n]], name=f"e{n}.npz") for n in (3, 5)]
    picked = diagnostics.sample_states(paths, 5, seed=0)
    flat = [(p, t) for p, ts in picked.items() for t in ts]
    assert len(flat) == len(set(flat)) == 5
    assert all(0 <= t < (2 if p == paths[0] else 4) for p, t in flat)
    assert sum(len(v) for v in diagnostics.sample_states(paths, 100, seed=0).values()) == 6


def test_the_report_section_goes_before_the_paper_differences_once(tmp_path):
    from socialwm.report import image_diag

    rows = [{"success": s, "SR@0.5": a, "SR@1.0": b, "closest_goal_m": d, "progress": np.array([0.0, p])}
            for s, a, b, d, p in [(1, 1, 1, 0.1, 1.0), (0, 0, 1, 0.8, 0.5)]]
    agg = aggregate_approach(rows, (0.5, 1.0), n_boot=50)
    agg.update(progress_curve=[0.0, 0.75], final_progress=0.75)
    rank = dict(diagnostics.ranking_summary([{"imagined": [0.1, 0.2], "rendered": [0.2, 0.1],
                                              "oracle_progress_m": [0.1, 0.0]}], 2, n_boot=10),
                replay_max_deviation_m=0.0)
    diag = {"success_radius_m": 0.2, "radii_m": [0.5, 1.0], "approach": {"image_subgoal": {"social_wm": agg}},
            "ranking": {"image_subgoal": rank}}
    report = tmp_path / "eval_image_subgoal.md"
    report.write_text("# t\n\ntable\n\n" + image_diag.MARKER + "\n\n- a\n")
    for _ in range(2):
        image_diag.write_sections(diag, tmp_path, ["image_subgoal"], dpi=30)
    text = report.read_text()
    assert text.count(image_diag.TITLE) == 1 and text.index(image_diag.TITLE) < text.index(image_diag.MARKER)
    assert "| Social-WM | 2 | 50.0 [" in text and "0.45 [" in text                # SR@0.2, median closest approach
    assert "imagined (world model) vs oracle (geodesic) | 100.0 [100.0, 100.0] | 50.0 |" in text
    assert (tmp_path / "figures" / "eval_image_subgoal_progress.png").is_file()


def test_route_states_keep_histories_on_one_straight_segment():
    from socialwm.eval import route_chunks

    route = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])          # a corner at arc 3 m
    arcs = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    states = route_chunks.route_states(route, arcs, ahead_m=1.0, history=4, step_m=0.2)
    # node 1: the history would start before the route; node 5 (arc 5): now at 4.0, oldest at 3.4, on the 2nd leg
    assert [k for k, _ in states] == [2, 3, 5, 6]
    k, poses = states[1]                                            # node 3 at arc 3: now at 2.0 on the first leg
    assert poses.shape == (4, 3) and poses[-1] == pytest.approx([2.0, 0.0, 0.0])
    assert np.diff(poses[:, 0]) == pytest.approx([0.2] * 3)
    _, poses = states[2]
    assert poses[-1] == pytest.approx([3.0, 1.0, math.pi / 2]) and poses[0] == pytest.approx([3.0, 0.4, math.pi / 2])
    assert route_chunks.route_states(route, arcs, 1.0, 8, 0.2)[0][0] == 3   # a longer history drops node 2


def test_route_chunk_summary_counts_best_chunks_and_agreement():
    from socialwm.eval import route_chunks

    names = ["stand", "forward", "turn_left"]
    truth = np.array([[0.5, 0.1, 0.9], [0.6, 0.2, 0.4], [0.9, 0.0, 0.3], [0.4, 0.2, 0.8]])
    imagined = {"social_wm": np.array([[0.2, 0.3, 0.1]] * 4), "latent_wm": truth + 0.05}
    out = route_chunks.summarize(names, {m: truth for m in imagined}, imagined, n_boot=100)
    assert out["states"] == 4 and out["chance"] == pytest.approx(1 / 3)
    assert out["models"]["social_wm"]["top1_vs_true"] == 0.0
    assert out["models"]["social_wm"]["imagined"]["best_share"] == {"stand": 0.0, "forward": 0.0, "turn_left": 1.0}
    assert out["models"]["latent_wm"]["top1_vs_true"] == 1.0 and out["models"]["latent_wm"]["ci95"] == [1.0, 1.0]
    assert out["models"]["latent_wm"]["true"]["best_share"]["forward"] == 1.0
    assert out["models"]["latent_wm"]["true"]["mean_cost"]["stand"] == pytest.approx(0.6)


def test_true_views_rank_forward_first_on_a_straight_route(encoder):
    """Test-profile scene, no world model: on the route 1 m before a node, facing it, the rendered views
    after a forward chunk match the node image better than standing or turning away."""
    from socialwm.eval import route_chunks
    from socialwm.eval.topomap import TopologicalMemory, render_node_images
    from socialwm.kinematics import integrate_chunk
    from socialwm.planner.select import image_cost
    from socialwm.sim.config import CameraConfig, HumanConfig, SimConfig
    from socialwm.sim.env import SocialNavEnv

    cam = CameraConfig(width=48, height=48)
    cfg = SimConfig(split="test", n_scenes=2, camera=cam, humans=HumanConfig(min_count=0, max_count=0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=True)
    kinds = route_chunks.chunks(cfg.robot, 4)
    names = list(kinds)
    wins = []
    for seed in range(4):
        _, info = env.reset(seed=seed, options={"scene_index": seed % 2})
        memory = TopologicalMemory.from_route(info["route"], 1.0)
        z_nodes = landscape.encode(render_node_images(memory, env.scene, cam, env.scene.family), encoder)
        for node, poses in route_chunks.route_states(info["route"], memory.arc_m, 1.0, 3, 0.2):
            ends = integrate_chunk(torch.tensor(np.stack([kinds[n] for n in names])), torch.as_tensor(poses[-1]))
            views = landscape.render_views(ends[:, 1:].reshape(-1, 3).numpy(), env.scene, cam, env.scene.family)
            z = landscape.encode(views, encoder).view(len(names), 4, *z_nodes.shape[1:])
            cost = image_cost(z, z_nodes[node]).numpy()
            wins.append(cost[names.index("forward")] < min(cost[names.index(n)] for n in
                                                            ("stand", "back", "turn_left", "turn_right")))
    env.close()
    assert len(wins) >= 5 and np.mean(wins) >= 0.8, wins
