"""Runs recorded with --format parquet read by load_run: the arrays of the csv run."""

import numpy as np
import pytest

import swarmseg
from conftest import REPO, cli


def assert_same_arrays(a: swarmseg.Run, b: swarmseg.Run):
    for name in ("ticks", "time", "positions", "velocities", "groups"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        # exactly: NaN where a robot has no row, the same bits elsewhere
        np.testing.assert_array_equal(x, y, err_msg=name, strict=True)
    assert list(a.columns) == list(b.columns)
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k], err_msg=k, strict=True)
    assert list(a.metrics) == list(b.metrics)
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k, strict=True)


@pytest.mark.parametrize(
    "scenario,steps",
    [
        (None, "400"),
        # extra metric columns (mean_*) and a controller's trajectory columns
        ("abstraction-4x5.toml", "120"),
        # robots that fail: missing rows read as NaN
        ("radial-s2-faults.toml", "600"),
    ],
)
def test_load_run_of_a_parquet_run_equals_the_csv_run(workdir, scenario, steps):
    args = [] if scenario is None else [str(REPO / "examples" / scenario)]
    args += ["--steps", steps, "--record-every", "1", "-q", "--no-viz"]
    cli("sim", *args, "--out", str(workdir / "csv"))
    cli("sim", *args, "--out", str(workdir / "pq"), "--format", "parquet")
    assert (workdir / "pq" / "trajectory.parquet").is_file()
    assert not (workdir / "pq" / "trajectory.csv").exists()
    c, p = swarmseg.load_run(workdir / "csv"), swarmseg.load_run(workdir / "pq")
    assert (c.format, p.format) == ("csv", "parquet")
    assert p.summary["record_format"] == "parquet" and c.summary["record_format"] == "csv"
    assert len(p.ticks) == int(steps) and p.robots == c.robots
    assert_same_arrays(c, p)


def test_sim_format_parquet_from_python(workdir):
    p = swarmseg.sim(steps=50, format="parquet", out=workdir / "py")
    assert p.format == "parquet" and (workdir / "py" / "metrics.parquet").is_file()
    assert_same_arrays(swarmseg.sim(steps=50), p)
    # Run.save copies the parquet files; the copy reads back the same
    assert_same_arrays(p, swarmseg.load_run(p.save(workdir / "copy")))
    with pytest.raises(swarmseg.ScenarioError) as e:
        swarmseg.sim(steps=5, format="xyz")
    assert "xyz" in str(e.value) and "parquet" in str(e.value)


def test_a_truncated_parquet_file_is_a_clear_error(workdir):
    cli("sim", "--steps", "20", "-q", "--no-viz", "--format", "parquet", "--out", str(workdir / "r"))
    t = workdir / "r" / "trajectory.parquet"
    t.write_bytes(t.read_bytes()[:-100])
    with pytest.raises(ValueError, match="trajectory.parquet.*footer"):
        swarmseg.load_run(workdir / "r")
