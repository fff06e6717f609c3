//! Reading a run directory: `scenario.toml`, `trajectory.csv`, `metrics.csv`, `summary.json`;
//! or, for a run recorded with `--format parquet`, `trajectory.parquet` and `metrics.parquet`
//! in place of the CSVs (the same columns; read row group by row group, the frames the
//! pictures do not use skipped a row group at a time).
//!
//! CSVs are parsed by header name, so extra (later) columns are tolerated. Nothing in a file
//! is trusted: every bad line is a [`VizError::Csv`] naming the file and the 1-based line.
//!
//! `trajectory.csv` is read twice: a cheap first pass collects the recorded ticks (one frame
//! per tick), the second parses only the frames the pictures use (see [`FramePlan`]), so a
//! run recorded every tick for 50,000 ticks does not have to fit in memory.

use crate::VizError;
use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use swarmseg_world::columnar::TableReader;
use swarmseg_world::scenario::{Overlay, ScenarioFile};

/// What the pictures need from `scenario.toml`, read through the world's typed schema
/// ([`ScenarioFile`]): the controller kind's [`Overlay`] decides what is drawn besides the
/// robots, and the topology is drawn from the seed exactly as the world drew it.
#[derive(Clone, Debug, Default)]
pub struct ScenarioInfo {
    pub name: String,
    pub seed: Option<u64>,
    pub steps: Option<u64>,
    pub dt: Option<f64>,
    /// R_com, metres.
    pub comm_radius: Option<f64>,
    /// The controller kind (`"radial"`, `"curve"`).
    pub controller: Option<String>,
    /// The step d between the target circles d, 2d, 3d … when the controller draws them
    /// (radial segregation, Sec. 4.3).
    pub d: Option<f64>,
    /// The fixed centre of those circles (radial Scenario 2's reference point o).
    pub reference_point: Option<[f64; 2]>,
    pub group_sizes: Vec<u32>,
    /// The fixed underlying topology, when the scenario has one.
    pub topology: Vec<(u32, u32)>,
    /// Draw each group's abstraction disc C_φj (Sec. 3.2, eq. 3.7).
    pub group_discs: bool,
}

impl ScenarioInfo {
    pub fn parse(text: &str, path: &Path) -> Result<Self, VizError> {
        let err = |message: String| VizError::Scenario {
            path: path.to_path_buf(),
            message,
        };
        let file = ScenarioFile::parse(text, path).map_err(|e| err(e.to_string()))?;
        let spec = file.check().map_err(|e| err(e.to_string()))?.controller;
        let n = file.groups.sizes.iter().map(|&s| s as usize).sum();
        let topology = file
            .topology_graph(n, false, spec.name())
            .map_err(|e| err(e.to_string()))?;
        let (d, reference_point) = match spec.info().overlay {
            Overlay::Circles { d, centre } => (Some(d), centre),
            Overlay::None | Overlay::GroupDiscs => (None, None),
        };
        Ok(ScenarioInfo {
            name: file.name.clone(),
            seed: Some(file.seed),
            steps: Some(file.steps),
            dt: Some(file.dt),
            comm_radius: Some(file.comm_radius),
            controller: Some(spec.name().to_string()),
            d,
            reference_point,
            group_sizes: file.groups.sizes.clone(),
            topology: topology.map(|g| g.edges()).unwrap_or_default(),
            group_discs: spec.info().overlay == Overlay::GroupDiscs,
        })
    }
}

/// One robot in one recorded tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robot {
    pub id: u32,
    pub group: u16,
    pub x: f32,
    pub y: f32,
    /// The `z` column (0 when the file has none); only the abstraction discs use it.
    pub z: f32,
    /// The controller's `radius` column (virtual-circle radius r_i); NaN if not recorded.
    pub r: f32,
    /// The estimator's (Sec. 3.3) estimate of its group's abstraction, (μ̂x, μ̂y, μ̂z, σ̂) from
    /// the `est_*` columns; None when not recorded or not yet estimated.
    pub est: Option<[f32; 4]>,
}

/// All robots of one recorded tick.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Position of this frame among all recorded ticks of the run.
    pub index: usize,
    pub tick: u64,
    pub time: f64,
    pub robots: Vec<Robot>,
}

/// The recorded ticks of `trajectory.csv` (first pass).
#[derive(Clone, Debug)]
pub struct TickIndex {
    pub ticks: Vec<u64>,
    /// The most rows any one tick has (the robot count, less failed robots).
    pub max_rows: usize,
}

/// The frames of `trajectory.csv` that were parsed.
#[derive(Clone, Debug)]
pub struct Trajectory {
    pub path: PathBuf,
    /// Every recorded tick of the run, in order.
    pub ticks: Vec<u64>,
    /// The parsed frames, in order of [`Frame::index`].
    pub frames: Vec<Frame>,
    /// One more than the largest robot id seen.
    pub robot_count: usize,
    pub group_count: usize,
    pub has_radius: bool,
    /// The file has the estimator's `est_*` columns.
    pub has_estimates: bool,
}

impl Trajectory {
    pub fn total_frames(&self) -> usize {
        self.ticks.len()
    }

    /// The parsed frame with the given run-wide index.
    pub fn frame(&self, index: usize) -> Option<&Frame> {
        self.frames
            .binary_search_by_key(&index, |f| f.index)
            .ok()
            .map(|i| &self.frames[i])
    }

    pub fn first(&self) -> &Frame {
        &self.frames[0]
    }

    pub fn last(&self) -> &Frame {
        &self.frames[self.frames.len() - 1]
    }
}

