//! `swarmseg._native`: the Rust half of the `swarmseg` Python package (python/swarmseg).
//!
//! It wraps the engine, it does not re-implement it: a `Scenario` is a [`ScenarioFile`]
//! validated by the same code as the command line's, `sim` drives [`AnySim`] with the same
//! [`Recorder`] as `swarmseg sim`, a `Sim` with a Python controller steps the same [`Engine`]
//! through [`step_brains`], and a Python robot process runs [`run_robot`] over a
//! [`RobotLink`]. docs/python.md describes the Python side.

use numpy::IntoPyArray;
use numpy::ndarray::{Array1, Array2, Array3};
use pyo3::exceptions::{PyFileExistsError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use swarmseg_control::{Action, Channel, Controller, Observation, RobotBrain, StepCtx};
use swarmseg_core::rng::{Purpose, robot_rng};
use swarmseg_core::{GroupId, RobotId, Vec3};
use swarmseg_world::engine::{Engine, TickMetrics};
use swarmseg_world::recorder::{Recorder, Summary, claim_run_dir};
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::{AnySim, step_brains};
use swarmseg_world::{Scenario as Validated, WorldError};

pyo3::create_exception!(
    swarmseg,
    ScenarioError,
    PyValueError,
    "A scenario value that breaks a constraint; `field`, `value` and `constraint` say which."
);

/// A Python exception for an engine error: constraint violations become `ScenarioError` with
/// `field`, `value`, `constraint` (and `path` when a file is known).
fn world_err(e: WorldError) -> PyErr {
    let msg = e.to_string();
    Python::attach(|py| match e {
        WorldError::Invalid {
            path,
            field,
            value,
            constraint,
        } => scenario_error(py, &msg, &field, &value, &constraint, path.as_deref()),
        WorldError::ParseScenario { path, message } => scenario_error(
            py,
            &msg,
            "",
            &path.display().to_string(),
            &format!("is not a valid scenario file: {message}"),
            Some(&path),
        ),
        WorldError::ReadScenario { .. } | WorldError::Write { .. } => PyOSError::new_err(msg),
        WorldError::RunExists(_) => PyFileExistsError::new_err(msg),
    })
}

fn scenario_error(
    py: Python<'_>,
    msg: &str,
    field: &str,
    value: &str,
    constraint: &str,
    path: Option<&Path>,
) -> PyErr {
    let err = ScenarioError::new_err(msg.to_string());
    let v = err.value(py);
    let _ = v.setattr("field", field);
    let _ = v.setattr("value", value);
    let _ = v.setattr("constraint", constraint);
    let _ = v.setattr("path", path.map(|p| p.display().to_string()));
    err
}

// ---------------------------------------------------------------------------------------------
// Scenario

/// A scenario file, editable from Python; validated by `validate()`, `sim()` and `Sim()`.
#[pyclass(module = "swarmseg._native")]
#[derive(Clone)]
pub struct Scenario {
    file: ScenarioFile,
    /// Where it was loaded from (named in errors).
    path: Option<PathBuf>,
}

impl Scenario {
    fn validated(&self) -> PyResult<Validated> {
        self.file.validate().map_err(|e| {
            world_err(match &self.path {
                Some(p) => e.in_file(p),
                None => e,
            })
        })
    }

    fn table(&self) -> toml::Value {
        toml::Value::try_from(&self.file).expect("a scenario file is a TOML table")
    }
}

fn py_to_toml(v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyString};
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::map::Map::new();
        for (k, x) in d.iter() {
            t.insert(k.extract::<String>()?, py_to_toml(&x)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if let Ok(items) = v.try_iter() {
        let mut a = Vec::new();
        for x in items {
            a.push(py_to_toml(&x?)?);
        }
        return Ok(toml::Value::Array(a));
    }
    // numpy scalars and the like (integers first: `__index__`)
    if let Ok(i) = v.extract::<i64>() {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    Err(PyValueError::new_err(format!(
        "a scenario value must be a bool, int, float, str, list or dict, not {}",
        v.get_type().name()?
    )))
}

fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any(),
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(toml_to_py(py, x)?)?;
            }
            l.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, toml_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

#[pymethods]
impl Scenario {
    /// `Scenario()` is the embedded default (radial Scenario 2, 3 groups × 5 robots);
    /// `Scenario("file.toml")` loads a file.
    #[new]
    #[pyo3(signature = (path=None))]
    fn new(path: Option<PathBuf>) -> PyResult<Self> {
        match path {
            None => Ok(Scenario {
                file: ScenarioFile::default_scenario(),
                path: None,
            }),
            Some(p) => Ok(Scenario {
                file: ScenarioFile::load(&p).map_err(world_err)?,
                path: Some(p),
            }),
        }
    }

    /// A scenario from TOML text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(Scenario {
            file: ScenarioFile::parse(text, Path::new("<string>")).map_err(world_err)?,
            path: None,
        })
    }

    /// The resolved TOML (what a run writes to `scenario.toml`).
    fn to_toml(&self) -> String {
        self.file.to_toml()
    }

    /// Check every constraint (raises `ScenarioError`); returns the warnings the command line
    /// would print.
    fn validate(&self) -> PyResult<Vec<String>> {
        Ok(self.validated()?.warnings())
    }

    /// A field by dotted path, e.g. `sc.get("controller.gamma")`.
    fn get<'py>(&self, py: Python<'py>, field: &str) -> PyResult<Bound<'py, PyAny>> {
        let t = self.table();
        let mut at = &t;
        for part in field.split('.') {
            at = at.get(part).ok_or_else(|| {
                pyo3::exceptions::PyKeyError::new_err(format!(
                    "scenario has no field `{field}` (no `{part}`)"
                ))
            })?;
        }
        toml_to_py(py, at)
    }

    /// Set a field by dotted path, e.g. `sc.set("controller.gamma", 4.0)`. A name the scenario
    /// format does not have, or a value of the wrong type, raises `ScenarioError` at once;
    /// constraints between fields are checked by `validate()` (and every run).
    fn set(&mut self, py: Python<'_>, field: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let new = py_to_toml(value)?;
        let shown = value.repr()?.to_string();
        let mut t = self.table();
        let parts: Vec<&str> = field.split('.').collect();
        let mut at = &mut t;
        for (k, part) in parts.iter().enumerate() {
            let table = at.as_table_mut().ok_or_else(|| {
                scenario_error(
                    py,
                    &format!("scenario: {field} = {shown} names a field inside a value"),
                    field,
                    &shown,
                    &format!("`{}` is not a table", parts[..k].join(".")),
                    self.path.as_deref(),
                )
            })?;
            if k + 1 == parts.len() {
                table.insert(part.to_string(), new);
                break;
            }
            at = table
                .entry(part.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()));
        }
        let file: ScenarioFile = t.try_into().map_err(|e: toml::de::Error| {
            let why = e.message().trim().to_string();
            scenario_error(
                py,
                &format!("scenario: {field} = {shown} is rejected: {why}"),
                field,
                &shown,
                &why,
                self.path.as_deref(),
            )
        })?;
        self.file = file;
        Ok(())
    }

    #[getter]
    fn name(&self) -> String {
        self.file.name.clone()
    }
    #[setter]
    fn set_name(&mut self, v: String) {
        self.file.name = v;
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.file.seed
    }
    #[setter]
    fn set_seed(&mut self, v: u64) {
        self.file.seed = v;
    }
    #[getter]
    fn steps(&self) -> u64 {
        self.file.steps
    }
    #[setter]
    fn set_steps(&mut self, v: u64) {
        self.file.steps = v;
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.file.dt
    }
    #[setter]
    fn set_dt(&mut self, v: f64) {
        self.file.dt = v;
    }
    #[getter]
    fn comm_radius(&self) -> f64 {
        self.file.comm_radius
    }
    #[setter]
    fn set_comm_radius(&mut self, v: f64) {
        self.file.comm_radius = v;
    }
    /// Group sizes, lowest group first (`[groups] sizes`).
    #[getter]
    fn groups(&self) -> Vec<u32> {
        self.file.groups.sizes.clone()
    }
    #[setter]
    fn set_groups(&mut self, v: Vec<u32>) {
        self.file.groups.sizes = v;
    }
    /// `[record] every` (0: about 2,000 recorded ticks, fewer past 1,000 robots).
    #[getter]
    fn record_every(&self) -> u64 {
        self.file.record.every
    }
    #[setter]
    fn set_record_every(&mut self, v: u64) {
        self.file.record.every = v;
    }
    /// The controller kind (`[controller] kind`).
    #[getter]
    fn controller(&self) -> PyResult<String> {
        let t = self.table();
        Ok(t.get("controller")
            .and_then(|c| c.get("kind"))
            .and_then(|k| k.as_str())
            .unwrap_or("")
            .to_string())
    }
    #[getter]
    fn robots(&self) -> u64 {
        self.file.groups.sizes.iter().map(|&s| s as u64).sum()
    }
    /// The file it was loaded from, if any.
    #[getter]
    fn path(&self) -> Option<String> {
        self.path.as_ref().map(|p| p.display().to_string())
    }

    fn copy(&self) -> Self {
        self.clone()
    }

    fn __repr__(&self) -> PyResult<String> {
        Ok(format!(
            "Scenario(name={:?}, controller={:?}, groups={:?}, seed={}, steps={}, dt={})",
            self.file.name,
            self.controller()?,
            self.file.groups.sizes,
            self.file.seed,
            self.file.steps,
            self.file.dt
        ))
    }
}

