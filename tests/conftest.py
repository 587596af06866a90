"""Shared fixtures: the whole stage chain on the `test` profile, built once per test session through
the Makefile (as a user runs it) into a temporary folder, never into the checkout's artifacts/."""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def make(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(["make", "--no-print-directory", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=1500)


@pytest.fixture(scope="session")
def chain(tmp_path_factory):
    """(tmp folder, the make arguments, the first run's CompletedProcess) of `make all PROFILE=test`;
    artifacts under tmp/artifacts/test, reports under tmp/reports/test."""
    tmp = tmp_path_factory.mktemp("chain")
    args = ["all", "PROFILE=test", f"ARTIFACTS={tmp / 'artifacts'}", f"REPORTS={tmp / 'reports'}"]
    first = make(*args)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    return tmp, args, first
