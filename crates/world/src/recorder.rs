//! The run directory (ARCHITECTURE.md, "A run directory"): `scenario.toml`, `trajectory.csv`,
//! `metrics.csv` and `summary.json`; with `[record] format = "parquet"` (`--format parquet`)
//! `trajectory.parquet` and `metrics.parquet` instead of the CSVs, the same columns
//! ([`crate::columnar`]).
//!
//! The directory is claimed before anything runs: an existing run is never overwritten unless
//! the caller passes `force`. `scenario.toml` is written first and the CSVs are flushed as the
//! run goes, so an interrupted run leaves a readable directory; `summary.json` is written last
//! (with `interrupted: true` after Ctrl-C). Floats are written with Rust's shortest round-trip
//! formatting, so equal files mean equal bits. The rows are formatted and written by a thread
//! of the recorder's own, in batches, in order ([`Recorder`]; docs/architecture.md).

use crate::WorldError;
use crate::columnar::{Kind, TableWriter};
use crate::engine::TickMetrics;
use crate::scenario::RecordFormat;
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use swarmseg_control::Action;
use swarmseg_core::dynamics::BodyState;

mod summary;
pub use summary::{FailedRobot, Summary, write_summary};

/// Robots per chunk of a tick's CSV trajectory rows ([`Recorder::trajectory_rows`]): ~100 KB
/// of text, one write each.
const ROW_CHUNK: usize = 1024;

/// The fixed leading columns of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str = "tick,time,robot,group,x,y,z,vx,vy,vz";
/// The columns of `metrics.csv`.
pub const METRICS_HEADER: &str = "tick,time,segregation_error,wrong_pairs,cross_pairs,uniformity_error,min_distance,information_fraction,sent,delivered,alive,dropped_range,dropped_loss,dropped_partition,dropped_overflow,delayed,duplicated,collisions,hull_overlap,disc_overlap";

fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> WorldError + '_ {
    move |error| WorldError::Write {
        path: path.to_path_buf(),
        error,
    }
}

/// The types of `trajectory.parquet`'s fixed columns, in [`TRAJECTORY_HEADER`] order (the
/// controller's columns that follow are DOUBLE).
pub const TRAJECTORY_KINDS: [Kind; 10] = [
    Kind::Int64,
    Kind::Double,
    Kind::Int32,
    Kind::Int32,
    Kind::Double,
    Kind::Double,
    Kind::Double,
    Kind::Double,
    Kind::Double,
    Kind::Double,
];

/// The types of `metrics.parquet`'s columns, in [`METRICS_HEADER`] order (the controller's
/// `mean_<column>` columns that follow are DOUBLE).
pub const METRICS_KINDS: [Kind; 20] = {
    use Kind::{Double as F, Int64 as I};
    [I, F, F, I, I, F, F, F, I, I, I, I, I, I, I, I, I, I, F, F]
};

/// Claim `dir` for a new run: create it, or refuse if it already holds a run.
pub fn claim_run_dir(dir: &Path, force: bool) -> Result<(), WorldError> {
    let holds_run = [
        "summary.json",
        "scenario.toml",
        "trajectory.csv",
        "trajectory.parquet",
    ]
    .iter()
    .any(|f| dir.join(f).exists());
    if holds_run && !force {
        return Err(WorldError::RunExists(dir.to_path_buf()));
    }
    std::fs::create_dir_all(dir).map_err(write_err(dir))?;
    if force {
        for f in [
            "summary.json",
            "trajectory.csv",
            "metrics.csv",
            "trajectory.parquet",
            "metrics.parquet",
        ] {
            let _ = std::fs::remove_file(dir.join(f));
        }
    }
    Ok(())
}

/// Where the rows go.
enum Tables {
    Csv {
        trajectory: BufWriter<File>,
        metrics: BufWriter<File>,
        line: String,
        /// A tick's trajectory rows in chunks of [`ROW_CHUNK`] robots (formatted on the
        /// threads in a parallel tick), kept from tick to tick.
        chunks: Vec<String>,
    },
    /// Boxed: a writer is large, and there is one recorder per run.
    Parquet {
        trajectory: Box<TableWriter>,
        metrics: Box<TableWriter>,
    },
}

/// The files of a run and what writes their rows, on the recorder's writer thread.
struct Sink {
    /// The trajectory and metrics files, for the errors.
    trajectory_path: PathBuf,
    metrics_path: PathBuf,
    tables: Tables,
    columns: usize,
    /// `mean_<column>` metrics the controller kind asks for (after the fixed columns).
    extra: usize,
}