/// Reads a CSV line by line, tracking the 1-based line number.
pub(crate) struct Lines {
    path: PathBuf,
    reader: BufReader<File>,
    buf: String,
    line: usize,
}

impl Lines {
    pub(crate) fn open(path: &Path) -> Result<Self, VizError> {
        let f = File::open(path).map_err(VizError::io(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(1 << 16, f),
            buf: String::new(),
            line: 0,
        })
    }

    /// The next non-empty line, without its line ending.
    pub(crate) fn next_line(&mut self) -> Result<Option<(usize, &str)>, VizError> {
        loop {
            self.buf.clear();
            let n = self.reader.read_line(&mut self.buf).map_err(|e| {
                if e.kind() == std::io::ErrorKind::InvalidData {
                    VizError::csv(&self.path, self.line + 1, "not UTF-8 text")
                } else {
                    VizError::Io {
                        path: self.path.clone(),
                        source: e,
                    }
                }
            })?;
            if n == 0 {
                return Ok(None);
            }
            self.line += 1;
            let t = self.buf.trim_end_matches(['\n', '\r']);
            if !t.trim().is_empty() {
                let len = t.len();
                return Ok(Some((self.line, &self.buf[..len])));
            }
        }
    }

    pub(crate) fn header(&mut self) -> Result<Vec<String>, VizError> {
        let path = self.path.clone();
        match self.next_line()? {
            None => Err(VizError::Empty {
                path,
                what: "no header line".into(),
            }),
            Some((_, h)) => Ok(h.split(',').map(|c| c.trim().to_string()).collect()),
        }
    }
}

pub(crate) fn column(header: &[String], name: &str, path: &Path) -> Result<usize, VizError> {
    header.iter().position(|c| c == name).ok_or_else(|| {
        VizError::csv(
            path,
            1,
            format!("no column `{name}` in header `{}`", header.join(",")),
        )
    })
}

pub(crate) fn split_exact<'a>(
    line: &'a str,
    n: usize,
    fields: &mut Vec<&'a str>,
    path: &Path,
    line_no: usize,
) -> Result<(), VizError> {
    fields.clear();
    fields.extend(line.split(',').map(str::trim));
    if fields.len() != n {
        return Err(VizError::csv(
            path,
            line_no,
            format!(
                "expected {n} comma-separated fields (as in the header), found {}",
                fields.len()
            ),
        ));
    }
    Ok(())
}

/// Whether `line` has `n` comma-separated fields (a count of commas: no split).
fn has_fields(line: &str, n: usize) -> bool {
    line.bytes().filter(|&b| b == b',').count() + 1 == n
}

/// Field `i` of `line`, trimmed (the line has more than `i` fields).
fn nth_field(line: &str, i: usize) -> &str {
    line.split(',').nth(i).unwrap_or("").trim()
}

pub(crate) fn parse_field<T: std::str::FromStr>(
    fields: &[&str],
    i: usize,
    name: &str,
    what: &str,
    path: &Path,
    line: usize,
) -> Result<T, VizError> {
    fields[i].parse::<T>().map_err(|_| {
        VizError::csv(
            path,
            line,
            format!("column `{name}`: `{}` is not {what}", fields[i]),
        )
    })
}

/// First pass over `trajectory.csv`: the recorded ticks, checked for order and shape.
pub fn index_trajectory(path: &Path) -> Result<TickIndex, VizError> {
    let mut lines = Lines::open(path)?;
    let header = lines.header()?;
    for name in ["tick", "time", "robot", "group", "x", "y"] {
        column(&header, name, path)?;
    }
    let tick_col = column(&header, "tick", path)?;
    let n = header.len();
    let mut ticks: Vec<u64> = Vec::new();
    let (mut rows, mut max_rows) = (0usize, 0usize);
    while let Some((line_no, l)) = lines.next_line()? {
        // most lines: a count of the commas and the tick field alone (a 10,000-robot run's
        // file has three million lines); the full split only to report a ragged line
        if !has_fields(l, n) {
            split_exact(l, n, &mut Vec::new(), path, line_no)?;
        }
        let tick: u64 = parse_field(
            &[nth_field(l, tick_col)],
            0,
            "tick",
            "a tick number",
            path,
            line_no,
        )?;
        match ticks.last() {
            Some(&t) if t == tick => rows += 1,
            Some(&t) if tick < t => {
                return Err(VizError::csv(
                    path,
                    line_no,
                    format!("tick {tick} after tick {t}: rows must be in tick order"),
                ));
            }
            _ => {
                ticks.push(tick);
                rows = 1;
            }
        }
        max_rows = max_rows.max(rows);
    }
    if ticks.is_empty() {
        return Err(VizError::Empty {
            path: path.to_path_buf(),
            what: "no trajectory rows".into(),
        });
    }
    Ok(TickIndex { ticks, max_rows })
}

/// Robot ids above this are taken as a corrupt file (the world allows at most 1,000,000).
const MAX_ROBOT_ID: u32 = 1_000_000;

