"""Overhead of stepping swarmseg from Python (docs/benchmarks.md, "The Python package").

    PYTHONPATH=<dir with swarmseg> python scripts/bench-python.py

For radial Scenario 2 with N = 15 (3 × 5) and N = 100 (10 × 10), no recorder: the time per
tick of one `Sim.step(T)` call (the Rust loop; the GIL released) against T calls of
`Sim.step(1)` from a Python loop, after 1,000 warm-up ticks; the best of 3 repeats. Also the
cost of an empty `step(0)` call, and of a controller written in Python (examples/python/goto_robot.py) per robot-step.
"""

import sys
import time
from pathlib import Path

import swarmseg

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "python"))
from goto_robot import GoTo  # noqa: E402


def sim(groups, controller=None):
    sc = swarmseg.Scenario()
    sc.groups = groups
    sc.steps = 10_000_000
    s = swarmseg.Sim(sc, controller=controller)
    s.step(1000)
    return s


def best(f, repeats=3):
    return min(f() for _ in range(repeats))


def one_call(groups, ticks):
    def f():
        s = sim(groups)
        t = time.perf_counter()
        s.step(ticks)
        return (time.perf_counter() - t) / ticks
    return best(f)


def loop(groups, ticks):
    def f():
        s = sim(groups)
        step = s.step
        t = time.perf_counter()
        for _ in range(ticks):
            step(1)
        return (time.perf_counter() - t) / ticks
    return best(f)


def python_controller(groups, ticks):
    def f():
        s = sim(groups, controller=GoTo)
        t = time.perf_counter()
        s.step(ticks)
        return (time.perf_counter() - t) / ticks
    return best(f)


for groups, ticks in (([5] * 3, 20_000), ([10] * 10, 5_000)):
    n = sum(groups)
    rust = one_call(groups, ticks)
    py = loop(groups, ticks)
    print(f"N = {n:3}: step({ticks}) {rust * 1e6:7.2f} us/tick   {ticks} x step(1) "
          f"{py * 1e6:7.2f} us/tick   overhead per step(1) call {(py - rust) * 1e6:5.2f} us")
def empty_calls(calls=200_000):
    def f():
        s = sim([5] * 3)
        step = s.step
        t = time.perf_counter()
        for _ in range(calls):
            step(0)
        return (time.perf_counter() - t) / calls
    return best(f)


print(f"a step(0) call (no tick: the call, the lock, the GIL release): {empty_calls() * 1e6:.2f} us")
for groups, ticks in (([5] * 3, 2_000), ([10] * 10, 300)):
    n = sum(groups)
    c = python_controller(groups, ticks)
    print(f"N = {n:3}: Python controller (GoTo): {c * 1e6:8.1f} us/tick, "
          f"{c / n * 1e6:5.2f} us per robot-step")