/// Recorded ticks' rows as numbers, on their way to the writer thread: handed over when
/// [`BATCH_ROWS`] trajectory rows or [`BATCH_METRICS`] metrics rows are in, or on a flush (a
/// hand-over costs the thread a wake-up, as dear as formatting a few hundred numbers here).
#[derive(Default)]
struct Batch {
    /// Each recorded tick: tick, time and its first trajectory row, in order.
    ticks: Vec<(u64, f64, usize)>,
    /// Format the CSV text in chunks on rayon's threads.
    parallel: bool,
    ids: Vec<u32>,
    groups: Vec<u16>,
    /// Per row: x, y, z, vx, vy, vz, then the controller's columns.
    values: Vec<f64>,
    metrics: Vec<MetricsRow>,
}

impl Batch {
    fn is_empty(&self) -> bool {
        self.ticks.is_empty() && self.metrics.is_empty()
    }

    fn clear(&mut self) {
        self.ticks.clear();
        self.ids.clear();
        self.groups.clear();
        self.values.clear();
        self.metrics.clear();
    }
}

const BATCH_ROWS: usize = 8192;
const BATCH_METRICS: usize = 512;

/// One metrics row.
struct MetricsRow {
    m: TickMetrics,
    uniformity: f64,
    min_distance: f64,
    overlap: Option<swarmseg_core::cluster::ClusterOverlap>,
}

enum Job {
    Batch(Batch),
    /// Flush the files, then answer.
    Flush(std::sync::mpsc::SyncSender<()>),
}

/// Batches in flight to the writer thread before a tick waits for it.
const JOBS_IN_FLIGHT: usize = 2;

/// The run directory's recorder. The rows are written by a thread of its own: a tick hands
/// over its numbers (a copy) and goes on while the thread formats and writes them, in order,
/// so the files are the same bytes as written in place. A write error stops the thread; the
/// next call (or [`Recorder::finish`]) returns it. [`Recorder::flush`] waits until everything
/// handed over is in the files; dropping the recorder (an error or a panic that unwinds)
/// writes what was handed over and closes the files.
pub struct Recorder {
    dir: PathBuf,
    columns: usize,
    jobs: Option<std::sync::mpsc::SyncSender<Job>>,
    /// The batch being filled.
    batch: Batch,
    /// Batches handed back by the thread, for reuse.
    spare: std::sync::mpsc::Receiver<Batch>,
    thread: Option<std::thread::JoinHandle<Result<(), WorldError>>>,
    /// Set by the thread when a write failed (it then drops what comes).
    broken: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Sink {
    /// The writer thread: each job in order until the recorder hangs up, then the files
    /// flushed and closed; the first error ends the writing (later jobs are dropped, flushes
    /// still answered).
    fn run(
        mut self,
        jobs: std::sync::mpsc::Receiver<Job>,
        spare: std::sync::mpsc::Sender<Batch>,
        broken: &std::sync::atomic::AtomicBool,
    ) -> Result<(), WorldError> {
        let mut result = Ok(());
        for job in jobs {
            let done = match job {
                Job::Flush(ack) => {
                    let r = if result.is_ok() { self.flush() } else { Ok(()) };
                    let _ = ack.send(());
                    r
                }
                _ if result.is_err() => Ok(()),
                Job::Batch(mut batch) => {
                    let r = self.write(&batch);
                    batch.clear();
                    let _ = spare.send(batch);
                    r
                }
            };
            if let Err(e) = done {
                broken.store(true, std::sync::atomic::Ordering::Release);
                result = Err(e);
            }
        }
        result?;
        self.close()
    }
}

impl Recorder {
    /// Open the recorder for `scenario` in a claimed run directory: its resolved
    /// `scenario.toml`, its controller's trajectory columns and its extra metric columns, in
    /// the format of its `[record]` table.
    pub fn for_scenario(dir: &Path, scenario: &crate::Scenario) -> Result<Self, WorldError> {
        let info = scenario.controller.info();
        Self::open(
            dir,
            &scenario.file.to_toml(),
            info.columns,
            info.metric_columns,
            scenario.file.record.format,
        )
    }

    /// Open the recorder in a claimed run directory and write `scenario.toml`: CSVs without
    /// extra metric columns ([`Recorder::for_scenario`] adds the controller kind's).
    pub fn create(dir: &Path, scenario_toml: &str, columns: &[&str]) -> Result<Self, WorldError> {
        Self::open(dir, scenario_toml, columns, &[], RecordFormat::Csv)
    }