/// Second pass: parse the frames whose index is in `keep`.
pub fn read_trajectory(
    path: &Path,
    index: &TickIndex,
    keep: &BTreeSet<usize>,
) -> Result<Trajectory, VizError> {
    let mut lines = Lines::open(path)?;
    let header = lines.header()?;
    let n = header.len();
    let c = |name| column(&header, name, path);
    let (ct, ctime, crobot, cgroup, cx, cy) = (
        c("tick")?,
        c("time")?,
        c("robot")?,
        c("group")?,
        c("x")?,
        c("y")?,
    );
    let cr = header.iter().position(|h| h == "radius");
    let cz = header.iter().position(|h| h == "z");
    let ce: Option<[usize; 4]> = (|| {
        let at = |n: &str| header.iter().position(|h| h == n);
        Some([
            at("est_mu_x")?,
            at("est_mu_y")?,
            at("est_mu_z")?,
            at("est_sigma")?,
        ])
    })();
    let mut frames: Vec<Frame> = Vec::with_capacity(keep.len());
    let mut frame_index: Option<usize> = None;
    let mut last_tick: Option<u64> = None;
    let (mut robot_count, mut group_count) = (0usize, 0usize);
    while let Some((line_no, l)) = lines.next_line()? {
        // the tick alone first: the lines of a frame left out are not split
        let tick_field = nth_field(l, ct);
        let tick: u64 = parse_field(&[tick_field], 0, "tick", "a tick number", path, line_no)?;
        if last_tick == Some(tick) && frames.last().is_none_or(|f| Some(f.index) != frame_index) {
            continue;
        }
        let mut fields = Vec::with_capacity(n);
        split_exact(l, n, &mut fields, path, line_no)?;
        if last_tick != Some(tick) {
            last_tick = Some(tick);
            let i = frame_index.map_or(0, |i| i + 1);
            frame_index = Some(i);
            if index.ticks.get(i) != Some(&tick) {
                return Err(VizError::csv(
                    path,
                    line_no,
                    "the file changed while it was being read",
                ));
            }
            if keep.contains(&i) {
                let time: f64 = parse_field(&fields, ctime, "time", "a number", path, line_no)?;
                frames.push(Frame {
                    index: i,
                    tick,
                    time,
                    robots: Vec::with_capacity(index.max_rows),
                });
            }
        }
        let i = frame_index.unwrap_or(0);
        let Some(frame) = frames.last_mut().filter(|f| f.index == i) else {
            continue;
        };
        let id: u32 = parse_field(&fields, crobot, "robot", "a robot id", path, line_no)?;
        if id >= MAX_ROBOT_ID {
            return Err(VizError::csv(
                path,
                line_no,
                format!("robot id {id} is out of range (at most {MAX_ROBOT_ID} robots)"),
            ));
        }
        let group: u16 = parse_field(&fields, cgroup, "group", "a group number", path, line_no)?;
        let x: f64 = parse_field(&fields, cx, "x", "a number", path, line_no)?;
        let y: f64 = parse_field(&fields, cy, "y", "a number", path, line_no)?;
        let z: f64 = match cz {
            Some(cz) => parse_field(&fields, cz, "z", "a number", path, line_no)?,
            None => 0.0,
        };
        let r: f64 = match cr {
            Some(cr) => parse_field(&fields, cr, "radius", "a number", path, line_no)?,
            None => f64::NAN,
        };
        let est = match ce {
            Some(cols) => {
                let mut e = [0.0f32; 4];
                for (k, &c) in cols.iter().enumerate() {
                    let v: f64 = parse_field(&fields, c, &header[c], "a number", path, line_no)?;
                    e[k] = v as f32;
                }
                e.iter().all(|v| v.is_finite()).then_some(e)
            }
            None => None,
        };
        robot_count = robot_count.max(id as usize + 1);
        group_count = group_count.max(group as usize + 1);
        frame.robots.push(Robot {
            id,
            group,
            x: x as f32,
            y: y as f32,
            z: z as f32,
            r: r as f32,
            est,
        });
    }
    if frames.is_empty() {
        return Err(VizError::Empty {
            path: path.to_path_buf(),
            what: "no trajectory rows".into(),
        });
    }
    Ok(Trajectory {
        path: path.to_path_buf(),
        ticks: index.ticks.clone(),
        frames,
        robot_count,
        group_count,
        has_radius: cr.is_some(),
        has_estimates: ce.is_some(),
    })
}

fn parquet_column(r: &TableReader, name: &str) -> Result<usize, VizError> {
    r.column(name).ok_or_else(|| VizError::Parquet {
        path: r.path().to_path_buf(),
        message: format!("no column `{name}` in `{}`", r.columns().join(",")),
    })
}

