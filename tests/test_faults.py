"""Fault injection on the `test` profile (docs/reliability.md): every corrupt, truncated, missing or
stale-format artifact gives one `error:` line naming the file and the make target, exit status 2, and a
rerun completes; every stage killed (SIGTERM, then SIGKILL, at seeded random points) completes on rerun
with the outputs of the uninterrupted run and never leaves a partial file under a final name; a second
run on the same profile stops naming the first; the env rejects bad actions and episode specs and keeps
its state. Each case runs on a copy of the session's `chain` tree; the suite counts faults tried and
handled and writes them to <pytest tmp>/faults.json (and one line in the test output).

Slowest cases (on 2 cores shared with other jobs): the kill cases of ablations (~30 s), train_wm and
eval_image (~15-20 s each). The two-at-once check runs inside the ablations kill case.
"""
import copy
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import STAGE_ENV, SUMMARY_LINES, make

from socialwm import pipeline
from socialwm.sim.config import SimConfig
from socialwm.sim.env import SocialNavEnv

ROOT = Path(__file__).resolve().parent.parent
PROFILE = "test"
# what a stage writes (relative to artifacts/<profile>); removed to make it run from scratch
OUTPUTS = {
    "collect": ["collect"],
    "encode_cache": ["encode_cache"],
    "train_wm": ["train_wm"],
    "train_cvae": ["train_cvae"],
    "train_rl": ["train_rl"],
    "eval_position": ["eval_position", "eval/final_position", "eval/position_subgoal", "eval_transfer"],
    "eval_image": ["eval_image", "eval/final_image", "eval/image_subgoal"],
    "ablations": ["ablations"],
    "report": ["report"],
}
# the fastest way to give each stage real work: what to delete from a complete tree (it redoes just that)
REDO = {
    "collect": ["collect/shards/shard_00000.npz", "collect/stats.json"],
    "encode_cache": ["encode_cache/tokens/shard_00000.npy", "encode_cache/tokens/shard_00000.json",
                     "encode_cache/global/shard_00000.npy", "encode_cache/manifest.json"],
    "train_wm": ["train_wm/social_wm", "train_wm/diagnostic.json"],
    "train_cvae": ["train_cvae"],
    "train_rl": ["train_rl"],
    "eval_position": ["eval_position", "eval/final_position/astar", "eval/position_subgoal/orca"],
    "eval_image": ["eval_image", "eval/final_image"],
    "ablations": ["ablations/summary.json", "ablations/goals.json", "ablations/planners.json",
                  "ablations/planners/mpc"],
    "report": ["report"],
}
# run-to-run noise, not outputs: timings and where a run happened
NOISE = ("latency", "seconds", "per_s", "started", "finished", "machine", "git_commit", "stage_commits", "wall",
         "cache_bytes")
NOISE_SUFFIX = ("_s",)


# ---- the ledger of faults tried and handled ------------------------------------------------
@pytest.fixture(scope="session")
def ledger(tmp_path_factory):
    book = []
    yield book
    path = tmp_path_factory.getbasetemp() / "faults.json"
    summary = {"tried": len(book), "handled": sum(f["handled"] for f in book),
               "by_kind": {}, "faults": book}
    for f in book:
        kind = summary["by_kind"].setdefault(f["kind"], {"tried": 0, "handled": 0})
        kind["tried"] += 1
        kind["handled"] += f["handled"]
    path.write_text(json.dumps(summary, indent=2) + "\n")
    line = (f"faults: {summary['handled']}/{summary['tried']} handled ("
            + ", ".join(f"{k} {v['handled']}/{v['tried']}" for k, v in summary["by_kind"].items()) + f"); {path}")
    SUMMARY_LINES.append(line)              # printed in pytest's closing summary (conftest.py)


def record(ledger, kind, name, handled, detail=""):
    ledger.append({"kind": kind, "fault": name, "handled": bool(handled), "detail": detail[-400:]})
    return handled


