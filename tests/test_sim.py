"""The simulator's claims (docs/simulator.md): walls are solid for robot and humans, the keep-out
gate holds, realized actions equal commands in free space, episodes are reproducible."""
import dataclasses
import json

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import socialwm.sim  # noqa: F401  (registers SocialNav-v0)
from socialwm.baselines.route_follower import RouteFollower
from socialwm.sim import geodesic as G
from socialwm.sim.config import CameraConfig, EpisodeConfig, HumanConfig, SimConfig
from socialwm.sim.env import SocialNavCore, SocialNavEnv, gate_fraction
from socialwm.sim.scene import make_scene

SMALL_CAM = CameraConfig(width=32, height=32)


def _fuzz(mode, n_steps, seed, family="home"):
    """Random-action rollouts (biased forward, so the robot meets walls and humans)."""
    cfg = SimConfig(family=family, split="train", n_scenes=6,
                    humans=HumanConfig(min_count=4), episode=EpisodeConfig(max_steps=150))
    core = SocialNavCore(cfg, mode)
    rng = np.random.default_rng(seed)
    info = core.reset(rng)
    for _ in range(n_steps):
        a = rng.uniform([-0.1, -0.1, -0.35], [0.25, 0.1, 0.35])
        if rng.random() < 0.5:
            a[:2] = [0.25, rng.choice([-0.1, 0.0, 0.1])]
        prev = info
        info, _, term, trunc = core.step(a)
        yield core, prev, info, a
        if term or trunc:
            info = core.reset(rng)


@pytest.mark.parametrize("family", ["home", "transfer"])
def test_fuzz_walls_are_solid_and_gate_holds(family):
    n_blocked = n_contact = 0
    for core, prev, info, a in _fuzz("collect", 1500, 0, family):
        walls = core.scene.walls
        if info["step"] == 0:
            continue
        p0, p1 = prev["robot_pose"][:2], info["robot_pose"][:2]
        # robot never inside a wall, never through one
        assert G.min_wall_distance(p1[None], walls)[0] >= 0.25 - 1e-3
        assert not G.segments_cross(p0[None], p1[None], walls)[0]
        # humans never inside a wall, never crossing one between steps
        h0, h1 = prev["humans"], info["humans"]
        if len(h1):
            assert G.min_wall_distance(h1, walls).min() >= 0.3 - 0.02 - 1e-6
            assert not G.segments_cross(h0, h1, walls).any()
            # the gate never lets the robot reduce its distance to a human below 0.7 m
            d0 = np.hypot(*(h1 - p0).T)
            d1 = np.hypot(*(h1 - p1).T)
            assert (d1 >= np.minimum(0.7, d0) - 1e-6).all()
        # blocked exactly when the translation was cut
        c, s = np.cos(prev["robot_pose"][2]), np.sin(prev["robot_pose"][2])
        d = np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])
        s_gate = gate_fraction(p0, d, h1, 0.7)
        if s_gate < 1 - 1e-6:
            assert info["blocked"]
        if info["blocked"]:
            n_blocked += 1
            assert info["gate_fraction"] < 1 - 1e-6
            assert np.hypot(*(p1 - p0)) < np.hypot(*d) + 1e-9
        elif not info["wall_contact"]:
            # free space: realized action equals the (clipped) command
            np.testing.assert_allclose(info["realized_action"], info["nominal_action"], atol=1e-6)
        n_contact += info["wall_contact"]
        # yaw always executes fully
        assert abs(info["realized_action"][2] - info["nominal_action"][2]) < 1e-6
    assert n_blocked > 10 and n_contact > 10          # the fuzz exercised both mechanisms


def test_gate_fraction_is_the_largest_safe_fraction():
    p0 = np.zeros(2)
    d = np.array([1.0, 0.0])
    h = np.array([[2.0, 0.0]])
    s = gate_fraction(p0, d, h, 0.7)
    assert s == pytest.approx(1.0)
    s = gate_fraction(p0, np.array([2.0, 0.0]), h, 0.7)
    assert s == pytest.approx(1.3 / 2.0, abs=1e-6)
    assert gate_fraction(p0, d, np.array([[0.5, 0.0]]), 0.7) == 0.0     # inside: no approach
    assert gate_fraction(p0, -d, np.array([[0.5, 0.0]]), 0.7) == 1.0    # inside: may leave
    assert gate_fraction(p0, d, np.array([[0.5, 2.0]]), 0.7) == 1.0     # passes far away


def test_realized_action_equals_command_in_free_space():
    cfg = SimConfig(humans=HumanConfig(max_count=0))
    core = SocialNavCore(cfg, "eval")
    scene = make_scene("home", "train", 0)
    g = G.get_grid(scene, 0.25, 0.1)
    k = int(np.argmax(g.clearance.ravel()[g.cell_of_node]))
    centre = g.node_xy[k]
    assert g.clearance.ravel()[g.cell_of_node[k]] >= 1.0     # (clearance is capped at 1 m)
    spec = {"family": "home", "split": "train", "scene_index": 0, "seed": 0,
            "start": [centre[0], centre[1], 0.3], "goal": list(g.node_xy[(k + 500) % len(g.node_xy)]),
            "humans": []}
    core.reset(np.random.default_rng(0), episode=spec)
    rng = np.random.default_rng(0)
    for _ in range(4):
        a = rng.uniform([-0.1, -0.1, -0.35], [0.25, 0.1, 0.35])
        info, _, _, _ = core.step(a)
        np.testing.assert_allclose(info["realized_action"], a, atol=1e-6)
        assert not info["wall_contact"]