    /// Open the recorder: `scenario.toml`, then the trajectory file with the fixed columns
    /// and `columns`, the metrics file with the fixed columns and `mean_<metric_columns>`.
    pub fn open(
        dir: &Path,
        scenario_toml: &str,
        columns: &[&str],
        metric_columns: &[&str],
        format: RecordFormat,
    ) -> Result<Self, WorldError> {
        let sc = dir.join("scenario.toml");
        std::fs::write(&sc, scenario_toml).map_err(write_err(&sc))?;
        let [tname, mname] = format.files();
        let tp = dir.join(tname);
        let mp = dir.join(mname);
        let mean: Vec<String> = metric_columns.iter().map(|c| format!("mean_{c}")).collect();
        let tables = match format {
            RecordFormat::Csv => {
                let mut trajectory =
                    BufWriter::with_capacity(1 << 16, File::create(&tp).map_err(write_err(&tp))?);
                let mut header = TRAJECTORY_HEADER.to_string();
                for c in columns {
                    header.push(',');
                    header.push_str(c);
                }
                writeln!(trajectory, "{header}").map_err(write_err(&tp))?;
                let mut metrics = BufWriter::new(File::create(&mp).map_err(write_err(&mp))?);
                let mut header = METRICS_HEADER.to_string();
                for c in &mean {
                    let _ = write!(header, ",{c}");
                }
                writeln!(metrics, "{header}").map_err(write_err(&mp))?;
                Tables::Csv {
                    trajectory,
                    metrics,
                    line: String::new(),
                    chunks: Vec::new(),
                }
            }
            RecordFormat::Parquet => {
                let schema = |header: &str, kinds: &[Kind], extra: &[&str]| {
                    let mut s: Vec<(String, Kind)> = header
                        .split(',')
                        .map(str::to_string)
                        .zip(kinds.iter().copied())
                        .collect();
                    s.extend(extra.iter().map(|c| (c.to_string(), Kind::Double)));
                    s
                };
                let ts = schema(TRAJECTORY_HEADER, &TRAJECTORY_KINDS, columns);
                let mean: Vec<&str> = mean.iter().map(String::as_str).collect();
                let ms = schema(METRICS_HEADER, &METRICS_KINDS, &mean);
                Tables::Parquet {
                    trajectory: Box::new(TableWriter::create(&tp, "trajectory", &ts)?),
                    metrics: Box::new(TableWriter::create(&mp, "metrics", &ms)?),
                }
            }
        };
        let sink = Sink {
            trajectory_path: tp,
            metrics_path: mp,
            tables,
            columns: columns.len(),
            extra: metric_columns.len(),
        };
        let (jobs, inbox) = std::sync::mpsc::sync_channel(JOBS_IN_FLIGHT);
        let (give_back, spare) = std::sync::mpsc::channel();
        let broken = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = broken.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || sink.run(inbox, give_back, &flag))
            .map_err(write_err(dir))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            columns: columns.len(),
            jobs: Some(jobs),
            batch: Batch::default(),
            spare,
            thread: Some(thread),
            broken,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Tick `tick`'s trajectory rows, one per visible robot in id order, handed to the writer
    /// thread. `parallel`: the CSV text formatted in chunks of robots on rayon's threads (the
    /// same bytes; a recorded tick of 10,000 robots spent more time formatting floats than
    /// stepping).
    #[allow(clippy::too_many_arguments)]
    pub fn trajectory_rows<M>(
        &mut self,
        tick: u64,
        time: f64,
        states: &[BodyState],
        groups: &[u16],
        visible: &[bool],
        actions: &[Action<M>],
        parallel: bool,
    ) -> Result<(), WorldError> {
        let rows = &mut self.batch;
        rows.ticks.push((tick, time, rows.ids.len()));
        rows.parallel = parallel;
        for (i, s) in states.iter().enumerate() {
            if visible[i] {
                let (p, v) = (s.position, s.velocity);
                rows.ids.push(i as u32);
                rows.groups.push(groups[i]);
                rows.values
                    .extend_from_slice(&[p.x, p.y, p.z, v.x, v.y, v.z]);
                rows.values
                    .extend_from_slice(&actions[i].columns[..self.columns]);
            }
        }
        self.hand_over(false)
    }

