"""swarmseg.Scenario, sim, Run, load_run and Sim against the command line's engine."""

import json
import threading

import numpy as np
import pytest

import swarmseg
from conftest import cli


def test_scenario_fields_from_python():
    sc = swarmseg.Scenario()
    assert sc.controller == "radial" and sc.groups == [5, 5, 5] and sc.robots == 15
    sc.groups = [10] * 10
    sc.seed = 7
    sc.set("controller.gamma", 4.0)
    assert sc.get("controller.gamma") == 4.0
    assert sc.robots == 100 and sc.seed == 7
    text = sc.to_toml()
    back = swarmseg.Scenario.from_toml(text)
    assert back.get("controller.gamma") == 4.0 and back.groups == [10] * 10
    sc.validate()  # valid: returns the warnings (a list)
    # numpy values are taken as the numbers they are
    sc.set("groups.sizes", np.array([3, 4]))
    sc.seed = np.int64(11)
    assert sc.groups == [3, 4] and sc.seed == 11
    sc.set("controller.gamma", np.float64(4.5))
    assert sc.get("controller.gamma") == 4.5


def test_unknown_field_is_a_scenario_error():
    sc = swarmseg.Scenario()
    with pytest.raises(swarmseg.ScenarioError) as e:
        sc.set("controller.gama", 4.0)
    assert e.value.field == "controller.gama"
    assert e.value.value == "4.0"
    assert "unknown field `gama`" in e.value.constraint
    # nothing changed
    assert sc.get("controller.gamma") == 5.0


def test_wrong_type_is_a_scenario_error():
    sc = swarmseg.Scenario()
    with pytest.raises(swarmseg.ScenarioError) as e:
        sc.set("controller.gamma", "four")
    assert e.value.field == "controller.gamma" and e.value.value == "'four'"


def test_validation_error_names_field_value_constraint():
    sc = swarmseg.Scenario()
    sc.dt = -1.0
    with pytest.raises(swarmseg.ScenarioError) as e:
        sc.validate()
    assert (e.value.field, e.value.value) == ("dt", "-1")
    assert "positive" in e.value.constraint
    assert isinstance(e.value, ValueError)
    # and the same from sim() and Sim(): no run starts
    with pytest.raises(swarmseg.ScenarioError):
        swarmseg.sim(sc, steps=5)
    with pytest.raises(swarmseg.ScenarioError):
        swarmseg.Sim(sc)
    with pytest.raises(swarmseg.ScenarioError) as e:
        swarmseg.sim(swarmseg.Scenario(), steps=5, record_every=0)
    assert e.value.field == "record_every"


def test_missing_file_is_an_os_error(workdir):
    with pytest.raises(OSError):
        swarmseg.Scenario(str(workdir / "nope.toml"))
    bad = workdir / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(swarmseg.ScenarioError) as e:
        swarmseg.Scenario(str(bad))
    assert "bad.toml" in e.value.value


def test_sim_is_the_cli_bit_for_bit(workdir):
    cli_dir = workdir / "cli"
    cli("sim", "--seed", "7", "--groups", "4,4,4", "--steps", "300", "--record-every", "3",
        "--out", str(cli_dir), "--no-viz", "-q")
    sc = swarmseg.Scenario()
    sc.seed = 7
    sc.groups = [4, 4, 4]
    py_dir = workdir / "py"
    run = swarmseg.sim(sc, steps=300, record_every=3, out=py_dir)
    for f in ("trajectory.csv", "metrics.csv", "scenario.toml"):
        assert (py_dir / f).read_bytes() == (cli_dir / f).read_bytes(), f
    ref = swarmseg.load_run(cli_dir)
    assert np.array_equal(run.positions, ref.positions)
    assert np.array_equal(run.velocities, ref.velocities)
    a, b = run.summary, ref.summary
    for k in ("wall_seconds", "ticks_per_second"):
        a.pop(k), b.pop(k)
    assert a == b


