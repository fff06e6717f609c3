//! What the batch tables (`batch fig-5-18`, `fig-5-14`, `fig-5-1`, `fig-5-13`) and `sweep`
//! share: the parallel map behind a progress bar, the table's files (its CSV and per-column
//! mean series, written from [`Record`]s by one writer for unsharded runs and `merge`), the
//! figure lines.

use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// An optional tick as a CSV or console field: empty when absent.
pub fn opt(v: Option<u64>) -> String {
    v.map_or(String::new(), |t| t.to_string())
}

/// The median (upper middle) of `v` as text, `-` when empty.
pub fn median(mut v: Vec<u64>) -> String {
    v.sort_unstable();
    v.get(v.len() / 2).map_or("-".into(), |t| t.to_string())
}

/// Map `f` over `cells` on all cores, behind a progress bar named `message` (hidden if `quiet`).
pub fn par_map<T: Send, R: Send>(
    cells: Vec<T>,
    quiet: bool,
    message: &'static str,
    f: impl Fn(T) -> R + Sync + Send,
) -> Vec<R> {
    let pb = crate::common::progress_bar(cells.len() as u64, quiet);
    pb.set_message(message);
    let out: Vec<R> = cells
        .into_par_iter()
        .map(|c| {
            let r = f(c);
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    out
}

/// One run of a table, as the table's files need it: its CSV line (without newline), the key
/// that picks its mean-series column(s), and its series (one per series file, in order).
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    pub line: String,
    pub key: String,
    pub series: Vec<Vec<f64>>,
}

/// One mean-series CSV of a table: its file name, its columns `(label, key)` and the ticks
/// between two kept values.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SeriesFile {
    pub file: String,
    pub columns: Vec<(String, String)>,
    pub every: u64,
}

/// The files of a table: the one-line-per-run CSV (name and header) and its mean series.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Layout {
    pub csv: String,
    pub header: String,
    pub series: Vec<SeriesFile>,
}

impl Layout {
    /// The columns of a series file: `(label, key)` for each `(label, key)` given.
    pub fn columns<K: ToString>(
        cols: impl IntoIterator<Item = (String, K)>,
    ) -> Vec<(String, String)> {
        cols.into_iter().map(|(l, k)| (l, k.to_string())).collect()
    }
}

/// Write the table's CSV (`layout.csv`: the header, then each record's line) into `dir`.
pub fn write_csv(dir: &Path, layout: &Layout, records: &[Record]) -> std::io::Result<()> {
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join(&layout.csv))?);
    writeln!(csv, "{}", layout.header)?;
    for r in records {
        writeln!(csv, "{}", r.line)?;
    }
    csv.flush()
}

/// Write every file of a complete table into `dir`: the CSV and each mean series. The same
/// code writes an unsharded run and `swarmseg merge`, so equal records give equal bytes.
pub fn write_table(dir: &Path, layout: &Layout, records: &[Record]) -> std::io::Result<()> {
    // a complete table written over a shard (`--force`) must not pass for one any more
    match std::fs::remove_file(dir.join(crate::shard::SHARD_FILE)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    write_csv(dir, layout, records)?;
    for (k, s) in layout.series.iter().enumerate() {
        write_mean_series(&dir.join(&s.file), &s.columns, records, k, s.every)?;
    }
    Ok(())
}

/// Write `path`: a `tick` column (every `every` ticks), then for each `(label, key)` of
/// `columns` the mean over the records whose key is `key` of their series `which` at that
/// tick, up to the shortest series.
fn write_mean_series(
    path: &Path,
    columns: &[(String, String)],
    records: &[Record],
    which: usize,
    every: u64,
) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    write!(out, "tick")?;
    for (label, _) in columns {
        write!(out, ",{label}")?;
    }
    writeln!(out)?;
    let len = records
        .iter()
        .map(|r| r.series[which].len())
        .min()
        .unwrap_or(0);
    for k in 0..len {
        write!(out, "{}", k as u64 * every)?;
        for (_, c) in columns {
            let sel: Vec<f64> = records
                .iter()
                .filter(|r| r.key == *c)
                .map(|r| r.series[which][k])
                .collect();
            write!(out, ",{}", sel.iter().sum::<f64>() / sel.len() as f64)?;
        }
        writeln!(out)?;
    }
    out.flush()
}

/// Draw the figures of a complete table `table` (`fig-5-18`, …, `sweep`) in `dir`, reporting
/// each (a table without a figure draws none).
pub fn draw(table: &str, dir: &Path) {
    match table {
        "fig-5-18" => {
            report_figure(swarmseg_viz::render_fig_5_18(dir), "Fig. 5.18");
            report_figure(
                swarmseg_viz::render_fig_5_18_thesis_scale(dir),
                "Fig. 5.18 (thesis scale)",
            );
        }
        "fig-5-14" => report_figure(swarmseg_viz::render_fig_5_14(dir), "Fig. 5.14"),
        "fig-5-1" => report_figure(swarmseg_viz::render_fig_5_1(dir), "the overlap figure"),
        "sweep" => report_figure(swarmseg_viz::render_sweep(dir), "its heatmap"),
        _ => {}
    }
}

/// Print the drawn figure's path, or warn that `what` could not be drawn (the table stands).
pub fn report_figure(drawn: Result<PathBuf, swarmseg_viz::VizError>, what: &str) {
    match drawn {
        Ok(p) => println!("figure: {}", p.display()),
        Err(e) => {
            eprintln!("warning: the table is complete, but {what} could not be drawn: {e}")
        }
    }
}
