"""swarmseg from Python: scenarios, simulations and run directories (docs/python.md).

    import swarmseg
    sc = swarmseg.Scenario()               # the embedded default, or Scenario("file.toml")
    sc.groups = [10] * 10
    sc.set("controller.gamma", 4.0)
    run = swarmseg.sim(sc, steps=2000)     # the engine of `swarmseg sim`, GIL released
    run.positions.shape                    # (recorded ticks, robots, 3)

The engine is the Rust one (module swarmseg._native); this file only shapes its results.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import weakref
from pathlib import Path
from typing import Any

from . import _native
from ._native import DEFAULT_SCENARIO, Scenario, ScenarioError, Sim

__all__ = [
    "DEFAULT_SCENARIO",
    "Run",
    "Scenario",
    "ScenarioError",
    "Sim",
    "load_run",
    "sim",
]

RUN_FILES = (
    "scenario.toml",
    "trajectory.csv",
    "metrics.csv",
    "trajectory.parquet",
    "metrics.parquet",
    "summary.json",
)


class Run:
    """A run directory's contents as numpy arrays.

    positions, velocities: float64 [ticks, robots, 3] (NaN where a robot has no row, e.g.
    removed after a failure); groups: int32 [ticks, robots] (-1 there); ticks, time: the
    recorded ticks; columns: the controller's extra trajectory columns, [ticks, robots] each;
    metrics: dict of metrics.csv columns; summary: the summary.json dict (None for a run that
    never finished writing it); scenario: the run's resolved Scenario.

    A run recorded with `--format parquet` (trajectory.parquet, metrics.parquet) gives the
    same arrays, read by the native module (no pyarrow needed); `format` says which it was.
    """

    def __init__(self, source: str | os.PathLike, _owned_tmp: str | None = None):
        self._source = Path(source)
        d = _native.read_run(str(self._source))
        self.ticks = d["ticks"]
        self.time = d["time"]
        self.positions = d["positions"]
        self.velocities = d["velocities"]
        self.groups = d["groups"]
        self.columns: dict[str, Any] = d["columns"]
        self.metrics: dict[str, Any] = d["metrics"]
        self.summary: dict[str, Any] | None = (
            json.loads(d["summary_json"]) if d["summary_json"] is not None else None
        )
        self._scenario_toml: str | None = d["scenario_toml"]
        self.format: str = d["format"]
        if _owned_tmp is not None:
            # a run of swarmseg.sim() without out=: its directory lives as long as the Run
            self._finalizer = weakref.finalize(self, shutil.rmtree, _owned_tmp, True)

    @property
    def scenario(self) -> Scenario | None:
        return None if self._scenario_toml is None else Scenario.from_toml(self._scenario_toml)

    @property
    def robots(self) -> int:
        return int(self.positions.shape[1])

    @property
    def source(self) -> Path:
        """The directory the arrays were read from (a temporary one for sim() without out=)."""
        return self._source

    def metrics_frame(self):
        """metrics.csv (or metrics.parquet) as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Run.metrics_frame() needs pandas: pip install pandas") from e
        return pd.DataFrame(self.metrics)

    def save(self, dir: str | os.PathLike, force: bool = False) -> Path:
        """Write a normal run directory (scenario.toml, trajectory.csv, metrics.csv — or their
        .parquet twins —, summary.json) that `swarmseg report DIR` draws; refuses a directory
        holding a run unless force."""
        dst = Path(dir)
        if dst.resolve() == self._source.resolve():
            return dst
        held = ("summary.json", "scenario.toml", "trajectory.csv", "trajectory.parquet")
        if any((dst / f).exists() for f in held) and not force:
            raise FileExistsError(f"run directory {dst} already holds a run (pass force=True to overwrite it)")
        dst.mkdir(parents=True, exist_ok=True)
        for f in RUN_FILES:
            if force and (dst / f).exists() and not (self._source / f).exists():
                (dst / f).unlink()  # a run of the other format was there
        for f in RUN_FILES:
            src = self._source / f
            if src.exists():
                shutil.copyfile(src, dst / f)
        return dst

    def __repr__(self) -> str:
        s = self.summary or {}
        return (
            f"Run({self._source}, ticks={len(self.ticks)}, robots={self.robots}, "
            f"final_error={s.get('final_error')}, segregated={s.get('segregated')})"
        )


def load_run(dir: str | os.PathLike) -> Run:
    """Any run directory (from `swarmseg sim`, `run`, `batch`, `swarmseg.sim`) as a Run."""
    return Run(dir)


def sim(
    scenario: Scenario | str | os.PathLike | None = None,
    steps: int | None = None,
    record_every: int | None = None,
    out: str | os.PathLike | None = None,
    force: bool = False,
    format: str | None = None,
) -> Run:
    """Run a scenario to its end, bit for bit as `swarmseg sim` (same engine, same files), with
    the GIL released. `steps`, `record_every` and `format` ("csv" or "parquet") override the
    scenario's as the command line's --steps, --record-every and --format do. Without `out`
    the run directory is a temporary one that lives as long as the returned Run (Run.save
    copies it)."""
    if scenario is None:
        scenario = Scenario()
    elif not isinstance(scenario, Scenario):
        scenario = Scenario(str(scenario))
    if format is not None:
        scenario = scenario.copy()
        scenario.set("record.format", format)
    if out is not None:
        _native.sim_to_dir(scenario, str(out), steps, record_every, force)
        return Run(out)
    tmp = tempfile.mkdtemp(prefix="swarmseg-run-")
    try:
        d = os.path.join(tmp, "run")
        _native.sim_to_dir(scenario, d, steps, record_every, False)
        return Run(d, _owned_tmp=tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