def test_run_arrays(workdir):
    sc = swarmseg.Scenario()
    run = swarmseg.sim(sc, steps=200, record_every=10)
    # ticks 0, 10, ..., 190 and the last (199)
    assert list(run.ticks) == list(range(0, 200, 10)) + [199]
    assert run.positions.shape == (21, 15, 3) and run.velocities.shape == (21, 15, 3)
    assert run.groups.shape == (21, 15) and sorted(set(run.groups[0])) == [0, 1, 2]
    assert run.positions.dtype == np.float64 and not np.isnan(run.positions).any()
    m = run.metrics
    assert m["tick"].tolist() == run.ticks.tolist()
    assert m["segregation_error"].shape == (21,)
    assert run.summary["ticks_run"] == 200 and run.summary["robots"] == 15
    assert "radius" in run.columns and run.columns["radius"].shape == (21, 15)
    assert run.scenario.groups == [5, 5, 5]
    src = run.source
    assert src.exists()
    saved = run.save(workdir / "saved")
    assert (saved / "trajectory.csv").read_bytes() == (src / "trajectory.csv").read_bytes()
    with pytest.raises(FileExistsError):
        run.save(workdir / "saved")
    # swarmseg report draws the saved directory
    cli("report", str(saved))
    assert (saved / "report.html").exists()
    # the temporary directory goes with the Run
    del run
    import gc

    gc.collect()
    assert not src.exists()


def test_metrics_frame():
    pd = pytest.importorskip("pandas", reason="pandas is not installed")
    run = swarmseg.sim(swarmseg.Scenario(), steps=50)
    f = run.metrics_frame()
    assert list(f["tick"]) == list(range(50))


def test_load_run_refuses_a_non_run(workdir):
    with pytest.raises(FileNotFoundError):
        swarmseg.load_run(workdir)
    (workdir / "trajectory.csv").write_text("tick,time,robot\n0,0,x\n")
    with pytest.raises(ValueError, match="no column|not a number"):
        swarmseg.load_run(workdir)


def test_sim_stepping_equals_sim(workdir):
    sc = swarmseg.Scenario()
    ref = swarmseg.sim(sc, steps=120, record_every=1)
    s = swarmseg.Sim(sc, steps=120)
    assert s.metrics() is None
    for _ in range(6):
        assert s.step(10) == 10
    st = s.state()
    assert st["positions"].shape == (15, 3) and st["tick"] == 60
    # after 60 ticks the bodies are where trajectory.csv's row of tick 60 has them (a row is
    # the state a tick starts from)
    assert np.array_equal(st["positions"], ref.positions[60])
    assert np.array_equal(st["velocities"], ref.velocities[60])
    assert s.metrics()["tick"] == 59
    assert s.metrics()["segregation_error"] == ref.metrics["segregation_error"][59]
    while s.step(7):
        pass
    assert s.done and s.tick == 120 and s.step(5) == 0
    assert s.summary()["final_error"] == ref.summary["final_error"]


def test_sim_records_a_run_directory(workdir):
    sc = swarmseg.Scenario()
    cli_dir = workdir / "cli"
    cli("sim", "--steps", "80", "--out", str(cli_dir), "--no-viz", "-q")
    s = swarmseg.Sim(sc, steps=80, out=workdir / "stepped")
    while not s.done:
        s.step(7)
    assert s.finish() == str(workdir / "stepped")
    assert (workdir / "stepped/trajectory.csv").read_bytes() == (cli_dir / "trajectory.csv").read_bytes()
    assert json.loads((workdir / "stepped/summary.json").read_text())["interrupted"] is False


def test_gil_is_released_while_sim_runs():
    done = threading.Event()
    spins = 0

    def work():
        swarmseg.sim(swarmseg.Scenario(), steps=4000, record_every=100)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        spins += 1
    t.join()
    # with the GIL held by the sim thread for the whole run this loop would barely turn
    assert spins > 10_000, spins