/// The scenario of a run: `steps` and `record_every` as the command line's flags.
fn run_scenario(
    sc: &Scenario,
    steps: Option<u64>,
    record_every: Option<u64>,
) -> PyResult<Validated> {
    let mut sc = sc.clone();
    if let Some(s) = steps {
        sc.file.steps = s;
    }
    if let Some(k) = record_every {
        if k == 0 {
            return Err(world_err(WorldError::invalid(
                "record_every",
                0,
                "must be at least 1",
            )));
        }
        sc.file.record.every = k;
    }
    sc.validated()
}

// ---------------------------------------------------------------------------------------------
// sim(): the `swarmseg sim` loop into a run directory

/// Every this many ticks a long run takes the GIL back for a moment to see Ctrl-C.
const SIGNAL_CHECK_TICKS: u64 = 1000;

/// Run `scenario` to its end into the run directory `out` exactly as `swarmseg sim --out`
/// (the same `AnySim`, `Recorder` and `Summary`), with the GIL released. Ctrl-C ends the run
/// as the command line's does (`interrupted: true` in summary.json) and raises
/// KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (scenario, out, steps=None, record_every=None, force=false))]
fn sim_to_dir(
    py: Python<'_>,
    scenario: &Scenario,
    out: PathBuf,
    steps: Option<u64>,
    record_every: Option<u64>,
    force: bool,
) -> PyResult<()> {
    let sc = run_scenario(scenario, steps, record_every)?;
    let interrupt: Mutex<Option<PyErr>> = Mutex::new(None);
    py.detach(|| -> PyResult<()> {
        claim_run_dir(&out, force).map_err(world_err)?;
        let mut rec = Recorder::for_scenario(&out, &sc).map_err(world_err)?;
        let mut sim = AnySim::new(sc);
        let t0 = Instant::now();
        let mut interrupted = false;
        while !sim.is_done() {
            sim.step(Some(&mut rec)).map_err(world_err)?;
            if sim.tick() % SIGNAL_CHECK_TICKS == 0
                && let Err(e) = Python::attach(|py| py.check_signals())
            {
                *interrupt.lock().unwrap() = Some(e);
                interrupted = true;
                break;
            }
        }
        let summary = sim.summary("sim", t0.elapsed().as_secs_f64(), interrupted);
        rec.finish(&summary).map_err(world_err)
    })?;
    match interrupt.into_inner().unwrap() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

// ---------------------------------------------------------------------------------------------
// Reading a run directory

fn io_err(path: &Path, e: std::io::Error) -> PyErr {
    PyOSError::new_err(format!("cannot read {}: {e}", path.display()))
}

fn csv_err(path: &Path, line: usize, what: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{}:{line}: {what}", path.display()))
}

/// A CSV of numbers: header and columns (every value as f64; "NaN" and "inf" parse).
fn read_csv(path: &Path) -> PyResult<(Vec<String>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| csv_err(path, 1, "empty file (no header)"))?
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
    for (k, l) in lines.enumerate() {
        if l.is_empty() {
            continue;
        }
        let mut n = 0;
        for (c, f) in l.split(',').enumerate() {
            if c >= header.len() {
                return Err(csv_err(path, k + 2, "more fields than the header"));
            }
            let v = f.parse::<f64>().map_err(|_| {
                csv_err(
                    path,
                    k + 2,
                    format!("column `{}`: `{f}` is not a number", header[c]),
                )
            })?;
            cols[c].push(v);
            n += 1;
        }
        if n != header.len() {
            return Err(csv_err(
                path,
                k + 2,
                format!("{n} fields, the header has {}", header.len()),
            ));
        }
    }
    Ok((header, cols))
}