# ---- helpers ----------------------------------------------------------------------------------
def copy_chain(chain, tmp_path) -> Path:
    src, _, _ = chain
    dst = tmp_path / "run"
    for part in ("artifacts", "reports"):
        shutil.copytree(src / part / PROFILE, dst / part / PROFILE, symlinks=True)
    return dst


def remove(run: Path, rels):
    for rel in rels:
        p = artifacts(run) / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)


def stage_script(name: str) -> Path:
    return next(ROOT.glob(f"stages/*_{name}.py"))


def stage_cmd(name: str, run: Path) -> list[str]:
    return [sys.executable, str(stage_script(name)), "--profile", PROFILE, "--params", str(ROOT / "params.yaml"),
            "--artifacts", str(run / "artifacts"), "--reports", str(run / "reports")]


def run_stage(name: str, run: Path, timeout=600) -> subprocess.CompletedProcess:
    env = dict(STAGE_ENV)
    env.pop("SOCIALWM_DEBUG", None)
    return subprocess.run(stage_cmd(name, run), cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def one_error_line(proc) -> str:
    """The stage's stderr minus its log lines (`[socialwm....]`) and progress bars: must be one `error:` line."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("[socialwm.")
             and "\r" not in ln and "it/s" not in ln and "|" not in ln]
    return lines[0] if len(lines) == 1 and lines[0].startswith("error: ") else ""


def artifacts(run: Path) -> Path:
    return run / "artifacts" / PROFILE


def strip_noise(obj):
    if isinstance(obj, dict):
        return {k: strip_noise(v) for k, v in obj.items()
                if not any(n in k for n in NOISE) and not k.endswith(NOISE_SUFFIX)}
    if isinstance(obj, list):
        return [strip_noise(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return "nan"
    if isinstance(obj, str) and "/artifacts/" in obj:    # a path: where the tree lies is not an output
        return "<artifacts>/" + obj.split("/artifacts/", 1)[1]
    return obj


def outputs_of(stage: str, root: Path) -> dict:
    """{relative path: comparable content} of what `stage` wrote under artifacts root: JSON minus run-to-run
    noise (collect shard hashes hold zip timestamps), arrays of .npz / .npy."""
    out = {}
    for rel in OUTPUTS[stage]:
        base = root / rel
        files = [base] if base.is_file() else sorted(base.rglob("*")) if base.exists() else []
        for p in files:
            key = str(p.relative_to(root))
            if p.name.startswith(".") or ".tmp" in p.name or not p.is_file():
                continue
            if p.suffix == ".json" and p.name != "checkpoint.json":
                data = json.loads(p.read_text())
                if p.name == "shards.json":
                    data = [{k: v for k, v in s.items() if k != "sha256"} for s in data["shards"]]
                if p.parent.name == "tokens":       # encode-cache shard records: the source hash again
                    data = {k: v for k, v in data.items() if k != "source_sha256"}
                out[key] = strip_noise(data)
            elif p.suffix == ".npz" and "episodes" not in p.parts:      # episode logs hold latency
                with np.load(p, allow_pickle=False) as z:
                    out[key] = {k: z[k].tobytes() for k in z.files}
            elif p.suffix == ".npy":
                out[key] = np.load(p).tobytes()
    return out


def readable(p: Path) -> bool:
    """A file under a final name opens as what its suffix says."""
    try:
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                for k in z.files:
                    z[k]
        elif p.suffix == ".npy":
            np.load(p, mmap_mode="r")
        elif p.suffix == ".pt":
            import torch

            torch.load(p, map_location="cpu", weights_only=False)
        elif p.suffix in (".png", ".gif"):
            from PIL import Image

            with Image.open(p) as im:
                im.verify()
        return True
    except Exception:
        return False


def torn_files(run: Path) -> list[str]:
    """Files under a final name (not a `.name.tmp-*` / `*.tmp.npy` temp) that do not open."""
    bad = []
    for p in list(artifacts(run).rglob("*")) + list((run / "reports" / PROFILE).rglob("*")):
        if p.is_file() and not p.name.startswith(".") and ".tmp" not in p.name and not readable(p):
            bad.append(str(p))
    return bad


# ---- corrupt, truncated, missing and stale-format artifacts ------------------------------------
def truncate(p: Path):
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def garbage(p: Path):
    p.write_bytes(b"\x00not what it claims to be\xff" * 8)


def drop_npz_key(key):
    def go(p: Path):
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != key}
        with open(p, "wb") as fh:
            np.savez(fh, **arrays)
    return go


def edit_json(fn):
    def go(p: Path):
        data = json.loads(p.read_text())
        fn(data)
        p.write_text(json.dumps(data))
    return go


def wrong_npy_shape(p: Path):
    arr = np.load(p)
    np.save(p, arr[:-1])


def first(pattern):
    return lambda a: sorted(a.glob(pattern))[0]


# (name, file under artifacts/<profile>, corruption, the stage that reads it, the make target named)
CORRUPTIONS = [
    ("truncated collect shard", first("collect/shards/*.npz"), truncate, "train_wm", "collect"),
    ("stale-format collect shard", first("collect/shards/*.npz"), drop_npz_key("realized"), "train_wm", "collect"),
    ("missing collect index", lambda a: a / "collect/shards.json", Path.unlink, "encode_cache", "collect"),
    ("corrupt collect index", lambda a: a / "collect/shards.json", garbage, "encode_cache", "collect"),
    ("corrupt encode-cache manifest", lambda a: a / "encode_cache/manifest.json", truncate, "train_wm", "encode_cache"),
    ("stale-format manifest", lambda a: a / "encode_cache/manifest.json", edit_json(lambda d: d.pop("dim")),
     "train_wm", "encode_cache"),
    ("truncated token cache", first("encode_cache/tokens/*.npy"), truncate, "train_wm", "encode_cache"),
    ("wrong-shape token cache", first("encode_cache/tokens/*.npy"), wrong_npy_shape, "train_wm", "encode_cache"),
    ("truncated world-model checkpoint", lambda a: a / "train_wm/social_wm/model.pt", truncate, "train_cvae",
     "train_wm"),
    ("corrupt episode set", lambda a: a / "eval/episodes_home.json", truncate, "eval_image", None),
    ("malformed episode spec", lambda a: a / "eval/episodes_home.json",
     edit_json(lambda d: d["episodes"][0].pop("seed")), "eval_image", None),
]


@pytest.mark.parametrize("name,target,corrupt,reader,maker", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_a_bad_artifact_is_one_line_naming_the_file_and_its_make_target(chain, tmp_path, ledger, name, target,
                                                                          corrupt, reader, maker):
    run = copy_chain(chain, tmp_path)
    path = target(artifacts(run))
    corrupt(path)
    proc = run_stage(reader, run)
    line = one_error_line(proc)
    ok = proc.returncode == 2 and path.name in line and "Traceback" not in proc.stderr and \
        (maker is None or f"make {maker} PROFILE={PROFILE}" in line or f"make {maker})" in line)
    record(ledger, "corrupt artifact", name, ok, proc.stderr)
    assert ok, f"rc={proc.returncode}\n{proc.stderr[-2000:]}"
    if maker is None:  # a shared cache of the eval stages: removed by the failed run, rebuilt by the next
        again = run_stage(reader, run)
        ok = again.returncode == 0 and path.is_file()
        record(ledger, "corrupt artifact", f"{name}: rerun rebuilds it", ok, again.stderr)
        assert ok, again.stderr[-2000:]


def test_make_rebuilds_a_corrupt_shard_it_names(chain, tmp_path, ledger):
    """The named target really repairs: the failed reader marked collect out of date, so `make collect`
    reruns it although stats.json is newer than its inputs, and the shard comes back as it was."""
    run = copy_chain(chain, tmp_path)
    shard = sorted((artifacts(run) / "collect" / "shards").glob("*.npz"))[0]
    truncate(shard)
    assert f"make collect PROFILE={PROFILE}" in one_error_line(run_stage("train_wm", run))
    proc = make("collect", f"PROFILE={PROFILE}", f"ARTIFACTS={run / 'artifacts'}", f"REPORTS={run / 'reports'}")
    src, _, _ = chain
    ok = proc.returncode == 0 and readable(shard) and "01_collect" in proc.stdout and \
        outputs_of("collect", artifacts(run)) == outputs_of("collect", src / "artifacts" / PROFILE)
    record(ledger, "corrupt artifact", "truncated collect shard: make collect repairs it", ok,
           proc.stdout + proc.stderr)
    assert ok, proc.stdout[-2000:] + proc.stderr[-2000:]


def test_a_params_typo_is_one_line_naming_the_profile(tmp_path, ledger, capsys):
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    cases = {
        "typo in a profile override": lambda r: r["profiles"][PROFILE]["collect"].__setitem__("train_episods", 3),
        "value out of range": lambda r: r["collect"].__setitem__("jpeg_quality", 101),
        "not YAML": None,
    }
    for name, fn in cases.items():
        path = tmp_path / f"{len(name)}.yaml"
        if fn is None:
            path.write_text("collect: [unclosed\n")
        else:
            bad = copy.deepcopy(raw)
            fn(bad)
            path.write_text(yaml.safe_dump(bad))
        with pytest.raises(SystemExit) as exit_:
            pipeline.main_stamps(["stamps", "--profile", PROFILE, "--params", str(path), "--out", str(tmp_path / "s")])
        proc = subprocess.CompletedProcess([], exit_.value.code, "", capsys.readouterr().err)
        line = one_error_line(proc)
        ok = proc.returncode == 2 and bool(line) and (fn is None or "collect." in line) and \
            (name != "typo in a profile override" or
             f"profile '{PROFILE}' overrides unknown key 'collect.train_episods' "
             "(did you mean 'train_episodes'?)" in line)
        record(ledger, "params", name, ok, proc.stderr)
        assert ok, proc.stderr


# ---- interruption --------------------------------------------------------------------------------
def kill_at(name: str, run: Path, delay_s: float, sig, meanwhile=None) -> int | None:
    """Start stage `name`, call meanwhile(proc) (if given), send `sig` to its process group delay_s after the
    start (or at once when meanwhile took longer); its pid (None when it ended first)."""
    env = STAGE_ENV
    t0 = time.monotonic()
    proc = subprocess.Popen(stage_cmd(name, run), cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    if meanwhile:
        meanwhile(proc)
    try:
        proc.wait(timeout=max(0.01, delay_s - (time.monotonic() - t0)))
        return None
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, sig)
        proc.wait(timeout=60)
        return proc.pid


@pytest.mark.parametrize("stage", list(OUTPUTS))
def test_a_killed_stage_finishes_on_rerun_with_the_same_outputs(chain, tmp_path, ledger, stage):
    """SIGTERM at a seeded point, SIGKILL at another point of the resumed run, then a rerun: no torn file
    after either kill, the stale lock is taken over, and the outputs equal the uninterrupted run's."""
    src, _, _ = chain
    expected = outputs_of(stage, src / "artifacts" / PROFILE)
    run = copy_chain(chain, tmp_path)
    remove(run, REDO[stage])
    rng = random.Random(f"kill {stage}")
    for sig in (signal.SIGTERM, signal.SIGKILL):
        delay = rng.uniform(1.5, 5.0)       # ~2 s of imports, then the stage's work (a few seconds)
        # two at once: while the first (long) ablations run holds the profile, a second run must stop
        meanwhile = (lambda p: second_run_is_refused(run, p, ledger)) if stage == "ablations" and \
            sig == signal.SIGTERM else None
        pid = kill_at(stage, run, delay, sig, meanwhile)
        torn = torn_files(run)
        ok = not torn
        record(ledger, "interruption", f"{stage}: {sig.name} at {delay:.1f} s leaves no torn file", ok,
               "\n".join(torn) + ("" if pid else " (stage ended before the kill)"))
        assert ok, torn
    holder = json.loads((artifacts(run) / ".lock").read_text() or "{}")
    proc = run_stage(stage, run)
    got = outputs_of(stage, artifacts(run)) if proc.returncode == 0 else {}
    ok = proc.returncode == 0 and got == expected
    diff = sorted(k for k in set(got) | set(expected) if got.get(k) != expected.get(k))
    record(ledger, "interruption", f"{stage}: rerun after the kills (stale lock of pid {holder.get('pid')}) "
           f"matches the uninterrupted run", ok, proc.stderr if proc.returncode else f"differs: {diff}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not diff, diff


def second_run_is_refused(run: Path, holder: subprocess.Popen, ledger) -> None:
    """While `holder` (a stage on run's profile) holds the lock, another stage must stop naming it."""
    lock_file = artifacts(run) / ".lock"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and holder.poll() is None and \
            f'"pid": {holder.pid}' not in (lock_file.read_text() if lock_file.exists() else ""):
        time.sleep(0.05)
    second = run_stage("report", run)
    line = one_error_line(second)
    ok = second.returncode == 2 and f"pid {holder.pid}" in line and "(stage " in line
    record(ledger, "concurrency", "a second run on a held profile stops naming the holder", ok, second.stderr)
    assert ok, second.stderr


# ---- the environment's inputs ---------------------------------------------------------------------
BAD_ACTIONS = {"nan": [float("nan"), 0.0, 0.0], "inf": [0.1, float("inf"), 0.0], "short": [0.1, 0.0],
               "long": [0.1, 0.0, 0.0, 0.0], "text": ["fast", 0.0, 0.0], "none": None}


def _bad_specs(spec: dict) -> dict:
    def without(key):
        return {k: v for k, v in spec.items() if k != key}

    human = spec["humans"][0] if spec["humans"] else {"start": [0, 0], "waypoints": [], "speed_m_per_step": 0.1,
                                                      "rgb": [1, 2, 3]}
    return {
        "scene_index": without("scene_index"), "seed": {**spec, "seed": "x"}, "start": {**spec, "start": [1.0, 2.0]},
        "goal": {**spec, "goal": [float("nan"), 1.0]}, "humans": {**spec, "humans": "many"},
        "waypoints": {**spec, "humans": [{k: v for k, v in human.items() if k != "waypoints"}]},
        "family": {**spec, "family": "castle"}, "negative scene_index": {**spec, "scene_index": -1},
    }


def test_the_env_rejects_bad_actions_and_specs_and_keeps_its_state(ledger):
    env = SocialNavEnv(SimConfig(split="train"), mode="collect", render_obs=False)
    env.reset(seed=0)
    env.step([0.1, 0.0, 0.0])
    spec = json.loads(json.dumps(env.episode_spec()))

    def state():
        core = env.core
        return core.physics.pose.copy(), core.humans.copy(), core.steps, core.scene.scene_id, len(env._trail)

    for label, action in BAD_ACTIONS.items():
        before = state()
        try:
            env.step(action)
            ok, msg = False, "accepted"
        except ValueError as err:
            after = state()
            msg = str(err)
            ok = "action" in msg and all(np.array_equal(a, b) for a, b in zip(before, after))
        record(ledger, "env input", f"action {label}", ok, msg)
        assert ok, (label, msg)
    for field, bad in _bad_specs(spec).items():
        before = state()
        try:
            env.reset(options={"episode": bad})
            ok, msg = False, "accepted"
        except ValueError as err:
            after = state()
            msg = str(err)
            ok = field.split()[-1] in msg and all(np.array_equal(a, b) for a, b in zip(before, after))
        record(ledger, "env input", f"episode spec: {field}", ok, msg)
        assert ok, (field, msg)
    env.reset(options={"episode": spec})      # the good spec still replays
    env.close()