class GoHome:
    """Every robot steers to (0, 0)."""

    def step(self, obs):
        x, y, _ = obs["position"]
        vx, vy, _ = obs["velocity"]
        return (-x - 2 * vx, -y - 2 * vy)


def test_python_controller_in_process():
    sc = swarmseg.Scenario()
    seen = []

    class Probe(GoHome):
        def step(self, obs):
            seen.append((obs["tick"], obs["robot"], obs["group"], len(obs["inbox"])))
            return super().step(obs), [float(obs["robot"])]

    s = swarmseg.Sim(sc, controller=Probe(), steps=400)
    s.step(400)
    p = s.state()["positions"]
    assert np.abs(p[:, :2]).max() < 1.0  # every robot came close to the origin
    assert seen[0] == (0, 0, 0, 0)  # no messages at tick 0
    assert max(n for (_, _, _, n) in seen) > 0  # later, broadcasts arrive
    assert {r for (_, r, _, _) in seen} == set(range(15))


def test_controller_exception_reaches_python():
    class Bad:
        def step(self, obs):
            if obs["tick"] == 3:
                raise ZeroDivisionError("boom at 3")
            return (0.0, 0.0)

    s = swarmseg.Sim(swarmseg.Scenario(), controller=Bad())
    with pytest.raises(ZeroDivisionError, match="boom at 3"):
        s.step(10)
    assert s.tick == 4
    with pytest.raises(RuntimeError, match="stopped"):
        s.step(1)


@pytest.mark.parametrize(
    "ret,match",
    [("x", "2 or 3 numbers"), ((1.0, 2.0, 3.0, 4.0), "2 or 3 numbers, not 4"),
     (((0.0, 0.0), "msg"), "list of floats"), (((0.0, 0.0), {"radio": [1.0]}), "channel")],
)
def test_bad_controller_output_is_a_clear_error(ret, match):
    class Odd:
        def step(self, obs):
            return ret

    with pytest.raises(ValueError, match=match):
        swarmseg.Sim(swarmseg.Scenario(), controller=Odd()).step(1)


def test_factory_per_robot():
    made = []

    def make(robot, group):
        made.append((robot, group))
        return GoHome()

    swarmseg.Sim(swarmseg.Scenario(), controller=make).step(1)
    assert made == [(i, i // 5) for i in range(15)]
    with pytest.raises(TypeError, match="step"):
        swarmseg.Sim(swarmseg.Scenario(), controller=lambda r, g: 42)


def test_fig_5_18_example_runs(workdir):
    import subprocess
    import sys

    from conftest import EXAMPLES

    png = workdir / "m2.png"
    p = subprocess.run(
        [sys.executable, str(EXAMPLES / "fig_5_18_sweep.py"), "--groups", "2", "--steps", "300",
         "--every", "30", "--out", str(png)],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("M=2 n=") == 10
    # matplotlib is in the test venv: the plot is written
    assert png.exists() and png.stat().st_size > 1000


def test_to_rerun(workdir):
    import importlib.util

    import swarmseg.viz

    assert swarmseg.viz.group_rgb(0) == (0x1F, 0x77, 0xB4) and swarmseg.viz.group_rgb(11) == (0x7B, 0x41, 0x73)
    run = swarmseg.sim(swarmseg.Scenario(), steps=100, record_every=10)
    if importlib.util.find_spec("rerun") is None:
        # the CI venv has no rerun-sdk (~0.8 GB with pyarrow): the message says what to install
        with pytest.raises(ImportError, match="pip install rerun-sdk"):
            swarmseg.viz.to_rerun(run)
        return
    small = workdir / "small.rrd"
    swarmseg.viz.to_rerun(swarmseg.sim(swarmseg.Scenario(), steps=20, record_every=10), save=small)
    big = workdir / "run.rrd"
    swarmseg.viz.to_rerun(run, save=big)
    # more recorded ticks, more logged data
    assert big.stat().st_size > small.stat().st_size > 0