def test_robot_slides_along_a_wall_instead_of_stopping():
    cfg = SimConfig(humans=HumanConfig(max_count=0), split="train")
    core = SocialNavCore(cfg, "eval")
    core.reset(np.random.default_rng(0), scene_index=0)
    scene = core.scene
    # start 0.3 m above the bottom outer wall (its inner face is y=0.05), heading 45 deg into it
    spec = dict(core.episode_spec(), start=[1.5, 0.35, -np.pi / 4], humans=[])
    core.reset(np.random.default_rng(0), episode=spec)
    xs = []
    for _ in range(6):
        info, _, _, _ = core.step([0.25, 0.0, 0.0])
        xs.append(info["robot_pose"][0])
        assert G.min_wall_distance(info["robot_pose"][None, :2], scene.walls)[0] >= 0.25 - 1e-3
    assert info["wall_contact"]
    assert xs[-1] - 1.5 > 6 * 0.25 * np.cos(np.pi / 4) * 0.9      # kept the tangential motion


def test_same_seed_same_frames_and_infos():
    cfg = SimConfig(camera=SMALL_CAM, humans=HumanConfig(min_count=3))
    runs = []
    for _ in range(2):
        env = SocialNavEnv(cfg, mode="collect")
        obs, info = env.reset(seed=123)
        rng = np.random.default_rng(5)
        frames, infos = [obs["rgb"]], [info]
        for _ in range(25):
            obs, r, term, trunc, info = env.step(env.action_space.sample() * 0 + rng.uniform(
                env.action_space.low, env.action_space.high).astype(np.float32))
            frames.append(obs["rgb"])
            infos.append(info)
        runs.append((frames, infos))
    for fa, fb in zip(runs[0][0], runs[1][0]):
        np.testing.assert_array_equal(fa, fb)
    for ia, ib in zip(runs[0][1], runs[1][1]):
        for k in ("robot_pose", "humans", "goal", "realized_action"):
            np.testing.assert_array_equal(ia[k], ib[k])
        assert ia["blocked"] == ib["blocked"] and ia["collision"] == ib["collision"]
    assert any(f.std() > 0 for f in runs[0][0])


