"""A controller written in Python as robot processes of `swarmseg run` (swarmseg.robot.serve)."""

import json
import os
import sys

import numpy as np

import swarmseg
from conftest import EXAMPLES, cli, run_id
from goto_robot import GoTo

ROBOT = EXAMPLES / "goto_robot.py"


def robot_cmd(script=ROBOT) -> str:
    return f"{os.environ.get('SWARMSEG_TEST_PYTHON', sys.executable)} {script}"


def test_python_robots_equal_the_in_process_sim(workdir):
    steps = 120
    live = workdir / "run"
    cli("run", "--steps", str(steps), "--out", str(live), "--run-id", run_id("goto"),
        "--no-viz", "-q", "--robot-cmd", robot_cmd())
    s = swarmseg.Sim(swarmseg.Scenario(), controller=GoTo, steps=steps, out=workdir / "sim")
    s.step(steps)
    s.finish()
    a, b = swarmseg.load_run(live), swarmseg.load_run(workdir / "sim")
    assert a.positions.shape == (steps, 15, 3)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)
    assert (live / "trajectory.csv").read_bytes() == (workdir / "sim/trajectory.csv").read_bytes()
    # the messages shaped that trajectory (so the robots' inboxes came through RobotLink): the
    # same law without its inbox goes elsewhere
    class Deaf(GoTo):
        def step(self, obs):
            obs["inbox"] = []
            return super().step(obs)

    deaf = swarmseg.Sim(swarmseg.Scenario(), controller=Deaf, steps=steps)
    deaf.step(steps)
    assert not np.array_equal(deaf.state()["positions"], s.state()["positions"])
    summary = json.loads((live / "summary.json").read_text())
    assert summary["failed_robots"] == [] and summary["ticks_run"] == steps
    assert summary["runtime"]["robot_exit_codes"] == [0] * 15


def test_mixed_swarm(workdir):
    live = workdir / "mixed"
    cli("run", "--steps", "60", "--out", str(live), "--run-id", run_id("mixed"), "--no-viz",
        "-q", "--robot-cmd", robot_cmd(), "--robot-cmd-robots", "0,7")
    r = swarmseg.load_run(live)
    assert r.summary["ticks_run"] == 60 and r.summary["failed_robots"] == []
    assert r.summary["runtime"]["robot_exit_codes"] == [0] * 15
    # the two Python robots ran GoTo: the same first step as GoTo computes in-process
    s = swarmseg.Sim(swarmseg.Scenario(), controller=GoTo, steps=60)
    s.step(1)
    first = s.state()["positions"]
    assert np.array_equal(r.positions[1, [0, 7]], first[[0, 7]])


def test_a_raising_python_robot_fails_alone(workdir):
    bad = workdir / "bad_robot.py"
    bad.write_text(
        "import swarmseg.robot\n"
        "class Bad:\n"
        "    def step(self, obs):\n"
        "        if obs['tick'] == 5:\n"
        "            raise RuntimeError('robot gave up')\n"
        "        return (0.0, 0.0)\n"
        "swarmseg.robot.serve(Bad())\n"
    )
    live = workdir / "bad"
    p = cli("run", "--steps", "40", "--out", str(live), "--run-id", run_id("bad"), "--no-viz",
            "-q", "--robot-cmd", robot_cmd(bad), "--robot-cmd-robots", "3", "--failed-body",
            "remove")
    assert "robot gave up" in p.stderr  # the traceback reaches the terminal
    s = json.loads((live / "summary.json").read_text())
    assert [f["robot"] for f in s["failed_robots"]] == [3]
    assert s["ticks_run"] == 40
    # the removed body has no rows at the end: NaN and group -1 in the arrays, 15 robots still
    r = swarmseg.load_run(live)
    assert r.positions.shape[1] == 15
    assert np.isnan(r.positions[-1, 3]).all() and r.groups[-1, 3] == -1
    assert not np.isnan(r.positions[0, 3]).any() and r.groups[0, 3] == 0
    assert not np.isnan(np.delete(r.positions[-1], 3, axis=0)).any()


def test_robot_cmd_flags_are_checked(workdir):
    import subprocess

    from conftest import swarmseg_bin

    def refused(*args):
        p = subprocess.run([swarmseg_bin(), "run", "--out", str(workdir / "x"), "--no-viz", "-q",
                            *args], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, p.stderr
        return p.stderr

    e = refused("--robot-cmd", robot_cmd(), "--robot-cmd-robots", "3,15")
    assert "--robot-cmd-robots = 15 must be robot ids below 15" in e
    assert "must name a program" in refused("--robot-cmd", "  ")
    assert "cannot be used with" in refused("--robot-cmd", "x", "--robot-bin", "y")
    assert not (workdir / "x" / "trajectory.csv").exists()


def test_python_robots_hear_only_python_robots_in_a_mixed_swarm(workdir):
    script = workdir / "listener.py"
    script.write_text(
        "import swarmseg.robot\n"
        "from goto_robot import GoTo\n"
        "heard = set()\n"
        "class Listener(GoTo):\n"
        "    def step(self, obs):\n"
        "        heard.update(s for s, _, _ in obs['inbox'])\n"
        "        return super().step(obs)\n"
        "run, robot = swarmseg.robot.robot_args()\n"
        "swarmseg.robot.serve(Listener)\n"
        f"open({str(workdir)!r} + f'/heard-{{robot}}.txt', 'w').write(' '.join(map(str, sorted(heard))))\n"
    )
    # the robot processes import goto_robot from the examples
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", ""), str(EXAMPLES)])
    import subprocess

    from conftest import swarmseg_bin

    p = subprocess.run(
        [swarmseg_bin(), "run", "--steps", "60", "--out", str(workdir / "mixed"), "--run-id",
         run_id("listen"), "--no-viz", "-q", "--robot-cmd", robot_cmd(script),
         "--robot-cmd-robots", "0,1"],
        capture_output=True, text=True, timeout=120, env=env,
    )
    assert p.returncode == 0, p.stderr
    heard = {k: (workdir / f"heard-{k}.txt").read_text().split() for k in (0, 1)}
    # Rust robots came within range of robots 0 and 1 (so their broadcasts were routed to
    # them), yet the Python robots heard no one but each other
    r = swarmseg.load_run(workdir / "mixed")
    c = swarmseg.Scenario().comm_radius
    for k in (0, 1):
        d = np.linalg.norm(r.positions[:, 2:, :] - r.positions[:, k : k + 1, :], axis=2)
        assert (d < c).any(), f"no Rust robot came within range of robot {k}"
    assert set(heard[0]) <= {"1"} and set(heard[1]) <= {"0"}, heard