/// A parquet table of numbers (`trajectory.parquet`, `metrics.parquet`): header and columns,
/// every value as f64, as [`read_csv`] gives them.
fn read_parquet(path: &Path) -> PyResult<(Vec<String>, Vec<Vec<f64>>)> {
    let err = |e: swarmseg_world::columnar::ReadError| PyValueError::new_err(e.to_string());
    let r = swarmseg_world::columnar::TableReader::open(path).map_err(err)?;
    let header = r.columns().to_vec();
    let mut cols = Vec::with_capacity(header.len());
    for c in 0..header.len() {
        let mut v = Vec::with_capacity(r.rows() as usize);
        for g in 0..r.row_groups() {
            v.extend(r.read_f64(g, c).map_err(err)?);
        }
        cols.push(v);
    }
    Ok((header, cols))
}

/// Everything of a run directory as numpy arrays and texts (the `Run` class of
/// python/swarmseg builds on it). The tables are `trajectory.csv` and `metrics.csv`, or
/// `trajectory.parquet` and `metrics.parquet` of a run recorded with `--format parquet`.
#[pyfunction]
fn read_run<'py>(py: Python<'py>, dir: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let csv = dir.join("trajectory.csv");
    let parquet = !csv.exists() && dir.join("trajectory.parquet").exists();
    let (tp, mp) = if parquet {
        (dir.join("trajectory.parquet"), dir.join("metrics.parquet"))
    } else {
        (csv, dir.join("metrics.csv"))
    };
    if !tp.exists() {
        return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
            "{} is not a run directory: it has no trajectory.csv (nor trajectory.parquet)",
            dir.display()
        )));
    }
    let summary = std::fs::read_to_string(dir.join("summary.json")).ok();
    let scenario = std::fs::read_to_string(dir.join("scenario.toml")).ok();
    let read = if parquet { read_parquet } else { read_csv };
    let (header, cols, mheader, mcols) = py.detach(|| -> PyResult<_> {
        let (h, c) = read(&tp)?;
        let (mh, mc) = if mp.exists() {
            read(&mp)?
        } else {
            (Vec::new(), Vec::new())
        };
        Ok((h, c, mh, mc))
    })?;
    // a CSV's errors name the line (the header is line 1), a parquet file's the row
    let row_err = |row: Option<usize>, what: String| match (parquet, row) {
        (false, row) => csv_err(&tp, row.map_or(1, |r| r + 2), what),
        (true, None) => PyValueError::new_err(format!("{}: {what}", tp.display())),
        (true, Some(r)) => PyValueError::new_err(format!("{}: row {r}: {what}", tp.display())),
    };
    let col = |name: &str| -> PyResult<usize> {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| row_err(None, format!("no column `{name}`")))
    };
    let (ct, ctime, cr, cg) = (col("tick")?, col("time")?, col("robot")?, col("group")?);
    let pos_cols = [col("x")?, col("y")?, col("z")?];
    let vel_cols = [col("vx")?, col("vy")?, col("vz")?];
    // the controller's columns follow the fixed ones
    let fixed = swarmseg_world::recorder::TRAJECTORY_HEADER
        .split(',')
        .count();
    let extra: Vec<usize> = (fixed.min(header.len())..header.len()).collect();
    let rows = cols[ct].len();
    // ticks in file order; each row's frame index
    let mut ticks: Vec<i64> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    let mut frame = Vec::with_capacity(rows);
    for r in 0..rows {
        let t = cols[ct][r] as i64;
        if ticks.last() != Some(&t) {
            if ticks.last().is_some_and(|&l| t < l) {
                return Err(row_err(
                    Some(r),
                    format!("tick {t} after a later tick: rows must be in tick order"),
                ));
            }
            ticks.push(t);
            times.push(cols[ctime][r]);
        }
        frame.push(ticks.len() - 1);
    }
    let max_robot = cols[cr].iter().fold(-1.0f64, |m, &r| m.max(r));
    let from_summary = summary
        .as_deref()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(s).ok())
        .and_then(|v| v.get("robots").and_then(|r| r.as_u64()))
        .unwrap_or(0) as usize;
    let n = ((max_robot + 1.0) as usize).max(from_summary);
    let nt = ticks.len();
    let mut positions = vec![f64::NAN; nt * n * 3];
    let mut velocities = vec![f64::NAN; nt * n * 3];
    let mut groups = vec![-1i32; nt * n];
    let mut extras: Vec<Vec<f64>> = vec![vec![f64::NAN; nt * n]; extra.len()];
    for r in 0..rows {
        let robot = cols[cr][r];
        if !(robot >= 0.0 && robot.fract() == 0.0) {
            return Err(row_err(Some(r), format!("robot `{robot}` is not an id")));
        }
        let at = frame[r] * n + robot as usize;
        for d in 0..3 {
            positions[at * 3 + d] = cols[pos_cols[d]][r];
            velocities[at * 3 + d] = cols[vel_cols[d]][r];
        }
        groups[at] = cols[cg][r] as i32;
        for (e, &c) in extra.iter().enumerate() {
            extras[e][at] = cols[c][r];
        }
    }
    let d = PyDict::new(py);
    let arr3 = |v: Vec<f64>| Array3::from_shape_vec((nt, n, 3), v).expect("shape");
    d.set_item("ticks", Array1::from_vec(ticks).into_pyarray(py))?;
    d.set_item("time", Array1::from_vec(times).into_pyarray(py))?;
    d.set_item("positions", arr3(positions).into_pyarray(py))?;
    d.set_item("velocities", arr3(velocities).into_pyarray(py))?;
    d.set_item(
        "groups",
        Array2::from_shape_vec((nt, n), groups)
            .expect("shape")
            .into_pyarray(py),
    )?;
    let columns = PyDict::new(py);
    for (e, &c) in extra.iter().enumerate() {
        let v = std::mem::take(&mut extras[e]);
        columns.set_item(
            &header[c],
            Array2::from_shape_vec((nt, n), v)
                .expect("shape")
                .into_pyarray(py),
        )?;
    }
    d.set_item("columns", columns)?;
    let metrics = PyDict::new(py);
    for (h, c) in mheader.iter().zip(mcols) {
        if h == "tick" {
            let v: Vec<i64> = c.iter().map(|&x| x as i64).collect();
            metrics.set_item(h, Array1::from_vec(v).into_pyarray(py))?;
        } else {
            metrics.set_item(h, Array1::from_vec(c).into_pyarray(py))?;
        }
    }
    d.set_item("metrics", metrics)?;
    d.set_item("summary_json", summary)?;
    d.set_item("scenario_toml", scenario)?;
    d.set_item("format", if parquet { "parquet" } else { "csv" })?;
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// Controllers written in Python

