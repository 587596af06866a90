"""make bench's planner rows: the CVAE on the params' rollout runtime, and beside it on the other one."""
import dataclasses
import importlib.util

import pytest

from socialwm.bench import planner_section, planner_variants
from socialwm.config import load_params


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml", "test")


def _with_runtime(params, runtime):
    return dict(params, planner=dataclasses.replace(params["planner"], rollout_runtime=runtime))


@pytest.mark.skipif(importlib.util.find_spec("openvino") is None, reason="openvino not installed")
def test_planner_variants_time_the_cvae_on_both_rollout_runtimes(params, tmp_path):
    on_torch = planner_variants(_with_runtime(params, "torch"), tmp_path)
    assert list(on_torch)[:2] == ["CVAE", "CVAE, rollout on OpenVINO"]
    assert on_torch["CVAE, rollout on OpenVINO"]["planner"] == {"rollout_runtime": "openvino"}
    on_ov = planner_variants(_with_runtime(params, "openvino"), tmp_path)
    assert list(on_ov)[:2] == ["CVAE", "CVAE, rollout on torch eager"]
    assert on_ov["CVAE, rollout on torch eager"]["planner"] == {"rollout_runtime": "torch"}
    assert "MPC" in on_ov and "Diffusion Policy" not in on_ov          # no stage 08 model under tmp_path


def test_planner_section_names_the_rows_rollout_runtime():
    row = dict(planner="CVAE", threads=1, median_ms=10.0, p95_ms=12.0, encode_ms=3.0, runs=1, steps=5,
               candidates=8, horizon=4)
    bench = {"rows": [row], "goal_ms": 51, "paper_ms": {"CVAE": 51}, "paper_device": "A5000"}
    text = "\n".join(planner_section(dict(bench, rollout_runtime="openvino")))
    assert "rollout runs on OpenVINO" in text and "| CVAE | 1 | 10.0 | 12.0 | 3.0 | 51 |" in text
    assert "rollout runs on torch eager" in "\n".join(planner_section(bench))      # older bench.json: torch


def _rl_env(**extra):
    r = dict(size=128, rays=64, runs=1, humans=6, steps=100, lockstep=16)
    for stream in ("pursuit", "random"):
        for env in ("rgb", "ppo_pointnav", "falcon", "ppo_pointnav_lockstep", "falcon_lockstep"):
            r[f"{stream}_{env}_steps_per_s"] = 1000.0 if env == "rgb" else 3100.0
            if env != "rgb":
                r[f"{stream}_ratio_{env}"] = 3.1
    return dict(r, **extra)


def test_rl_env_section_counts_each_envs_episode_starts_and_reads_an_older_bench_json():
    from socialwm.bench import rl_env_section

    text = "\n".join(rl_env_section(_rl_env(pursuit_rgb_starts_per_1k=42.0, random_falcon_lockstep_starts_per_1k=2.5)))
    assert "episode starts / 1,000 steps" in text
    assert "| route pursuit | RGB env 128x128 | 1000.0 | 1.00 | 42.0 |" in text
    assert "Falcon reward + privileged targets | 3100.0 | 3.10 | 2.5 |" in text
    older = "\n".join(rl_env_section(_rl_env()))                       # no counts: a dash
    assert "| uniform random | RGB env 128x128 | 1000.0 | 1.00 | - |" in older


def test_rl_env_runs_take_turns_until_each_has_played_its_steps():
    from socialwm.bench import _take_turns

    class Run:
        def __init__(self, name, steps):
            self.name, self.steps, self.k = name, steps, 0

        @property
        def done(self):
            return self.k >= self.steps

        def advance(self, m):
            if not self.done:
                order.append(self.name)
            self.k = min(self.steps, self.k + m)

    order = []
    runs = [Run("a", 300), Run("b", 100), Run("c", 200)]
    _take_turns(runs, 100)
    assert [r.k for r in runs] == [300, 100, 200]
    assert order == ["a", "b", "c", "c", "a", "a"]           # the first to go rotates (b, then c lead turns 2, 3)


def test_quick_bench_writes_every_section_and_reports_progress(tmp_path, capsys):
    import json

    from socialwm.bench import main

    main(["--profile", "test", "--quick", "--reports", str(tmp_path / "reports"),
          "--artifacts", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert "bench [1/7] simulator" in err and "bench [7/7] closed-loop throughput" in err
    text = (tmp_path / "reports" / "test" / "bench.md").read_text()
    for section in ("## Simulator", "## Learned baselines' training env", "## Frozen encoder per CPU runtime",
                    "## Social-WM planning step", "## Closed-loop throughput"):
        assert section in text
    assert "the envs taking turns of 96 env steps" in text
    rl = json.loads((tmp_path / "reports" / "test" / "bench.json").read_text())["rl_env"]
    assert rl["block"] == 96 and rl["pursuit_ratio_falcon_lockstep"] > 0
