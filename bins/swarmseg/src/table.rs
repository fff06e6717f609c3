//! What the batch tables (`batch fig-5-18`, `fig-5-14`, `fig-5-1`) and `sweep` share: the
//! parallel map behind a progress bar, the per-column mean series CSV, the figure line.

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

/// Write `path`: a `tick` column (every `every` ticks), then for each `(label, key)` of
/// `columns` the mean over the rows whose key is `key` of their series value at that tick,
/// up to the shortest series.
pub fn write_mean_series<R, K: PartialEq>(
    path: &Path,
    columns: &[(String, K)],
    rows: &[R],
    key: impl Fn(&R) -> K,
    series: impl Fn(&R) -> &[f64],
    every: u64,
) -> std::io::Result<()> {
    let mut out = std::fs::File::create(path)?;
    write!(out, "tick")?;
    for (label, _) in columns {
        write!(out, ",{label}")?;
    }
    writeln!(out)?;
    let len = rows.iter().map(|r| series(r).len()).min().unwrap_or(0);
    for k in 0..len {
        write!(out, "{}", k as u64 * every)?;
        for (_, c) in columns {
            let sel: Vec<f64> = rows
                .iter()
                .filter(|r| key(r) == *c)
                .map(|r| series(r)[k])
                .collect();
            write!(out, ",{}", sel.iter().sum::<f64>() / sel.len() as f64)?;
        }
        writeln!(out)?;
    }
    Ok(())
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