/// What a Python controller broadcasts: a list of floats (its message on one channel). On the
/// wire it is tagged ([`PY_MSG_TAG`]), so that in a mixed swarm the bytes of a Rust
/// controller's message are rejected rather than read as floats by chance.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "PyMsgWire", into = "PyMsgWire")]
pub struct PyMsg(pub Vec<f64>);

/// The first bytes of every Python controller's message.
pub const PY_MSG_TAG: [u8; 4] = *b"pyms";

#[derive(serde::Serialize, serde::Deserialize)]
struct PyMsgWire {
    tag: [u8; 4],
    values: Vec<f64>,
}

impl TryFrom<PyMsgWire> for PyMsg {
    type Error = String;
    fn try_from(w: PyMsgWire) -> Result<Self, String> {
        if w.tag == PY_MSG_TAG {
            Ok(PyMsg(w.values))
        } else {
            Err(format!(
                "not a Python controller's message (tag {:?})",
                w.tag
            ))
        }
    }
}

impl From<PyMsg> for PyMsgWire {
    fn from(m: PyMsg) -> Self {
        PyMsgWire {
            tag: PY_MSG_TAG,
            values: m.0,
        }
    }
}

/// A robot's controller that calls a Python object's `step(obs)`. A Python exception is kept
/// in `error` (shared by the swarm) and the robot does nothing from then on; the driver raises
/// it after the tick.
pub struct PyController {
    obj: Py<PyAny>,
    error: Arc<Mutex<Option<PyErr>>>,
    /// A robot process stops at the first exception (serve catches the panic).
    panic_on_error: bool,
}

