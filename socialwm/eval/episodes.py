"""The fixed set of test episodes every method and goal setting is evaluated on.

Episode i of a family's test split uses seed 10000 * (seed + 1) + i and test scene i mod n_scenes
(the stage-01 difficulty calibration draws the same episodes). The set is written once as JSON
(`episodes_<family>.json`: the env's replayable episode specs) and replayed exactly with
`env.reset(options={"episode": spec})`, so a user's script can rerun any episode.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from socialwm import io
from socialwm.config import to_dict


def episode_seed(seed: int, i: int) -> int:
    return 10_000 * (seed + 1) + i


def eval_sim_config(sim_cfg, family: str):
    """The env config of a family's test split."""
    return dataclasses.replace(sim_cfg, family=family, split="test")


def make_episode_set(sim_cfg, family: str, n: int, seed: int) -> dict:
    """{"family", "split", "seed", "sim_hash", "episodes": [spec + episode_id]} for n test episodes."""
    from socialwm.sim.env import SocialNavEnv

    cfg = eval_sim_config(sim_cfg, family)
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)
    episodes = []
    for i in range(n):
        env.reset(seed=episode_seed(seed, i), options={"scene_index": i % cfg.n_scenes})
        spec = json.loads(json.dumps(env.episode_spec()))
        spec["episode_id"] = f"{family}-test-{i:04d}"
        episodes.append(spec)
    env.close()
    return {"family": family, "split": "test", "seed": seed, "sim_hash": sim_hash(cfg), "episodes": episodes}


def sim_hash(sim_cfg) -> str:
    blob = json.dumps(to_dict(sim_cfg), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _check_specs(path: Path, specs: list, sim_cfg) -> None:
    """ArtifactError naming the file and the field when a stored spec would not replay."""
    from socialwm.sim.env import check_episode_spec

    for i, spec in enumerate(specs):
        try:
            check_episode_spec(spec, sim_cfg)
            if "episode_id" not in spec:
                raise ValueError("episode spec lacks 'episode_id'")
        except ValueError as err:
            raise io.artifact_error(path, f"corrupt episode set (episode {i}: {err})") from None


def load_or_make_episode_set(path, sim_cfg, family: str, n: int, seed: int) -> list[dict]:
    """The episode set at `path` when it was made by the same simulator config, n and seed; else
    (re)made and written atomically."""
    path = Path(path)
    cfg = eval_sim_config(sim_cfg, family)
    if path.exists():
        data = io.read_json(path, "episode set", fields=("family", "seed", "sim_hash", "episodes"))
        try:
            identity = (data["family"], data["seed"], data["sim_hash"], len(data["episodes"]))
            if identity == (family, seed, sim_hash(cfg), n):
                _check_specs(path, data["episodes"], cfg)
                return data["episodes"]
        except TypeError as err:
            raise io.artifact_error(path, f"corrupt episode set ({err})") from None
    data = make_episode_set(sim_cfg, family, n, seed)
    io.write_json(path, data)
    return data["episodes"]
