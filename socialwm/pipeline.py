"""What the stages share: the stage table, params stamps, paths, logging and `run.json`.

A stage script is::

    with pipeline.stage("collect") as run:
        cfg = run.params["collect"]          # typed config objects, only the sections of its stamp
        ...write under run.out_dir...
        run.summary(episodes=..., transitions=...)

`stage()` parses ``--profile``, loads and validates params.yaml, opens a log file beside the
stage's artifacts, records the stage's wall time in ``reports/<profile>/run.json`` and turns known
user errors (bad params, missing artifacts) into one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import logging
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping

from socialwm import io, lock
from socialwm.config import ParamsError, load_params, resolve_raw
from socialwm.errors import ArtifactError, CorruptArtifactError, PipelineError
from socialwm.sections import STAGE_SECTIONS  # the stage list: stage -> params sections of its stamp

ROOT = Path(__file__).resolve().parent.parent


def stamp_text(params_path: str | Path, profile: str, stage_name: str) -> str:
    merged = resolve_raw(params_path, profile)
    load_params(params_path, profile)  # validates every section, not only this stage's
    body = {section: merged.get(section, {}) for section in STAGE_SECTIONS[stage_name]}
    return json.dumps(body, indent=2, sort_keys=True) + "\n"


def write_stamps(params_path: str | Path, profile: str, stamp_dir: str | Path,
                 stages: list[str] | None = None) -> list[str]:
    """Write one stamp per stage, touching a file only when its resolved sections changed."""
    stamp_dir = Path(stamp_dir)
    changed = []
    for stage_name in stages or list(STAGE_SECTIONS):
        if stage_name not in STAGE_SECTIONS:
            raise ParamsError(f"unknown stage '{stage_name}' (known: {', '.join(STAGE_SECTIONS)})")
        path = stamp_dir / f"{stage_name}.params.json"
        text = stamp_text(params_path, profile, stage_name)
        if not path.exists() or path.read_text() != text:
            io.write_text(path, text)
            changed.append(stage_name)
    return changed


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = ""
    try:
        import torch

        if torch.cuda.is_available():
            gpu = f", GPU {torch.cuda.get_device_name(0)}"
    except Exception:  # torch missing or broken CUDA: the CPU description still holds
        pass
    return f"{os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}{gpu}"


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10)
        # the stages' own outputs (committed reports) do not make the code dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)reports", ":(exclude)artifacts"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class StageParams(Mapping):
    """A stage's view of the typed params: the sections its stamp covers (STAGE_SECTIONS), no other;
    reading another one is an error naming the stage and the section, so that what a stage reads
    cannot drift from what makes it stale."""

    def __init__(self, stage_name: str, params: dict[str, Any]):
        self.stage_name = stage_name
        self._sections = {section: params[section] for section in STAGE_SECTIONS[stage_name]}

    def __getitem__(self, section: str) -> Any:
        if section not in self._sections:
            raise ParamsError(f"stage '{self.stage_name}' reads params section '{section}', which its stamp does not "
                              f"cover ({', '.join(self._sections)}); add it to STAGE_SECTIONS['{self.stage_name}'] "
                              "in socialwm/sections.py")
        return self._sections[section]

    def __contains__(self, section) -> bool:
        return section in self._sections

    def __iter__(self):
        return iter(self._sections)

    def __len__(self) -> int:
        return len(self._sections)


@dataclass
class StageRun:
    name: str
    profile: str
    params: StageParams
    out_dir: Path
    report_dir: Path
    artifacts_root: Path
    log: logging.Logger
    extra_args: argparse.Namespace
    results: dict[str, Any] = field(default_factory=dict)

    def artifact(self, stage_name: str, *parts: str) -> Path:
        """Path inside an earlier stage's artifact folder."""
        return self.artifacts_root / stage_name / Path(*parts)

    def summary(self, **values: Any) -> None:
        self.results.update(values)


def _update_run_json(report_dir: Path, profile: str, stage_name: str, seconds: float, started: str) -> None:
    path = report_dir / "run.json"
    try:
        run = json.loads(path.read_text()) if path.exists() else {}
    except json.JSONDecodeError:
        run = {}
    stages = {k: v for k, v in run.get("stages", {}).items() if k in STAGE_SECTIONS}  # renamed stages: gone
    stages[stage_name] = round(seconds, 2)
    commit = git_commit()
    commits = {k: v for k, v in run.get("stage_commits", {}).items() if k in STAGE_SECTIONS}
    commits[stage_name] = commit
    starts = {k: v for k, v in run.get("stage_started", {}).items() if k in stages}
    starts[stage_name] = started
    run.update(
        git_commit=commit,
        stage_commits=commits,
        stage_started=starts,
        profile=profile,
        machine=machine_description(),
        stages=stages,
        # the first start among the stages on record (a committed run.json of an older run is not one)
        started=min(starts.values()),
        finished=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    )
    io.write_json(path, run)