    /// Tick `m`'s metrics row, handed to the writer thread.
    pub fn metrics_row(
        &mut self,
        m: &TickMetrics,
        uniformity: f64,
        min_distance: f64,
        overlap: Option<swarmseg_core::cluster::ClusterOverlap>,
    ) -> Result<(), WorldError> {
        self.batch.metrics.push(MetricsRow {
            m: *m,
            uniformity,
            min_distance,
            overlap,
        });
        self.hand_over(false)
    }

    /// The batch to the thread when full (or `now`, if it holds anything).
    fn hand_over(&mut self, now: bool) -> Result<(), WorldError> {
        let full = self.batch.ids.len() >= BATCH_ROWS || self.batch.metrics.len() >= BATCH_METRICS;
        if self.batch.is_empty() || !(now || full) {
            return self.check();
        }
        let next = self.spare.try_recv().unwrap_or_default();
        let batch = std::mem::replace(&mut self.batch, next);
        self.send(Job::Batch(batch))
    }

    /// Wait until every row handed over is in the files, flushed (a parquet file's row groups
    /// are written as they fill; its footer only by [`Recorder::finish`]).
    pub fn flush(&mut self) -> Result<(), WorldError> {
        self.hand_over(true)?;
        let (ack, done) = std::sync::mpsc::sync_channel(1);
        self.send(Job::Flush(ack))?;
        let _ = done.recv();
        self.check()
    }

    /// Write what was handed over, close the files, and write `summary.json`.
    pub fn finish(mut self, summary: &Summary) -> Result<(), WorldError> {
        self.hand_over(true)?;
        self.hang_up()?;
        write_summary(&self.dir, summary)
    }

    fn send(&mut self, job: Job) -> Result<(), WorldError> {
        self.check()?;
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok());
        if sent {
            Ok(())
        } else {
            self.hang_up().and(Err(self.gone()))
        }
    }

    /// The thread's error, once it has failed.
    fn check(&mut self) -> Result<(), WorldError> {
        if self.broken.load(std::sync::atomic::Ordering::Acquire) {
            self.hang_up()?;
            return Err(self.gone());
        }
        Ok(())
    }

    /// End the thread: it writes what it holds and closes the files; its result.
    fn hang_up(&mut self) -> Result<(), WorldError> {
        self.jobs = None;
        match self.thread.take().map(std::thread::JoinHandle::join) {
            None => Ok(()),
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(self.gone()),
        }
    }

    /// The error of a recorder whose thread has ended.
    fn gone(&self) -> WorldError {
        WorldError::Write {
            path: self.dir.clone(),
            error: std::io::Error::other("the recorder stopped after an earlier error"),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.hand_over(true);
        let _ = self.hang_up();
    }
}

impl Sink {
    /// A batch into the files: each tick's trajectory rows, then the metrics rows.
    fn write(&mut self, batch: &Batch) -> Result<(), WorldError> {
        for (k, &(tick, time, first)) in batch.ticks.iter().enumerate() {
            let end = batch.ticks.get(k + 1).map_or(batch.ids.len(), |t| t.2);
            self.trajectory_rows(batch, tick, time, first..end)?;
        }
        for row in &batch.metrics {
            self.metrics_row(row)?;
        }
        Ok(())
    }

    /// Tick `tick`'s trajectory rows (`rows` of the batch) into the file: as CSV text in
    /// chunks of [`ROW_CHUNK`] rows (on rayon's threads when the batch says so), or as parquet
    /// rows.
    fn trajectory_rows(
        &mut self,
        batch: &Batch,
        tick: u64,
        time: f64,
        rows: std::ops::Range<usize>,
    ) -> Result<(), WorldError> {
        let path = &self.trajectory_path;
        let stride = 6 + self.columns;
        let (first, n) = (rows.start, rows.len());
        // the batch's row `first + k`
        let row = |k: usize| {
            let k = first + k;
            (
                batch.ids[k],
                batch.groups[k],
                &batch.values[k * stride..(k + 1) * stride],
            )
        };
        match &mut self.tables {
            Tables::Csv {
                trajectory,
                line,
                chunks,
                ..
            } => {
                // "tick,time," is the same on every row of the tick
                line.clear();
                let _ = write!(line, "{tick},{time},");
                let prefix = line.as_str();
                let text = |range: std::ops::Range<usize>, out: &mut String| {
                    out.clear();
                    for k in range {
                        let (i, g, v) = row(k);
                        out.push_str(prefix);
                        let _ = write!(out, "{i},{g}");
                        for x in v {
                            let _ = write!(out, ",{x}");
                        }
                        out.push('\n');
                    }
                };
                chunks.resize_with(n.div_ceil(ROW_CHUNK), String::new);
                let range = |k: usize| k * ROW_CHUNK..((k + 1) * ROW_CHUNK).min(n);
                if batch.parallel && chunks.len() > 1 {
                    use rayon::prelude::*;
                    chunks
                        .par_iter_mut()
                        .enumerate()
                        .for_each(|(k, out)| text(range(k), out));
                } else {
                    for (k, out) in chunks.iter_mut().enumerate() {
                        text(range(k), out);
                    }
                }
                for out in chunks.iter() {
                    trajectory
                        .write_all(out.as_bytes())
                        .map_err(write_err(path))?;
                }
            }
            Tables::Parquet { trajectory: t, .. } => {
                for k in 0..n {
                    let (i, g, v) = row(k);
                    t.put_i64(0, tick as i64);
                    t.put_f64(1, time);
                    t.put_i32(2, i as i32);
                    t.put_i32(3, i32::from(g));
                    for (c, &x) in v.iter().enumerate() {
                        t.put_f64(4 + c, x);
                    }
                    t.end_row()?;
                }
            }
        }
        Ok(())
    }