const CHANNELS: [(&str, Channel); 4] = [
    ("range", Channel::Range),
    ("topology", Channel::Topology),
    ("group", Channel::Group),
    ("global", Channel::Global),
];

fn channel_named(name: &str) -> PyResult<Channel> {
    CHANNELS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, c)| *c)
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "channel {name:?} is not one of range, topology, group, global"
            ))
        })
}

/// The `obs` dict a Python controller's `step` receives.
fn obs_dict<'py>(
    py: Python<'py>,
    ctx: &StepCtx<'_>,
    obs: &Observation<'_, PyMsg>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("tick", obs.tick)?;
    d.set_item("time", obs.time)?;
    d.set_item("dt", ctx.dt)?;
    d.set_item("robot", ctx.robot.0)?;
    d.set_item("group", ctx.group.0)?;
    let p = obs.state.position;
    let v = obs.state.velocity;
    d.set_item("position", PyTuple::new(py, [p.x, p.y, p.z])?)?;
    d.set_item("velocity", PyTuple::new(py, [v.x, v.y, v.z])?)?;
    let inbox = PyList::empty(py);
    for (del, m) in obs.inbox.iter() {
        inbox.append((del.from.0, del.channel.name(), m.0.clone()))?;
    }
    d.set_item("inbox", inbox)?;
    Ok(d)
}

fn vec3_of(v: &Bound<'_, PyAny>) -> PyResult<Vec3> {
    let a: Vec<f64> = v.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "a controller's acceleration must be 2 or 3 numbers, not {}",
            v.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })?;
    match a.as_slice() {
        [x, y] => Ok(Vec3::new(*x, *y, 0.0)),
        [x, y, z] => Ok(Vec3::new(*x, *y, *z)),
        _ => Err(PyValueError::new_err(format!(
            "a controller's acceleration must be 2 or 3 numbers, not {}",
            a.len()
        ))),
    }
}

/// Read `step`'s return value into `out`: `accel`, or `(accel, message)` with `message` a list
/// of floats broadcast on the range channel, a `{channel: list}` dict, or None.
fn read_action(r: &Bound<'_, PyAny>, out: &mut Action<PyMsg>) -> PyResult<()> {
    let pair = r
        .cast::<PyTuple>()
        .ok()
        .filter(|t| t.len() == 2 && t.get_item(0).is_ok_and(|a| a.extract::<f64>().is_err()));
    let (accel, msg) = match pair {
        Some(t) => (t.get_item(0)?, Some(t.get_item(1)?)),
        None => (r.clone(), None),
    };
    out.accel = vec3_of(&accel)?;
    match msg {
        None => {}
        Some(m) if m.is_none() => {}
        Some(m) => {
            if let Ok(d) = m.cast::<PyDict>() {
                for (k, v) in d.iter() {
                    let ch = channel_named(&k.extract::<String>()?)?;
                    out.broadcast(ch, PyMsg(v.extract()?));
                }
            } else {
                let v: Vec<f64> = m.extract().map_err(|_| {
                    PyValueError::new_err(
                        "a controller's message must be a list of floats or a {channel: list} dict",
                    )
                })?;
                out.broadcast(Channel::Range, PyMsg(v));
            }
        }
    }
    Ok(())
}