fn parquet_err(path: &Path, message: impl Into<String>) -> VizError {
    VizError::Parquet {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The ticks of one row group of `trajectory.parquet`, checked (non-negative, in order after
/// `last`).
fn parquet_ticks(
    r: &TableReader,
    g: usize,
    tick_col: usize,
    last: Option<u64>,
) -> Result<Vec<u64>, VizError> {
    let mut prev = last;
    r.read_i64(g, tick_col)?
        .into_iter()
        .map(|t| {
            let t = u64::try_from(t)
                .map_err(|_| parquet_err(r.path(), format!("tick {t} is negative")))?;
            if let Some(p) = prev
                && t < p
            {
                return Err(parquet_err(
                    r.path(),
                    format!("tick {t} after tick {p}: rows must be in tick order"),
                ));
            }
            prev = Some(t);
            Ok(t)
        })
        .collect()
}

/// [`index_trajectory`] of `trajectory.parquet`: reads only the `tick` column.
pub fn index_trajectory_parquet(path: &Path) -> Result<TickIndex, VizError> {
    let r = TableReader::open(path)?;
    for name in ["tick", "time", "robot", "group", "x", "y"] {
        parquet_column(&r, name)?;
    }
    let tick_col = parquet_column(&r, "tick")?;
    let mut ticks: Vec<u64> = Vec::new();
    let (mut rows, mut max_rows) = (0usize, 0usize);
    for g in 0..r.row_groups() {
        for tick in parquet_ticks(&r, g, tick_col, ticks.last().copied())? {
            if ticks.last() == Some(&tick) {
                rows += 1;
            } else {
                ticks.push(tick);
                rows = 1;
            }
            max_rows = max_rows.max(rows);
        }
    }
    if ticks.is_empty() {
        return Err(VizError::Empty {
            path: path.to_path_buf(),
            what: "no trajectory rows".into(),
        });
    }
    Ok(TickIndex { ticks, max_rows })
}

/// [`read_trajectory`] of `trajectory.parquet`: a row group none of whose frames is in `keep`
/// is skipped after its `tick` column.
pub fn read_trajectory_parquet(
    path: &Path,
    index: &TickIndex,
    keep: &BTreeSet<usize>,
) -> Result<Trajectory, VizError> {
    let r = TableReader::open(path)?;
    let c = |name| parquet_column(&r, name);
    let (ct, ctime, crobot, cgroup, cx, cy) = (
        c("tick")?,
        c("time")?,
        c("robot")?,
        c("group")?,
        c("x")?,
        c("y")?,
    );
    let (cz, cr) = (r.column("z"), r.column("radius"));
    let ce: Option<[usize; 4]> = (|| {
        Some([
            r.column("est_mu_x")?,
            r.column("est_mu_y")?,
            r.column("est_mu_z")?,
            r.column("est_sigma")?,
        ])
    })();
    let mut frames: Vec<Frame> = Vec::with_capacity(keep.len());
    let mut frame_index: Option<usize> = None;
    let mut last_tick: Option<u64> = None;
    let (mut robot_count, mut group_count) = (0usize, 0usize);
    for g in 0..r.row_groups() {
        let ticks = parquet_ticks(&r, g, ct, last_tick)?;
        // each row's frame index
        let mut at = Vec::with_capacity(ticks.len());
        for &tick in &ticks {
            if last_tick != Some(tick) {
                last_tick = Some(tick);
                let i = frame_index.map_or(0, |i| i + 1);
                frame_index = Some(i);
                if index.ticks.get(i) != Some(&tick) {
                    return Err(parquet_err(
                        path,
                        "the file changed while it was being read",
                    ));
                }
            }
            at.push(frame_index.unwrap_or(0));
        }
        if !at.iter().any(|i| keep.contains(i)) {
            continue;
        }
        let f64s = |c: usize| r.read_f64(g, c);
        let opt = |c: Option<usize>| c.map(f64s).transpose();
        let (time, robot, group) = (f64s(ctime)?, r.read_i64(g, crobot)?, r.read_i64(g, cgroup)?);
        let (x, y, z, rad) = (f64s(cx)?, f64s(cy)?, opt(cz)?, opt(cr)?);
        let est = match ce {
            Some(cols) => Some([
                f64s(cols[0])?,
                f64s(cols[1])?,
                f64s(cols[2])?,
                f64s(cols[3])?,
            ]),
            None => None,
        };
        for (row, &i) in at.iter().enumerate() {
            if !keep.contains(&i) {
                continue;
            }
            if frames.last().is_none_or(|f| f.index != i) {
                frames.push(Frame {
                    index: i,
                    tick: ticks[row],
                    time: time[row],
                    robots: Vec::with_capacity(index.max_rows),
                });
            }
            let id = u32::try_from(robot[row])
                .ok()
                .filter(|&id| id < MAX_ROBOT_ID)
                .ok_or_else(|| {
                    parquet_err(
                        path,
                        format!(
                            "robot id {} is out of range (at most {MAX_ROBOT_ID} robots)",
                            robot[row]
                        ),
                    )
                })?;
            let group = u16::try_from(group[row]).map_err(|_| {
                parquet_err(path, format!("group {} is not a group number", group[row]))
            })?;
            let e = est.as_ref().map(|e| e.each_ref().map(|c| c[row] as f32));
            robot_count = robot_count.max(id as usize + 1);
            group_count = group_count.max(group as usize + 1);
            let frame = frames.last_mut().expect("pushed above");
            frame.robots.push(Robot {
                id,
                group,
                x: x[row] as f32,
                y: y[row] as f32,
                z: z.as_ref().map_or(0.0, |z| z[row] as f32),
                r: rad.as_ref().map_or(f32::NAN, |r| r[row] as f32),
                est: e.filter(|e| e.iter().all(|v| v.is_finite())),
            });
        }
    }
    if frames.is_empty() {
        return Err(VizError::Empty {
            path: path.to_path_buf(),
            what: "no trajectory rows".into(),
        });
    }
    Ok(Trajectory {
        path: path.to_path_buf(),
        ticks: index.ticks.clone(),
        frames,
        robot_count,
        group_count,
        has_radius: cr.is_some(),
        has_estimates: ce.is_some(),
    })
}

/// One group's abstraction φ_j = (μ_j, σ_j) and its disc C_φj (thesis Sec. 3.2, eqs.
/// 3.3–3.5 and 3.7): μ_j the centroid of the group's robots, σ_j their mean squared distance
/// to it, and the disc (a ball in 3D) of centre μ_j and radius √(N_j σ_j). The pictures draw
/// its projection on the x–y plane: the circle of that radius about (μ_x, μ_y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    pub group: u16,
    /// N_j: robots of the group in the frame.
    pub count: usize,
    /// μ_j (z is 0 in 2D).
    pub centre: [f64; 3],
    /// σ_j, m².
    pub sigma: f64,
    /// √(N_j σ_j), m.
    pub radius: f64,
}

/// Each robot's estimated disc (the Sec. 3.3 estimator): centre μ̂ and radius √(N_j σ̂),
/// N_j its group's robots in the frame, in robot order; robots without an estimate (or with a
/// non-finite position) are left out. The `group` of a disc is its robot's.
pub fn estimated_discs(robots: &[Robot]) -> Vec<Disc> {
    let ok = |r: &&Robot| r.x.is_finite() && r.y.is_finite() && r.z.is_finite();
    let groups = robots.iter().filter(ok).map(|r| r.group as usize + 1).max();
    let mut count = vec![0usize; groups.unwrap_or(0)];
    for r in robots.iter().filter(ok) {
        count[r.group as usize] += 1;
    }
    robots
        .iter()
        .filter(ok)
        .filter_map(|r| {
            let e = r.est?;
            let n = count[r.group as usize];
            let sigma = f64::from(e[3]).max(0.0);
            Some(Disc {
                group: r.group,
                count: n,
                centre: [f64::from(e[0]), f64::from(e[1]), f64::from(e[2])],
                sigma,
                radius: (n as f64 * sigma).sqrt(),
            })
        })
        .collect()
}

/// The abstraction disc of every group present in `robots` (robots with a non-finite
/// position are left out), in group order. Pure: the same robots give the same discs.
pub fn group_discs(robots: &[Robot]) -> Vec<Disc> {
    let ok = |r: &&Robot| r.x.is_finite() && r.y.is_finite() && r.z.is_finite();
    let groups = robots.iter().filter(ok).map(|r| r.group as usize + 1).max();
    let mut sum = vec![([0.0f64; 3], 0usize); groups.unwrap_or(0)];
    for r in robots.iter().filter(ok) {
        let s = &mut sum[r.group as usize];
        s.0[0] += f64::from(r.x);
        s.0[1] += f64::from(r.y);
        s.0[2] += f64::from(r.z);
        s.1 += 1;
    }
    let mut sq = vec![0.0f64; sum.len()];
    let mu = |g: usize| sum[g].0.map(|v| v / sum[g].1 as f64);
    for r in robots.iter().filter(ok) {
        let g = r.group as usize;
        let m = mu(g);
        let d = [
            f64::from(r.x) - m[0],
            f64::from(r.y) - m[1],
            f64::from(r.z) - m[2],
        ];
        sq[g] += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    }
    (0..sum.len())
        .filter(|&g| sum[g].1 > 0)
        .map(|g| {
            let n = sum[g].1;
            let sigma = sq[g] / n as f64;
            Disc {
                group: g as u16,
                count: n,
                centre: mu(g),
                sigma,
                radius: (n as f64 * sigma).sqrt(),
            }
        })
        .collect()
}

/// A numeric CSV read by header name (`metrics.csv`, `fig-5-18-series.csv`).
#[derive(Clone, Debug)]
pub struct Table {
    pub path: PathBuf,
    pub columns: Vec<String>,
    /// Column-major values; an empty field is NaN.
    pub data: Vec<Vec<f64>>,
}

impl Table {
    /// Read `path`; the columns in `required` must exist. Every value of a column named in
    /// `numeric` (all columns when `None`) must be a number or empty (NaN); other columns are
    /// read as numbers where they are numbers, NaN elsewhere (so later, non-numeric columns
    /// are tolerated).
    pub fn read(
        path: &Path,
        required: &[&str],
        numeric: Option<&[&str]>,
    ) -> Result<Self, VizError> {
        let mut lines = Lines::open(path)?;
        let mut columns = lines.header()?;
        // run directories written before the registry (issue 11) call the segregation error
        // `radial_error`, whatever the controller
        if !columns.iter().any(|c| c == "segregation_error") {
            for c in &mut columns {
                if c == "radial_error" {
                    *c = "segregation_error".into();
                }
            }
        }
        for r in required {
            column(&columns, r, path)?;
        }
        let strict: Vec<bool> = columns
            .iter()
            .map(|c| required.contains(&&c[..]) || numeric.is_none_or(|n| n.contains(&&c[..])))
            .collect();
        let n = columns.len();
        let mut data = vec![Vec::new(); n];
        while let Some((line_no, l)) = lines.next_line()? {
            let mut fields = Vec::with_capacity(n);
            split_exact(l, n, &mut fields, path, line_no)?;
            for (i, f) in fields.iter().enumerate() {
                let v = if f.is_empty() {
                    f64::NAN
                } else {
                    match f.parse::<f64>() {
                        Ok(v) => v,
                        Err(_) if !strict[i] => f64::NAN,
                        Err(_) => {
                            return Err(VizError::csv(
                                path,
                                line_no,
                                format!("column `{}`: `{f}` is not a number", columns[i]),
                            ));
                        }
                    }
                };
                data[i].push(v);
            }
        }
        if data.first().is_none_or(|c| c.is_empty()) {
            return Err(VizError::Empty {
                path: path.to_path_buf(),
                what: "a header but no rows".into(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            data,
        })
    }

    /// [`Table::read`] of a parquet file: the same checks on the same column names (a
    /// non-numeric column named in `numeric` is an error, others read as NaN).
    pub fn read_parquet(
        path: &Path,
        required: &[&str],
        numeric: Option<&[&str]>,
    ) -> Result<Self, VizError> {
        let r = TableReader::open(path)?;
        let columns: Vec<String> = r.columns().to_vec();
        for c in required {
            parquet_column(&r, c)?;
        }
        let rows = r.rows() as usize;
        let mut data = vec![Vec::with_capacity(rows); columns.len()];
        for (i, name) in columns.iter().enumerate() {
            let strict =
                required.contains(&&name[..]) || numeric.is_none_or(|n| n.contains(&&name[..]));
            if !r.is_numeric(i) {
                if strict {
                    return Err(VizError::Parquet {
                        path: path.to_path_buf(),
                        message: format!("column `{name}` is not numeric"),
                    });
                }
                data[i] = vec![f64::NAN; rows];
                continue;
            }
            for g in 0..r.row_groups() {
                data[i].extend(r.read_f64(g, i)?);
            }
        }
        if rows == 0 {
            return Err(VizError::Empty {
                path: path.to_path_buf(),
                what: "a schema but no rows".into(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            data,
        })
    }

    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|i| &self.data[i][..])
    }

    pub fn rows(&self) -> usize {
        self.data.first().map_or(0, Vec::len)
    }
}

/// The columns `metrics.csv` has always had; their values must be numbers. Later columns
/// are read where numeric and otherwise ignored.
pub const METRICS_COLUMNS: [&str; 11] = [
    "tick",
    "time",
    "segregation_error",
    "wrong_pairs",
    "cross_pairs",
    "uniformity_error",
    "min_distance",
    "information_fraction",
    "sent",
    "delivered",
    "alive",
];

/// Everything the pictures use from one run directory.
#[derive(Clone, Debug)]
pub struct Run {
    pub dir: PathBuf,
    pub scenario_text: String,
    pub scenario: ScenarioInfo,
    pub trajectory: Trajectory,
    pub metrics: Table,
    /// `summary.json`, absent when the run did not get to write it.
    pub summary: Option<serde_json::Value>,
    /// Which parsed frames each picture uses.
    pub plan: FramePlan,
}

impl Run {
    /// Robots whose bodies a bridge owned (`summary.json` → `runtime.bridged_robots`).
    pub fn bridged(&self) -> Vec<u32> {
        self.summary
            .as_ref()
            .and_then(|s| s["runtime"]["bridged_robots"].as_array())
            .map(|v| {
                v.iter()
                    .filter_map(|x| x.as_u64())
                    .map(|x| x as u32)
                    .collect()
            })
            .unwrap_or_default()
    }
}

/// Which recorded frames each output uses (indices into all recorded ticks).
#[derive(Clone, Debug, Default)]
pub struct FramePlan {
    pub first: usize,
    pub middle: usize,
    pub last: usize,
    /// The animated GIF's frames.
    pub gif: Vec<usize>,
    /// The HTML replay's frames.
    pub html: Vec<usize>,
}

/// Most frames of the animated GIF.
pub const MAX_GIF_FRAMES: usize = 200;
/// Most frames of the HTML replay.
pub const MAX_HTML_FRAMES: usize = 2000;
/// Budget of robot-positions (robots × frames) in the HTML replay: about 12 characters of JSON
/// each, so the embedded trajectory stays near 12 MB at most.
pub const HTML_POSITION_BUDGET: usize = 1_000_000;

/// `k` indices spread evenly over `0..n`, first and last included.
pub fn spread(n: usize, k: usize) -> Vec<usize> {
    if n == 0 || k == 0 {
        return Vec::new();
    }
    if n <= k {
        return (0..n).collect();
    }
    if k == 1 {
        return vec![n - 1];
    }
    let mut out: Vec<usize> = (0..k)
        .map(|i| ((i as f64) * (n - 1) as f64 / (k - 1) as f64).round() as usize)
        .collect();
    out.dedup();
    out
}

impl FramePlan {
    pub fn new(index: &TickIndex) -> Self {
        let n = index.ticks.len();
        let last = n - 1;
        let (t0, t1) = (index.ticks[0], index.ticks[last]);
        let mid_tick = t0 + (t1 - t0) / 2;
        let middle = match index.ticks.binary_search(&mid_tick) {
            Ok(i) => i,
            Err(i) if i >= n => last,
            Err(0) => 0,
            Err(i) => {
                if mid_tick - index.ticks[i - 1] <= index.ticks[i] - mid_tick {
                    i - 1
                } else {
                    i
                }
            }
        };
        let robots = index.max_rows.max(1);
        let html_frames = (HTML_POSITION_BUDGET / robots).clamp(3, MAX_HTML_FRAMES);
        Self {
            first: 0,
            middle,
            last,
            gif: spread(n, MAX_GIF_FRAMES),
            html: spread(n, html_frames),
        }
    }

    pub fn all(&self) -> BTreeSet<usize> {
        let mut s: BTreeSet<usize> = [self.first, self.middle, self.last].into();
        s.extend(&self.gif);
        s.extend(&self.html);
        s
    }
}

fn required(dir: &Path, name: &str) -> Result<PathBuf, VizError> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(VizError::Missing {
            path: p,
            dir: dir.to_path_buf(),
        })
    }
}

/// Whether `dir` holds a parquet run (`trajectory.parquet`) rather than a CSV one.
pub fn is_parquet_run(dir: &Path) -> bool {
    dir.join("trajectory.parquet").is_file() && !dir.join("trajectory.csv").is_file()
}

impl Run {
    pub fn load(dir: &Path) -> Result<Self, VizError> {
        let sp = required(dir, "scenario.toml")?;
        let parquet = is_parquet_run(dir);
        let scenario_text = std::fs::read_to_string(&sp).map_err(VizError::io(&sp))?;
        let scenario = ScenarioInfo::parse(&scenario_text, &sp)?;
        let (mut trajectory, metrics, plan) = if parquet {
            let tp = required(dir, "trajectory.parquet")?;
            let mp = required(dir, "metrics.parquet")?;
            let index = index_trajectory_parquet(&tp)?;
            let plan = FramePlan::new(&index);
            let trajectory = read_trajectory_parquet(&tp, &index, &plan.all())?;
            let metrics = Table::read_parquet(&mp, &["tick"], Some(&METRICS_COLUMNS))?;
            (trajectory, metrics, plan)
        } else {
            let tp = required(dir, "trajectory.csv")?;
            let mp = required(dir, "metrics.csv")?;
            let index = index_trajectory(&tp)?;
            let plan = FramePlan::new(&index);
            let trajectory = read_trajectory(&tp, &index, &plan.all())?;
            let metrics = Table::read(&mp, &["tick"], Some(&METRICS_COLUMNS))?;
            (trajectory, metrics, plan)
        };
        trajectory.group_count = trajectory.group_count.max(scenario.group_sizes.len());
        let summ = dir.join("summary.json");
        let summary = if summ.is_file() {
            let text = std::fs::read_to_string(&summ).map_err(VizError::io(&summ))?;
            Some(serde_json::from_str(&text).map_err(|e| VizError::Json {
                path: summ.clone(),
                message: e.to_string(),
            })?)
        } else {
            None
        };
        Ok(Run {
            dir: dir.to_path_buf(),
            scenario_text,
            scenario,
            trajectory,
            metrics,
            summary,
            plan,
        })
    }

    pub fn frame(&self, index: usize) -> &Frame {
        // Every index of the plan was parsed (`read_trajectory` keeps `plan.all()`).
        self.trajectory
            .frame(index)
            .unwrap_or_else(|| self.trajectory.last())
    }

    /// Centre of the virtual circles in `frame`: Scenario 2's reference point, else the point
    /// that best fits |q_i − c| = r_i (least squares, Gauss–Newton from the centroid).
    pub fn circle_center(&self, frame: &Frame) -> Option<[f64; 2]> {
        if let Some(p) = self.scenario.reference_point {
            return Some(p);
        }
        fit_circle_center(&frame.robots)
    }

    /// The distinct virtual-circle radii of `frame` (the controller's radius column).
    pub fn circle_radii(&self, frame: &Frame) -> Vec<f64> {
        let mut radii: Vec<f64> = Vec::new();
        let tol = self.scenario.d.map_or(1e-6, |d| d * 1e-3);
        let mut rs: Vec<f64> = frame
            .robots
            .iter()
            .map(|r| r.r as f64)
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        rs.sort_by(f64::total_cmp);
        for r in rs {
            if radii.last().is_none_or(|&l| r - l > tol) {
                radii.push(r);
            }
        }
        radii
    }
}

/// The point that best fits |q_i − c| = r_i over the robots with a radius (least squares,
/// Gauss–Newton from the centroid); None with fewer than three.
pub fn fit_circle_center(robots: &[Robot]) -> Option<[f64; 2]> {
    let pts: Vec<(f64, f64, f64)> = robots
        .iter()
        .filter(|r| r.x.is_finite() && r.y.is_finite() && r.r.is_finite() && r.r > 0.0)
        .map(|r| (r.x as f64, r.y as f64, r.r as f64))
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let mut c = [
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    ];
    for _ in 0..50 {
        // Residual e_i = |q_i − c| − r_i; Jacobian row −(q_i − c)/|q_i − c|.
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(x, y, r) in &pts {
            let (dx, dy) = (x - c[0], y - c[1]);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist < 1e-12 {
                continue;
            }
            let (jx, jy) = (-dx / dist, -dy / dist);
            let e = dist - r;
            a11 += jx * jx;
            a12 += jx * jy;
            a22 += jy * jy;
            b1 += jx * e;
            b2 += jy * e;
        }
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-12 {
            break;
        }
        let sx = (a22 * b1 - a12 * b2) / det;
        let sy = (a11 * b2 - a12 * b1) / det;
        c[0] -= sx;
        c[1] -= sy;
        if sx.abs() + sy.abs() < 1e-9 {
            break;
        }
    }
    c.iter().all(|v| v.is_finite()).then_some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory of its own for a test, removed when the test is done with it.
    fn tmp(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("swarmseg-viz-unit-{name}-"))
            .tempdir()
            .unwrap()
    }

    #[test]
    fn spread_keeps_ends() {
        assert_eq!(spread(5, 10), vec![0, 1, 2, 3, 4]);
        let s = spread(1000, 200);
        assert_eq!(s.len(), 200);
        assert_eq!((s[0], s[199]), (0, 999));
        assert_eq!(spread(10, 1), vec![9]);
    }

    #[test]
    fn bad_number_names_file_and_line() {
        let d = tmp("badnum");
        let p = d.path().join("trajectory.csv");
        std::fs::write(
            &p,
            "tick,time,robot,group,x,y,z\n0,0,0,0,1,2,0\n0,0,1,0,abc,2,0\n",
        )
        .unwrap();
        let idx = index_trajectory(&p).unwrap();
        let e = read_trajectory(&p, &idx, &[0].into()).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("trajectory.csv:3"), "{msg}");
        assert!(msg.contains("`x`"), "{msg}");
    }

    #[test]
    fn ragged_row_and_disorder_are_errors() {
        let d = tmp("ragged");
        let p = d.path().join("trajectory.csv");
        std::fs::write(&p, "tick,time,robot,group,x,y\n0,0,0,0,1,2\n0,0,1,0,1\n").unwrap();
        let msg = index_trajectory(&p).unwrap_err().to_string();
        assert!(msg.contains(":3:") && msg.contains("found 5"), "{msg}");
        std::fs::write(&p, "tick,time,robot,group,x,y\n5,0,0,0,1,2\n2,0,0,0,1,2\n").unwrap();
        let msg = index_trajectory(&p).unwrap_err().to_string();
        assert!(msg.contains(":3:") && msg.contains("tick order"), "{msg}");
        std::fs::write(&p, "tick,time,robot,x,y\n0,0,0,1,2\n").unwrap();
        let msg = index_trajectory(&p).unwrap_err().to_string();
        assert!(msg.contains(":1:") && msg.contains("`group`"), "{msg}");
    }

    #[test]
    fn metrics_tolerate_extra_columns() {
        let d = tmp("metrics");
        let p = d.path().join("metrics.csv");
        std::fs::write(
            &p,
            "tick,radial_error,dropped,note\n0,0.5,3,x\n10,0.25,,y\n",
        )
        .unwrap();
        let t = Table::read(&p, &["tick"], Some(&METRICS_COLUMNS)).unwrap();
        assert_eq!(t.col("segregation_error"), Some(&[0.5, 0.25][..]));
        assert!(t.col("dropped").unwrap()[1].is_nan());
        std::fs::write(&p, "tick,radial_error\n0,0.5\nzz,0.25\n").unwrap();
        let msg = Table::read(&p, &["tick"], Some(&METRICS_COLUMNS))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("metrics.csv:3") && msg.contains("`tick`"),
            "{msg}"
        );
    }

    fn robot(id: u32, group: u16, x: f32, y: f32, z: f32) -> Robot {
        Robot {
            id,
            group,
            x,
            y,
            z,
            r: f32::NAN,
            est: None,
        }
    }

    #[test]
    fn estimated_discs_use_each_robots_estimate_and_its_groups_size() {
        // group 0: two robots, one with μ̂ = (1, 2, 0), σ̂ = 0.5 → radius √(2·0.5) = 1; the
        // other has no estimate; group 1's robot a negative σ̂ (rounding) → radius 0
        let mut a = robot(0, 0, 0.0, 0.0, 0.0);
        a.est = Some([1.0, 2.0, 0.0, 0.5]);
        let b = robot(1, 0, 2.0, 0.0, 0.0);
        let mut c = robot(2, 1, 5.0, 5.0, 0.0);
        c.est = Some([5.0, 5.0, 0.0, -1e-9]);
        let d = estimated_discs(&[a, b, c]);
        assert_eq!(d.len(), 2);
        assert_eq!((d[0].group, d[0].count), (0, 2));
        assert_eq!(d[0].centre, [1.0, 2.0, 0.0]);
        assert!((d[0].radius - 1.0).abs() < 1e-12);
        assert_eq!((d[1].group, d[1].count, d[1].radius), (1, 1, 0.0));
        assert!(estimated_discs(&[b]).is_empty());
    }

    #[test]
    fn group_disc_of_two_robots_by_hand() {
        // (0,0) and (2,0): μ = (1,0), σ = (1 + 1)/2 = 1, radius √(2·1) = √2.
        let discs = group_discs(&[robot(0, 0, 0.0, 0.0, 0.0), robot(1, 0, 2.0, 0.0, 0.0)]);
        assert_eq!(discs.len(), 1);
        let d = discs[0];
        assert_eq!((d.group, d.count), (0, 2));
        assert_eq!(d.centre, [1.0, 0.0, 0.0]);
        assert!((d.sigma - 1.0).abs() < 1e-12, "{d:?}");
        assert!((d.radius - 2f64.sqrt()).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn group_discs_per_group_skip_empty_groups_and_use_z() {
        let robots = [
            robot(0, 2, 1.0, 1.0, 0.0),
            robot(1, 0, 5.0, 5.0, 0.0),
            robot(2, 2, 1.0, 1.0, 2.0),
            robot(3, 0, f32::NAN, 0.0, 0.0),
            robot(4, 2, 1.0, 1.0, 4.0),
        ];
        let discs = group_discs(&robots);
        assert_eq!(discs.iter().map(|d| d.group).collect::<Vec<_>>(), [0, 2]);
        // group 0: one robot (the NaN one is left out), a point
        assert_eq!((discs[0].count, discs[0].radius), (1, 0.0));
        // group 2 along z: μ_z = 2, σ = (4 + 0 + 4)/3, radius √(3σ) = √8
        assert_eq!(discs[1].centre, [1.0, 1.0, 2.0]);
        assert!((discs[1].radius - 8f64.sqrt()).abs() < 1e-12);
        assert!(group_discs(&[]).is_empty());
    }

    #[test]
    fn circle_fit_finds_centre() {
        let robots: Vec<Robot> = (0..12)
            .map(|i| {
                let a = i as f64 * 0.7;
                let r = 2.0 + (i % 3) as f64 * 2.0;
                Robot {
                    id: i,
                    group: (i % 3) as u16,
                    x: (3.0 + r * a.cos()) as f32,
                    y: (-1.0 + r * a.sin()) as f32,
                    z: 0.0,
                    r: r as f32,
                    est: None,
                }
            })
            .collect();
        let frame = Frame {
            index: 0,
            tick: 0,
            time: 0.0,
            robots,
        };
        let run = Run {
            dir: PathBuf::new(),
            scenario_text: String::new(),
            scenario: ScenarioInfo::default(),
            trajectory: Trajectory {
                path: PathBuf::new(),
                ticks: vec![0],
                frames: vec![frame.clone()],
                robot_count: 12,
                group_count: 3,
                has_radius: true,
                has_estimates: false,
            },
            metrics: Table {
                path: PathBuf::new(),
                columns: vec![],
                data: vec![],
            },
            summary: None,
            plan: FramePlan::default(),
        };
        let c = run.circle_center(&frame).unwrap();
        assert!(
            (c[0] - 3.0).abs() < 1e-4 && (c[1] + 1.0).abs() < 1e-4,
            "{c:?}"
        );
        assert_eq!(run.circle_radii(&frame).len(), 3);
    }
}
