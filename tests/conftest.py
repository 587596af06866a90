"""Shared fixtures: the whole stage chain on the `test` profile, built once per test session through
the Makefile (as a user runs it) into a temporary folder, never into the checkout's artifacts/."""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# the environment every stage subprocess of the tests runs in, taken before any test runs: code under test
# may set thread variables (OMP_NUM_THREADS, ...) in this process, and a stage's floats depend on them
STAGE_ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def make(*args, cwd=ROOT):
    return subprocess.run(["make", "--no-print-directory", *args], cwd=cwd, env=STAGE_ENV,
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


SUMMARY_LINES: list[str] = []   # lines a suite adds to the closing summary (the fault suite's counts)


def pytest_terminal_summary(terminalreporter):
    for line in SUMMARY_LINES:
        terminalreporter.write_line(line)