impl Controller for PyController {
    type Msg = PyMsg;
    const COLUMNS: &'static [&'static str] = &[];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, PyMsg>,
        out: &mut Action<PyMsg>,
    ) {
        if self.error.lock().unwrap().is_some() {
            return;
        }
        let result = Python::attach(|py| -> PyResult<()> {
            let o = obs_dict(py, ctx, obs)?;
            let r = self.obj.bind(py).call_method1("step", (o,))?;
            read_action(&r, out)
        });
        if let Err(e) = result {
            out.clear();
            *self.error.lock().unwrap() = Some(e);
            if self.panic_on_error {
                // unwinds to serve_robot, which raises the stored exception
                std::panic::panic_any(PythonRaised);
            }
        }
    }
}

/// The panic payload that ends a robot process's loop when its controller raised.
struct PythonRaised;

/// Robot `robot`'s Python controller: `controller(robot, group)` when it is a class or a
/// callable without `step` (a factory), otherwise `controller` itself.
fn controller_for(
    py: Python<'_>,
    controller: &Bound<'_, PyAny>,
    robot: u32,
    group: u16,
) -> PyResult<Py<PyAny>> {
    let factory =
        controller.is_instance_of::<pyo3::types::PyType>() || !controller.hasattr("step")?;
    if !factory {
        Ok(controller.clone().unbind())
    } else if controller.is_callable() {
        let c = controller.call1((robot, group))?;
        if !c.hasattr("step")? {
            return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                "the controller factory returned {} for robot {robot}, which has no step(obs)",
                c.repr()?
            )));
        }
        Ok(c.unbind())
    } else {
        let _ = py;
        Err(pyo3::exceptions::PyTypeError::new_err(
            "a controller is an object with step(obs) or a factory controller(robot, group)",
        ))
    }
}

fn py_brain(
    py: Python<'_>,
    controller: &Bound<'_, PyAny>,
    seed: u64,
    robot: u32,
    group: u16,
    error: &Arc<Mutex<Option<PyErr>>>,
    panic_on_error: bool,
) -> PyResult<RobotBrain<PyController>> {
    Ok(RobotBrain {
        controller: PyController {
            obj: controller_for(py, controller, robot, group)?,
            error: error.clone(),
            panic_on_error,
        },
        rng: robot_rng(seed, robot, Purpose::Controller),
        robot: RobotId(robot),
        group: GroupId(group),
    })
}

// ---------------------------------------------------------------------------------------------
// Sim: stepping from Python

enum Driver {
    /// The scenario's own controller kind.
    Native(AnySim),
    /// Every robot runs a Python controller.
    Python {
        engine: Box<Engine<PyMsg>>,
        brains: Vec<RobotBrain<PyController>>,
        error: Arc<Mutex<Option<PyErr>>>,
    },
}

struct SimState {
    driver: Driver,
    recorder: Option<Recorder>,
    out: Option<PathBuf>,
    wall: f64,
    last: Option<TickMetrics>,
    /// A Python controller raised: the sim stops here.
    failed: bool,
}

impl SimState {
    fn is_done(&self) -> bool {
        match &self.driver {
            Driver::Native(s) => s.is_done(),
            Driver::Python { engine, .. } => engine.is_done(),
        }
    }
    fn tick(&self) -> u64 {
        match &self.driver {
            Driver::Native(s) => s.tick(),
            Driver::Python { engine, .. } => engine.tick(),
        }
    }
    fn summary(&self, interrupted: bool) -> Summary {
        match &self.driver {
            Driver::Native(s) => s.summary("sim", self.wall, interrupted),
            Driver::Python { engine, .. } => {
                Summary::from_engine(engine, "sim", self.wall, interrupted)
            }
        }
    }
}

/// A simulation stepped from Python: `step(n)`, `state()`, `metrics()`, `summary()`, and with
/// `out=` a run directory that `finish()` completes.
#[pyclass(module = "swarmseg._native")]
pub struct Sim {
    state: Mutex<SimState>,
}

fn json_loads<'py>(py: Python<'py>, s: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (s,))
}