    fn metrics_row(&mut self, row: &MetricsRow) -> Result<(), WorldError> {
        let MetricsRow {
            m,
            uniformity,
            min_distance,
            overlap,
        } = *row;
        let m = &m;
        let (hull, discs) = overlap.map_or((f64::NAN, f64::NAN), |o| {
            (o.hull.unwrap_or(f64::NAN), o.discs)
        });
        let t = &m.traffic;
        let path = &self.metrics_path;
        match &mut self.tables {
            Tables::Csv { metrics, line, .. } => {
                write!(
                    metrics,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    m.tick,
                    m.time,
                    m.segregation.value(),
                    m.segregation.wrong_pairs,
                    m.segregation.cross_pairs,
                    uniformity,
                    min_distance,
                    m.information_fraction,
                    t.sent,
                    t.delivered,
                    m.alive,
                    t.dropped_range,
                    t.dropped_loss,
                    t.dropped_partition,
                    t.dropped_overflow,
                    t.delayed,
                    t.duplicated,
                    m.collisions,
                    hull,
                    discs
                )
                .map_err(write_err(path))?;
                let l = &mut *line;
                l.clear();
                for v in &m.extra[..self.extra] {
                    let _ = write!(l, ",{v}");
                }
                l.push('\n');
                metrics.write_all(l.as_bytes()).map_err(write_err(path))
            }
            Tables::Parquet { metrics: w, .. } => {
                // METRICS_KINDS order: I F F I I F F F I×10 F F
                w.put_i64(0, m.tick as i64);
                w.put_f64(1, m.time);
                w.put_f64(2, m.segregation.value());
                w.put_i64(3, m.segregation.wrong_pairs as i64);
                w.put_i64(4, m.segregation.cross_pairs as i64);
                w.put_f64(5, uniformity);
                w.put_f64(6, min_distance);
                w.put_f64(7, m.information_fraction);
                let counts = [
                    t.sent,
                    t.delivered,
                    u64::from(m.alive),
                    t.dropped_range,
                    t.dropped_loss,
                    t.dropped_partition,
                    t.dropped_overflow,
                    t.delayed,
                    t.duplicated,
                    u64::from(m.collisions),
                ];
                for (k, c) in counts.into_iter().enumerate() {
                    w.put_i64(8 + k, c as i64);
                }
                w.put_f64(18, hull);
                w.put_f64(19, discs);
                for (k, &v) in m.extra[..self.extra].iter().enumerate() {
                    w.put_f64(METRICS_KINDS.len() + k, v);
                }
                w.end_row()
            }
        }
    }

    /// Flush the CSVs (a parquet file's row groups are written as they fill; its footer only
    /// by [`Sink::close`]).
    fn flush(&mut self) -> Result<(), WorldError> {
        match &mut self.tables {
            Tables::Csv {
                trajectory,
                metrics,
                ..
            } => {
                trajectory
                    .flush()
                    .map_err(write_err(&self.trajectory_path))?;
                metrics.flush().map_err(write_err(&self.metrics_path))
            }
            Tables::Parquet { .. } => Ok(()),
        }
    }

    /// Flush the CSVs, or close the parquet files.
    fn close(mut self) -> Result<(), WorldError> {
        self.flush()?;
        if let Tables::Parquet {
            trajectory,
            metrics,
        } = self.tables
        {
            trajectory.finish()?;
            metrics.finish()?;
        }
        Ok(())
    }
}
