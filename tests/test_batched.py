"""Episodes stepped in lockstep (eval.batch_episodes, socialwm.eval.runner): the logs of a batched run
equal the one-at-a-time ones bit for bit where the maths is exact (A*, ORCA), Social-WM's are
reproducible and equal up to the float rounding of batched matmuls, and an episode that ends early
leaves the others' logs alone. On the test profile's chain artifacts."""
import copy
import logging
from pathlib import Path

import numpy as np
import pytest

from socialwm.config import load_params
from socialwm.eval.episodes import eval_sim_config
from socialwm.eval.experiment import EvalSetup, episodes_for, method_specs
from socialwm.eval.runner import MethodSpec, evaluate

PARAMS = load_params("params.yaml", "test")
SIM = eval_sim_config(PARAMS["sim"], "home")
EXACT_KEYS_SKIP = ("latency_ms", "run_hash")       # timing, and the run's identity


@pytest.fixture(scope="module")
def setup(chain):
    tmp, _, _ = chain
    return EvalSetup.from_params(PARAMS, Path(tmp) / "artifacts" / "test", Path(tmp) / "reports" / "test",
                                 logging.getLogger("test_batched"))


@pytest.fixture(scope="module")
def episodes(setup):
    """The fixed home test episodes, with episode 1's goal moved onto its start: it ends after one step."""
    eps = copy.deepcopy(episodes_for(setup, "home")[:3])
    eps[1]["goal"] = list(eps[1]["start"][:2])
    return eps


def play(spec, episodes, out, goal="final_position", batch=1, workers=1) -> dict:
    evaluate(spec, SIM, episodes, goal, out, PARAMS["eval"].subgoal_spacing_m, workers, 1, False,
             batch_episodes=batch)
    return {e["episode_id"]: dict(np.load(Path(out) / "episodes" / f"{e['episode_id']}.npz")) for e in episodes}


def assert_same_logs(a: dict, b: dict, atol: float = 0.0):
    for eid in a:
        assert set(a[eid]) == set(b[eid]), eid
        for key, x in a[eid].items():
            if key in EXACT_KEYS_SKIP:
                continue
            y = b[eid][key]
            assert x.shape == y.shape, (eid, key)
            if atol and np.issubdtype(x.dtype, np.floating):
                np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=f"{eid}/{key}")
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"{eid}/{key}")


@pytest.mark.parametrize("method", ["astar", "orca"])
def test_a_batched_run_of_the_baselines_equals_the_one_at_a_time_run(method, episodes, tmp_path):
    one = play(MethodSpec(method), episodes, tmp_path / "b1")
    assert len(one[episodes[1]["episode_id"]]["actions"]) == 1 < len(one[episodes[0]["episode_id"]]["actions"])
    assert_same_logs(one, play(MethodSpec(method), episodes, tmp_path / "b3", batch=3))
    assert_same_logs(one, play(MethodSpec(method), episodes, tmp_path / "b2", batch=2))    # refilled slots
    assert_same_logs(one, play(MethodSpec(method), episodes, tmp_path / "pool", batch=2, workers=2))


def test_social_wm_batched_is_reproducible_and_independent_of_its_batch(setup, episodes, tmp_path):
    import json

    tau = json.loads((setup.artifacts / "eval" / "planner_calibration.json").read_text())["tau"]
    spec = method_specs(setup, ["social_wm"], tau)[0]
    goal = "image_subgoal"                       # goal images, subgoal tracking: every per-episode state
    batched = play(spec, episodes, tmp_path / "b3", goal, batch=3)
    assert_same_logs(batched, play(spec, episodes, tmp_path / "b3_again", goal, batch=3))       # reproducible
    one = play(spec, episodes, tmp_path / "b1", goal)
    assert_same_logs(one, batched, atol=1e-5)            # the same episodes, up to batched-matmul rounding
    # episode 1 ends after one step; episodes 0 and 2 go on as if it had never been there
    assert len(batched[episodes[1]["episode_id"]]["actions"]) == 1
    pair = play(spec, [episodes[0], episodes[2]], tmp_path / "b2", goal, batch=2)
    assert_same_logs(pair, {k: batched[k] for k in pair}, atol=1e-5)