@contextlib.contextmanager
def stage(name: str, argv: list[str] | None = None, add_args=None) -> Iterator[StageRun]:
    parser = argparse.ArgumentParser(description=f"Social-WM stage {name}")
    parser.add_argument("--profile", default=os.environ.get("PROFILE", "default"))
    parser.add_argument("--params", default=str(ROOT / "params.yaml"))
    parser.add_argument("--artifacts", default=str(ROOT / "artifacts"))
    parser.add_argument("--reports", default=str(ROOT / "reports"))
    parser.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors "
                        "(also SOCIALWM_DEBUG=1)")
    if add_args:
        add_args(parser)
    args = parser.parse_args(argv)
    debug = args.debug or bool(os.environ.get("SOCIALWM_DEBUG"))
    artifacts_root = Path(args.artifacts) / args.profile
    try:  # bad params, or another run holds the profile
        params = StageParams(name, load_params(args.params, args.profile))
        held = lock.acquire(artifacts_root, name)  # released when this process exits, killed or not
    except PipelineError as err:
        if debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    out_dir = artifacts_root / name
    io.remove_temps(artifacts_root)  # what a killed run left: no one else writes here while we hold the lock
    report_dir = Path(args.reports) / args.profile
    out_dir.mkdir(parents=True, exist_ok=True)
    report_dir.mkdir(parents=True, exist_ok=True)
    io.remove_temps(report_dir)

    log = logging.getLogger(f"socialwm.{name}")
    log.setLevel(logging.INFO)
    log.handlers.clear()
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(message)s", "%H:%M:%S")
    fh = logging.FileHandler(out_dir / "stage.log", mode="w")
    fh.setFormatter(fmt)
    log.addHandler(fh)
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(logging.Formatter("[%(name)s] %(message)s"))
    log.addHandler(sh)
    log.propagate = False

    run = StageRun(name, args.profile, params, out_dir, report_dir, artifacts_root, log, args)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    try:
        try:
            yield run
        except (PipelineError, FileNotFoundError) as err:
            if isinstance(err, ArtifactError):
                _invalidate(err, artifacts_root, out_dir, log)
            if debug:
                raise
            log.error("%s", err)
            print(f"error: {err}", file=sys.stderr)
            raise SystemExit(2) from None
        seconds = time.perf_counter() - t0
        _update_run_json(report_dir, args.profile, name, seconds, started)
        parts = ", ".join(f"{k}={v}" for k, v in run.results.items())
        log.info("done in %.1f s%s", seconds, f": {parts}" if parts else "")
    finally:
        lock.release(held)


def _invalidate(err: ArtifactError, artifacts_root: Path, out_dir: Path, log) -> None:
    """Make the rerun rebuild a bad artifact: touch the params stamp of the stage that writes it (so
    `make` reruns that stage), and delete a corrupt file of this stage or of a shared cache (no
    other stage's file is deleted)."""
    if err.stage:
        stamp = artifacts_root / ".stamps" / f"{err.stage}.params.json"
        if stamp.is_file():
            stamp.touch()
    path = Path(err.path).resolve() if err.path else None
    root = artifacts_root.resolve()
    if not (isinstance(err, CorruptArtifactError) and path is not None and path.is_file() and root in path.parents):
        return
    if out_dir.resolve() in path.parents or path.relative_to(root).parts[0] not in STAGE_SECTIONS:
        log.warning("removing %s so that the rerun rebuilds it", path)
        path.unlink()


def main_stamps(argv: list[str] | None = None) -> None:
    """`python -m socialwm.pipeline stamps --profile P --out DIR`: refresh the params stamps."""
    parser = argparse.ArgumentParser()
    parser.add_argument("command", choices=["stamps"])
    parser.add_argument("--profile", default="default")
    parser.add_argument("--params", default=str(ROOT / "params.yaml"))
    parser.add_argument("--stage", action="append", help="only this stage's stamp (repeatable)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    try:
        changed = write_stamps(args.params, args.profile, args.out, args.stage)
    except ParamsError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    if changed:
        print(f"params changed: {', '.join(changed)} will rerun")


if __name__ == "__main__":
    main_stamps()