fn metrics_dict<'py>(py: Python<'py>, m: &TickMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("tick", m.tick)?;
    d.set_item("time", m.time)?;
    d.set_item("segregation_error", m.segregation.value())?;
    d.set_item("wrong_pairs", m.segregation.wrong_pairs)?;
    d.set_item("cross_pairs", m.segregation.cross_pairs)?;
    d.set_item("information_fraction", m.information_fraction)?;
    d.set_item("alive", m.alive)?;
    d.set_item("collisions", m.collisions)?;
    d.set_item("sent", m.traffic.sent)?;
    d.set_item("delivered", m.traffic.delivered)?;
    Ok(d)
}

impl Sim {
    /// The state, or an error while another call holds it (a controller calling back into its
    /// own Sim, or another thread): never a deadlock.
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, SimState>> {
        match self.state.try_lock() {
            Ok(g) => Ok(g),
            Err(std::sync::TryLockError::Poisoned(p)) => Ok(p.into_inner()),
            Err(std::sync::TryLockError::WouldBlock) => Err(PyRuntimeError::new_err(
                "this Sim is busy: it is being stepped (by a controller calling back into it, or another thread)",
            )),
        }
    }
}

#[pymethods]
impl Sim {
    /// `Sim(scenario)` runs the scenario's controller; `Sim(scenario, controller=obj)` runs a
    /// Python controller on every robot (an object with `step(obs)`, or a factory
    /// `controller(robot, group)` returning one per robot). `out=` records a run directory.
    #[new]
    #[pyo3(signature = (scenario, controller=None, out=None, steps=None, record_every=None, force=false))]
    fn new(
        py: Python<'_>,
        scenario: &Scenario,
        controller: Option<&Bound<'_, PyAny>>,
        out: Option<PathBuf>,
        steps: Option<u64>,
        record_every: Option<u64>,
        force: bool,
    ) -> PyResult<Self> {
        let sc = run_scenario(scenario, steps, record_every)?;
        let recorder = match &out {
            Some(dir) => {
                claim_run_dir(dir, force).map_err(world_err)?;
                Some(Recorder::for_scenario(dir, &sc).map_err(world_err)?)
            }
            None => None,
        };
        let driver = match controller {
            None => Driver::Native(AnySim::new(sc)),
            Some(c) => {
                let error = Arc::new(Mutex::new(None));
                let brains = (0..sc.groups.len())
                    .map(|i| py_brain(py, c, sc.seed, i as u32, sc.groups[i].0, &error, false))
                    .collect::<PyResult<Vec<_>>>()?;
                // one thread, robot-id order: Python controllers may share state (one object
                // for every robot), so the order of their calls is part of the run's bits
                let mut engine = Box::new(Engine::new(sc));
                engine.set_parallel(swarmseg_world::parallel::Parallel::Off);
                Driver::Python {
                    engine,
                    brains,
                    error,
                }
            }
        };
        Ok(Sim {
            state: Mutex::new(SimState {
                driver,
                recorder,
                out,
                wall: 0.0,
                last: None,
                failed: false,
            }),
        })
    }

    /// Run `n` ticks (fewer if the run ends first); returns the ticks run. With the scenario's
    /// own controller the GIL is released meanwhile.
    #[pyo3(signature = (n=1))]
    fn step(&self, py: Python<'_>, n: u64) -> PyResult<u64> {
        let mut guard = self.lock()?;
        let st = &mut *guard;
        if st.failed {
            return Err(PyRuntimeError::new_err(
                "this Sim stopped when its Python controller raised",
            ));
        }
        let t0 = Instant::now();
        let mut ran = 0;
        let result: PyResult<()> = match &mut st.driver {
            Driver::Native(sim) => {
                let rec = &mut st.recorder;
                let last = &mut st.last;
                py.detach(|| -> PyResult<()> {
                    while ran < n && !sim.is_done() {
                        *last = Some(sim.step(rec.as_mut()).map_err(world_err)?);
                        ran += 1;
                        // Ctrl-C stops a long step(n) between two ticks
                        if ran % SIGNAL_CHECK_TICKS == 0 {
                            Python::attach(|py| py.check_signals())?;
                        }
                    }
                    Ok(())
                })
            }
            Driver::Python {
                engine,
                brains,
                error,
            } => {
                let mut r = Ok(());
                while ran < n && !engine.is_done() {
                    match step_brains(engine, brains, st.recorder.as_mut()) {
                        Ok(m) => st.last = Some(m),
                        Err(e) => {
                            r = Err(world_err(e));
                            break;
                        }
                    }
                    ran += 1;
                    if let Some(e) = error.lock().unwrap().take() {
                        st.failed = true;
                        r = Err(e);
                        break;
                    }
                }
                r
            }
        };
        st.wall += t0.elapsed().as_secs_f64();
        result.map(|()| ran)
    }

    /// Ticks run so far.
    #[getter]
    fn tick(&self) -> PyResult<u64> {
        Ok(self.lock()?.tick())
    }