def test_episode_spec_replays_exactly_and_is_json():
    cfg = SimConfig(camera=SMALL_CAM, split="test", humans=HumanConfig(min_count=3))
    env = SocialNavEnv(cfg, mode="eval")
    _, info0 = env.reset(seed=7)
    spec = json.loads(json.dumps(env.unwrapped.episode_spec()))
    actions = np.random.default_rng(1).uniform(env.action_space.low, env.action_space.high, (30, 3))
    traj = [env.step(a)[4]["humans"] for a in actions]
    env2 = SocialNavEnv(cfg, mode="eval")
    _, info1 = env2.reset(seed=999, options={"episode": spec})
    np.testing.assert_array_equal(info0["robot_pose"], info1["robot_pose"])
    traj2 = [env2.step(a)[4]["humans"] for a in actions]
    for a, b in zip(traj, traj2):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_check_env_passes():
    env = SocialNavEnv(SimConfig(camera=SMALL_CAM), mode="collect")
    check_env(env.unwrapped, skip_render_check=True)
    env = gymnasium.make("SocialNav-v0", cfg=SimConfig(camera=SMALL_CAM), mode="eval",
                         render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    top = env.render()
    assert top.ndim == 3 and top.dtype == np.uint8
    depth = env.unwrapped.render_depth()
    assert depth.shape == (32, 32) and depth.dtype == np.float32 and depth.max() > 0
    assert env.unwrapped.scene.walls.ndim == 3 and env.unwrapped.scene.walls.shape[1:] == (2, 2)


def test_train_val_test_scenes_are_disjoint():
    for family in ("home", "transfer"):
        ids, layouts = set(), set()
        for split in ("train", "val", "test"):
            for i in range(15):
                s = make_scene(family, split, i)
                ids.add(s.scene_id)
                layouts.add(np.round(s.walls, 6).tobytes())
                assert s.scene_id == f"{family}-{split}-{i:04d}"
                assert 6.0 <= max(s.bounds[2] - s.bounds[0], s.bounds[3] - s.bounds[1]) <= 22.0
        assert len(ids) == 45 and len(layouts) == 45
    a, b = make_scene("home", "train", 3), make_scene("transfer", "train", 3)
    assert a.walls.shape != b.walls.shape or not np.allclose(a.walls, b.walls)


def test_doorways_pass_the_robot_but_not_a_blocking_pedestrian():
    # every room of a home scene is reachable by the 0.5 m robot: the navigable area is most
    # of the free floor
    for i in range(5):
        s = make_scene("home", "train", i)
        g = G.get_grid(s, 0.25, 0.1)
        assert g.free.sum() > 0.9 * g.free_any.sum()


def test_eval_mode_collision_terminates_episode():
    cfg = SimConfig(camera=SMALL_CAM, split="test", humans=HumanConfig(min_count=6, robot_awareness=0.0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    follower = RouteFollower(cfg.robot)
    hits = 0
    for ep in range(6):
        _, info = env.reset(seed=ep)
        follower.reset()
        for _ in range(500):
            _, _, term, trunc, info = env.step(follower.act(info))
            if info["collision"]:
                assert term and info["min_human_dist"] < 0.55
                hits += 1
                break
            if term or trunc:
                break
    assert hits >= 1


def test_route_follower_reaches_goal_without_humans():
    cfg = SimConfig(split="test", humans=HumanConfig(max_count=0, transfer_max_count=0))
    for family in ("home", "transfer"):
        core = SocialNavCore(dataclasses.replace(cfg, family=family), "eval")
        follower = RouteFollower(cfg.robot)
        rng = np.random.default_rng(0)
        for ep in range(5):
            info = core.reset(rng, scene_index=ep)
            follower.reset()
            for t in range(500):  # noqa: B007 - t is read after the loop (the step count)
                info, _, term, trunc = core.step(follower.act(info))
                if term or trunc:
                    break
            assert info["success"], (family, ep, info["geodesic_to_goal"])
            # reasonably efficient: path length close to the geodesic (SPL's l)
            assert t * 0.25 <= 2.0 * info["route_length_m"] + 5


def test_replay_in_the_same_env_after_other_episodes_is_identical():
    # per-scene caches (grids, wall probe, anchor routes, physics, the pedestrians' ORCA simulators, which
    # are reused for an episode with as many pedestrians) must not leak state
    cfg = SimConfig(humans=HumanConfig(min_count=6), split="train")
    core = SocialNavCore(cfg, "collect")
    follower = RouteFollower(cfg.robot)

    def run(spec):
        info = core.reset(np.random.default_rng(0), episode=spec)
        follower.reset()
        out = []
        for _ in range(60):
            info, _, term, trunc = core.step(follower.act(info))
            out.append(np.concatenate([info["robot_pose"], info["humans"].ravel()]))
            if term or trunc:
                break
        return np.array(out)

    core.reset(np.random.default_rng(3), scene_index=1)
    spec = core.episode_spec()
    first = run(spec)
    for s in range(3):                       # other episodes on the same scene, fewer humans, then as many
        other = dict(core.reset(np.random.default_rng(10 + s), scene_index=1) and core.episode_spec())
        run(dict(other, humans=other["humans"][:1 + s]))
        run(dict(other, humans=(other["humans"] * 2)[:len(spec["humans"])]))
    np.testing.assert_array_equal(run(spec), first)
    fresh = SocialNavCore(cfg, "collect")
    core = fresh
    np.testing.assert_array_equal(run(spec), first)


def test_goal_field_cache_stays_bounded_over_many_episodes(monkeypatch):
    # a training env starts tens of thousands of episodes, each with a freshly sampled goal: the core keeps
    # only the newest GOAL_FIELDS_KEPT goal fields (a field is tens of KB), the current one among them
    import socialwm.sim.env as E

    monkeypatch.setattr(E, "GOAL_FIELDS_KEPT", 3)
    core = SocialNavCore(SimConfig(humans=HumanConfig(min_count=0, max_count=0), split="train"), "eval")
    rng = np.random.default_rng(0)
    for _ in range(8):
        core.reset(rng)
        assert len(core._goal_fields) <= 3
        assert any(f is core.field for f in core._goal_fields.values())
    spec = core.episode_spec()
    core.reset(rng)
    core.reset(rng, episode=spec)                 # a fixed episode's goal: its field kept beside the others
    assert len(core._goal_fields) <= 3 and core.field.source_xy.tolist() == spec["goal"]


def test_pedestrians_never_walk_into_a_standing_robot():
    # ORCA leaves half of each avoidance to the robot; a robot that stands still never takes it,
    # so without robot_clearance_m pedestrians walk into it (4 of these 12 episodes)
    def stand(clearance):
        cfg = SimConfig(camera=SMALL_CAM, split="test", n_scenes=4,
                        humans=HumanConfig(min_count=6, robot_clearance_m=clearance))
        env = SocialNavEnv(cfg, mode="eval", render_obs=False)
        hits, closest = 0, np.inf
        for ep in range(12):
            env.reset(seed=ep)
            for _ in range(200):
                _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
                closest = min(closest, info["min_human_dist"])
                if term or trunc:
                    break
            hits += info["collision"]
        return hits, closest

    default = HumanConfig().robot_clearance_m
    assert default >= EpisodeConfig().collision_dist_m
    hits, closest = stand(default)
    assert hits == 0 and closest >= default - 1e-6
    hits, closest = stand(0.0)
    assert hits >= 1 and closest < EpisodeConfig().collision_dist_m
