"""Shared fixtures of the swarmseg Python package's tests (run by tests/python.rs)."""

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(os.environ.get("SWARMSEG_REPO", Path(__file__).resolve().parents[2]))
EXAMPLES = REPO / "examples" / "python"
sys.path.insert(0, str(EXAMPLES))

_ids = itertools.count()


def swarmseg_bin() -> str:
    b = os.environ.get("SWARMSEG_BIN")
    if not b:
        pytest.fail("SWARMSEG_BIN is not set (tests/python.rs sets it to the built swarmseg)")
    return b


def run_id(tag: str) -> str:
    """A run id of this test run only: tests/python.rs checks no shared memory of it remains."""
    prefix = os.environ.get("SWARMSEG_TEST_RUN_PREFIX", f"pyt{os.getpid()}")
    return f"{prefix}-{tag}-{next(_ids)}"


def cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """The swarmseg command line under a watchdog (subprocess kills it on timeout)."""
    p = subprocess.run(
        [swarmseg_bin(), *args],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert p.returncode == 0, f"swarmseg {' '.join(args)} exited {p.returncode}:\n{p.stderr}"
    return p


@pytest.fixture
def workdir(tmp_path: Path) -> Path:
    return tmp_path