    /// The run has reached its `steps` (or diverged).
    #[getter]
    fn done(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_done())
    }

    /// The swarm now: `positions`, `velocities` ([robots, 3]), `groups`, `alive`, `tick`,
    /// `time`.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let st = self.lock()?;
        let (states, groups, alive, tick, time) = match &st.driver {
            Driver::Native(s) => (s.states(), s.groups(), s.alive(), s.tick(), s.time()),
            Driver::Python { engine, .. } => (
                engine.states(),
                engine.groups(),
                engine.alive(),
                engine.tick(),
                engine.time(),
            ),
        };
        let n = states.len();
        let mut p = Vec::with_capacity(n * 3);
        let mut v = Vec::with_capacity(n * 3);
        for s in states {
            p.extend([s.position.x, s.position.y, s.position.z]);
            v.extend([s.velocity.x, s.velocity.y, s.velocity.z]);
        }
        let d = PyDict::new(py);
        d.set_item("tick", tick)?;
        d.set_item("time", time)?;
        d.set_item(
            "positions",
            Array2::from_shape_vec((n, 3), p)
                .expect("shape")
                .into_pyarray(py),
        )?;
        d.set_item(
            "velocities",
            Array2::from_shape_vec((n, 3), v)
                .expect("shape")
                .into_pyarray(py),
        )?;
        d.set_item("groups", Array1::from_vec(groups.to_vec()).into_pyarray(py))?;
        d.set_item("alive", Array1::from_vec(alive.to_vec()).into_pyarray(py))?;
        Ok(d)
    }

    /// The last tick's metrics (None before the first tick).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let st = self.lock()?;
        st.last.as_ref().map(|m| metrics_dict(py, m)).transpose()
    }

    /// The `summary.json` dict of the ticks run so far.
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let st = self.lock()?;
        let s = serde_json::to_string(&st.summary(false)).expect("a summary serialises");
        json_loads(py, &s)
    }

    /// With `out=`: write summary.json (interrupted when the run has not reached its end) and
    /// return the run directory's path; nothing more is recorded afterwards.
    fn finish(&self) -> PyResult<Option<String>> {
        let mut st = self.lock()?;
        let interrupted = !st.is_done();
        let summary = st.summary(interrupted);
        match st.recorder.take() {
            Some(rec) => {
                rec.finish(&summary).map_err(world_err)?;
                Ok(st.out.as_ref().map(|p| p.display().to_string()))
            }
            None => Ok(None),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// A robot process

/// Be robot `robot` of the live run `run_id` with a Python controller: connect through
/// `RobotLink` and answer the world's observations until it says stop (or disappears). A
/// Python exception in the controller ends the robot and is raised here.
#[pyfunction]
fn serve_robot(
    py: Python<'_>,
    controller: &Bound<'_, PyAny>,
    run_id: &str,
    robot: u32,
) -> PyResult<()> {
    let ipc = |e: swarmseg_ipc::IpcError| PyRuntimeError::new_err(format!("robot {robot}: {e}"));
    let info = swarmseg_ipc::registry::RunInfo::load(run_id).map_err(ipc)?;
    let path = info.run_dir.join("scenario.toml");
    let sc = ScenarioFile::load(&path)
        .and_then(|f| f.validate())
        .map_err(world_err)?;
    if robot as usize >= sc.groups.len() {
        return Err(PyValueError::new_err(format!(
            "robot {robot} does not exist: the scenario has {} robots",
            sc.groups.len()
        )));
    }
    let error = Arc::new(Mutex::new(None));
    let mut brain = py_brain(
        py,
        controller,
        sc.seed,
        robot,
        sc.groups[robot as usize].0,
        &error,
        true,
    )?;
    let mut link = swarmseg_ipc::robot::RobotLink::connect(run_id, robot).map_err(ipc)?;
    let dt = sc.dt;
    // the GIL stays held (the link's iceoryx2 ports may not change threads, which is what
    // releasing it would allow); a robot process runs no other Python thread
    // the controller's exception unwinds as PythonRaised: no panic message for it
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !info.payload().is::<PythonRaised>() {
            prev(info);
        }
    }));
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        swarmseg_ipc::robot::run_robot(&mut link, &mut brain, dt)
    }));
    let _ = std::panic::take_hook();
    if let Some(e) = error.lock().unwrap().take() {
        return Err(e);
    }
    match ran {
        Ok(Ok(_stats)) => Ok(()),
        Ok(Err(e)) => Err(ipc(e)),
        Err(_) => Err(PyRuntimeError::new_err(format!(
            "robot {robot}: the robot loop panicked"
        ))),
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scenario>()?;
    m.add_class::<Sim>()?;
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add_function(wrap_pyfunction!(sim_to_dir, m)?)?;
    m.add_function(wrap_pyfunction!(read_run, m)?)?;
    m.add_function(wrap_pyfunction!(serve_robot, m)?)?;
    m.add(
        "DEFAULT_SCENARIO",
        swarmseg_world::scenario::DEFAULT_SCENARIO,
    )?;
    Ok(())
}
