"""A robot process with its controller written in Python (docs/python.md, "A robot in Python").

    # my_robot.py
    import swarmseg.robot

    class GoTo:
        def step(self, obs):
            x, y, _ = obs["position"]
            vx, vy, _ = obs["velocity"]
            return (-x - vx, -y - vy)            # acceleration; or (accel, message)

    swarmseg.robot.serve(GoTo())

    $ swarmseg run --robot-cmd "python my_robot.py"

`serve` reads `--run ID --robot K` (what `swarmseg run` passes every robot process), connects
to the world through the Rust RobotLink and answers its observations until the world says stop.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

from . import _native

__all__ = ["serve", "robot_args"]


def robot_args(argv: Sequence[str] | None = None) -> tuple[str, int]:
    """(run id, robot id) from `--run ID --robot K` (other arguments are left alone)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--run", required=True)
    p.add_argument("--robot", type=int, required=True)
    a, _ = p.parse_known_args(sys.argv[1:] if argv is None else list(argv))
    return a.run, a.robot


def serve(controller: Any, argv: Sequence[str] | None = None) -> None:
    """Be one robot of a live `swarmseg run`. `controller` has `step(obs) -> accel` (or is a
    factory `controller(robot, group)` returning such an object). Returns when the world
    stops the run; a Python exception in `step` ends the robot and is raised here."""
    run, robot = robot_args(argv)
    _native.serve_robot(controller, run, robot)
