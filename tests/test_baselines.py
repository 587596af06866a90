"""The rule-based baselines' claims: A* and ORCA reach the goal in an empty scene, ORCA with
privileged human state keeps its distance to oncoming people where A* walks into them, and both
only ever command actions within the robot's bounds."""
import numpy as np
import pytest

from socialwm.baselines.astar import AStarPolicy
from socialwm.baselines.orca import ORCAPolicy
from socialwm.calibration import rollout
from socialwm.sim.config import HumanConfig, SimConfig
from socialwm.sim.env import SocialNavEnv


def _policies(cfg):
    return {"astar": AStarPolicy(cfg.robot), "orca": ORCAPolicy(cfg.robot, cfg.humans)}


def _run(env, policy, seed, scene_index):
    policy.reset(None)
    return rollout(env, lambda info: policy.act(None, info), seed, scene_index)


@pytest.mark.parametrize("name", ["astar", "orca"])
def test_reaches_the_goal_without_humans(name):
    cfg = SimConfig(split="test", n_scenes=4, humans=HumanConfig(max_count=0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    policy = _policies(cfg)[name]
    for i in range(4):
        m = _run(env, policy, seed=i, scene_index=i)
        assert m["success"], (name, i, m)
        assert m["spl"] > 0.8


def test_orca_keeps_more_distance_to_oncoming_humans_than_astar():
    cfg = SimConfig(split="test", n_scenes=4,
                    humans=HumanConfig(min_count=2, max_count=2, oncoming_prob=1.0, crossing_prob=0.0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    results = {name: [_run(env, p, seed=i, scene_index=i % 4) for i in range(8)]
               for name, p in _policies(cfg).items()}
    min_dist = {name: np.array([m["min_human_dist_m"] for m in rows]) for name, rows in results.items()}
    collisions = {name: sum(m["collision"] for m in rows) for name, rows in results.items()}
    assert collisions["astar"] >= 2                       # the episodes do contest the route
    assert collisions["orca"] < collisions["astar"]
    assert np.median(min_dist["orca"]) > np.median(min_dist["astar"]) + 0.05
    assert sum(m["success"] for m in results["orca"]) >= 6


def test_actions_stay_within_bounds():
    cfg = SimConfig(split="test", n_scenes=2, humans=HumanConfig(min_count=4))
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    lo, hi = env.action_space.low, env.action_space.high
    for name, policy in _policies(cfg).items():
        for seed in range(2):
            _, info = env.reset(seed=seed, options={"scene_index": seed})
            policy.reset(None)
            for _ in range(60):
                a = policy.act(None, info)
                assert a.shape == (3,) and a.dtype == np.float32
                assert np.all(a >= lo - 1e-6) and np.all(a <= hi + 1e-6), (name, a)
                _, _, terminated, truncated, info = env.step(a)
                if terminated or truncated:
                    break


def test_orca_replays_identically():
    """Same episode, same actions: the policy holds no state across episodes."""
    cfg = SimConfig(split="test", n_scenes=2, humans=HumanConfig(min_count=3))
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    policy = ORCAPolicy(cfg.robot, cfg.humans)
    traces = []
    for _ in range(2):
        _, info = env.reset(seed=5, options={"scene_index": 1})
        policy.reset(None)
        actions = []
        for _ in range(40):
            actions.append(policy.act(None, info))
            _, _, terminated, truncated, info = env.step(actions[-1])
            if terminated or truncated:
                break
        traces.append(np.array(actions))
    np.testing.assert_array_equal(traces[0], traces[1])


def test_policy_protocol_attributes():
    cfg = SimConfig()
    for name, policy in _policies(cfg).items():
        assert policy.name == name and policy.needs_rgb is False
