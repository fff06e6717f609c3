//! `--shard I/N` on `batch` and `sweep`, and `swarmseg merge DIR…` (docs/cluster.md).
//!
//! A table's runs have a fixed order (the order of its CSV). Shard I/N runs the runs whose
//! index k (from 0) has k mod N = I − 1, and writes its part of the CSV plus `shard.json`:
//! which table, with which arguments, which shard of how many, and every run's CSV line,
//! series key and series (as f64 bits, so they round-trip exactly). `merge` checks that the
//! shards belong together and are all there, puts the runs back in order and writes the
//! table's files with the same code as an unsharded run.

use crate::table::{self, Layout, Record};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The file a shard writes beside its part of the CSV.
pub const SHARD_FILE: &str = "shard.json";
/// The version of `shard.json`'s layout.
const FORMAT: u32 = 1;

/// Shard I of N (1 ≤ I ≤ N).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// Parse `I/N` (the value of `--shard`); the error says which constraint fails.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("must look like I/N (e.g. 2/3), not {s:?}"))?;
        let num = |t: &str, what: &str| {
            t.trim()
                .parse::<u64>()
                .map_err(|_| format!("{what} must be a whole number, not {t:?}"))
        };
        let (index, count) = (num(i, "I")?, num(n, "N")?);
        if count == 0 {
            return Err("N must be at least 1".into());
        }
        if index == 0 || index > count {
            return Err(format!("I must be in 1..=N (1..={count}), not {index}"));
        }
        Ok(Shard { index, count })
    }

    /// Whether run `k` (from 0, in the table's order) is this shard's.
    pub fn takes(&self, k: usize) -> bool {
        k as u64 % self.count == self.index - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The runs of `cells` that `shard` takes (all without one), each with its index.
pub fn select<T>(cells: Vec<T>, shard: Option<Shard>) -> Vec<(usize, T)> {
    cells
        .into_iter()
        .enumerate()
        .filter(|(k, _)| shard.is_none_or(|s| s.takes(*k)))
        .collect()
}

/// What identifies a table run: merge joins only shards whose `Table`s are equal.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Table {
    /// `fig-5-18`, `fig-5-14`, `fig-5-1`, `fig-5-13` or `sweep`.
    pub table: String,
    /// The default output directory's stem (`runs/<stem>-<k>`).
    pub stem: String,
    /// Every argument that changes the results, by flag name, as text.
    pub args: BTreeMap<String, String>,
    /// The number of runs of the whole table.
    pub runs: usize,
    pub layout: Layout,
}

/// One run in `shard.json`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Run {
    /// The run's index in the table's order (from 0).
    index: usize,
    line: String,
    key: String,
    /// Each series as the bits of its f64 values (exact, NaN included).
    series: Vec<Vec<u64>>,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct ShardFile {
    format: u32,
    swarmseg_version: String,
    shard: Shard,
    table: Table,
    /// Wall-clock seconds of the shard's runs (not merged: informative only).
    wall_seconds: f64,
    rows: Vec<Run>,
}

/// Write shard `shard`'s part of `table` into `dir`: its lines of the CSV and `shard.json`.
pub fn write(
    dir: &Path,
    shard: Shard,
    table: &Table,
    rows: &[(usize, Record)],
    wall_seconds: f64,
) -> anyhow::Result<()> {
    let recs: Vec<Record> = rows.iter().map(|(_, r)| r.clone()).collect();
    table::write_csv(dir, &table.layout, &recs)?;
    let file = ShardFile {
        format: FORMAT,
        swarmseg_version: env!("CARGO_PKG_VERSION").into(),
        shard,
        table: table.clone(),
        wall_seconds,
        rows: rows
            .iter()
            .map(|(k, r)| Run {
                index: *k,
                line: r.line.clone(),
                key: r.key.clone(),
                series: r
                    .series
                    .iter()
                    .map(|s| s.iter().map(|v| v.to_bits()).collect())
                    .collect(),
            })
            .collect(),
    };
    let path = dir.join(SHARD_FILE);
    let text = serde_json::to_string(&file)?;
    std::fs::write(&path, text).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    println!(
        "shard {shard} of {}: {} of {} runs in {wall_seconds:.1} s; join all {} shards with `swarmseg merge`",
        table.table,
        rows.len(),
        table.runs,
        shard.count
    );
    println!("shard: {}", dir.display());
    Ok(())
}

/// Shards that do not belong together, or a directory that is no shard: bad input (exit 2).
#[derive(Debug)]
pub struct MergeError(pub String);

impl std::fmt::Display for MergeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "merge: {}", self.0)
    }
}

impl std::error::Error for MergeError {}

fn refuse(msg: String) -> anyhow::Error {
    MergeError(msg).into()
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shard directories (each written by `batch … --shard I/N` or `sweep … --shard I/N`),
    /// all N of them, in any order.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory (default: runs/<table>-seed<seed>-<n>, as the unsharded run).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite --out if it already holds a table.
    #[arg(long)]
    pub force: bool,
}

fn load(dir: &Path) -> anyhow::Result<ShardFile> {
    let path = dir.join(SHARD_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        refuse(format!(
            "{} is not a shard directory: cannot read {SHARD_FILE} ({e}); shards are written by `swarmseg batch … --shard I/N` or `swarmseg sweep … --shard I/N`",
            dir.display()
        ))
    })?;
    let f: ShardFile = serde_json::from_str(&text)
        .map_err(|e| refuse(format!("{} is not a valid shard file: {e}", path.display())))?;
    if f.format != FORMAT {
        return Err(refuse(format!(
            "{} has format {}, this swarmseg reads format {FORMAT}",
            path.display(),
            f.format
        )));
    }
    Ok(f)
}

/// How shard `b` (from `bd`) does not belong with shard `a` (from `ad`): every argument
/// that differs, or else the first other difference.
fn differs(a: &ShardFile, ad: &Path, b: &ShardFile, bd: &Path) -> Option<String> {
    let which = format!(
        "in {} (shard {}) and {} (shard {})",
        ad.display(),
        a.shard,
        bd.display(),
        b.shard
    );
    let both = |what: &str, x: &dyn std::fmt::Display, y: &dyn std::fmt::Display| {
        format!("{what} is {x} vs {y}")
    };
    let mut diffs = Vec::new();
    if a.table.table != b.table.table {
        diffs.push(both("the table", &a.table.table, &b.table.table));
    }
    if a.swarmseg_version != b.swarmseg_version {
        diffs.push(both(
            "the swarmseg version",
            &a.swarmseg_version,
            &b.swarmseg_version,
        ));
    }
    let keys: std::collections::BTreeSet<&String> =
        a.table.args.keys().chain(b.table.args.keys()).collect();
    let none = String::from("(absent)");
    for k in keys {
        let (x, y) = (
            a.table.args.get(k).unwrap_or(&none),
            b.table.args.get(k).unwrap_or(&none),
        );
        if x != y {
            diffs.push(both(k, x, y));
        }
    }
    if a.shard.count != b.shard.count {
        diffs.push(both("the shard count N", &a.shard.count, &b.shard.count));
    }
    if diffs.is_empty() && a.table != b.table {
        diffs.push("the table's runs or files differ".into());
    }
    (!diffs.is_empty()).then(|| {
        format!(
            "the shards are not of the same run: {} ({which})",
            diffs.join("; ")
        )
    })
}

/// `swarmseg merge DIR… [--out DIR] [--force]`.
pub fn run(a: MergeArgs) -> anyhow::Result<ExitCode> {
    let shards: Vec<(PathBuf, ShardFile)> = a
        .dirs
        .iter()
        .map(|d| Ok((d.clone(), load(d)?)))
        .collect::<anyhow::Result<_>>()?;
    let (d0, s0) = &shards[0];
    for (d, s) in &shards[1..] {
        if let Some(msg) = differs(s0, d0, s, d) {
            return Err(refuse(msg));
        }
    }
    let n = s0.shard.count;
    let mut by_index: BTreeMap<u64, &Path> = BTreeMap::new();
    for (d, s) in &shards {
        if let Some(other) = by_index.insert(s.shard.index, d) {
            return Err(refuse(format!(
                "shard {} is given twice: {} and {}",
                s.shard,
                other.display(),
                d.display()
            )));
        }
    }
    let missing: Vec<String> = (1..=n)
        .filter(|i| !by_index.contains_key(i))
        .map(|i| format!("{i}/{n}"))
        .collect();
    if !missing.is_empty() {
        let have: Vec<String> = by_index
            .iter()
            .map(|(i, d)| format!("{i}/{n} in {}", d.display()))
            .collect();
        return Err(refuse(format!(
            "shard {} of {} is missing (given: {})",
            missing.join(", "),
            s0.table.table,
            have.join(", ")
        )));
    }
    // every run once, each in its own shard's slice, with one series per series file
    let total = s0.table.runs;
    let mut runs: Vec<Option<Record>> = vec![None; total];
    for (d, s) in &shards {
        for r in &s.rows {
            let bad = |why: &str| {
                refuse(format!(
                    "{} holds run {} {why}",
                    d.join(SHARD_FILE).display(),
                    r.index
                ))
            };
            if r.index >= total {
                return Err(bad(&format!("of a table of {total} runs")));
            }
            if !s.shard.takes(r.index) {
                return Err(bad(&format!("that is not shard {}'s", s.shard)));
            }
            if r.series.len() != s.table.layout.series.len() {
                return Err(bad("with the wrong number of series"));
            }
            if runs[r.index].is_some() {
                return Err(bad("twice"));
            }
            runs[r.index] = Some(Record {
                line: r.line.clone(),
                key: r.key.clone(),
                series: r
                    .series
                    .iter()
                    .map(|v| v.iter().map(|b| f64::from_bits(*b)).collect())
                    .collect(),
            });
        }
    }
    if let Some(k) = runs.iter().position(Option::is_none) {
        return Err(refuse(format!(
            "run {k} of {total} is in none of the shards (shard {}/{n} should hold it)",
            k as u64 % n + 1
        )));
    }
    let records: Vec<Record> = runs.into_iter().flatten().collect();
    let layout = &s0.table.layout;
    if let Some(out) = &a.out {
        for (d, _) in &shards {
            if same_dir(out, d) {
                return Err(refuse(format!(
                    "--out {} is one of the shard directories; merge into another",
                    out.display()
                )));
            }
        }
    }
    let dir =
        crate::common::claim_table_dir(a.out.as_deref(), &s0.table.stem, &layout.csv, a.force)?;
    table::write_table(&dir, layout, &records)?;
    println!(
        "merged {n} shards of {} ({total} runs) into {}",
        s0.table.table,
        dir.join(&layout.csv).display()
    );
    table::draw(&s0.table.table, &dir);
    Ok(ExitCode::SUCCESS)
}

/// Whether `a` and `b` name the same existing directory.
fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// A 64-bit FNV-1a hash of `text`, in hex: stable across builds and machines, to name a
/// scenario's content in the shard arguments.
pub fn fingerprint(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_values_parse_or_name_the_constraint() {
        assert_eq!(Shard::parse("2/3"), Ok(Shard { index: 2, count: 3 }));
        assert_eq!(Shard::parse("1/1"), Ok(Shard { index: 1, count: 1 }));
        assert!(Shard::parse("0/3").unwrap_err().contains("1..=N"));
        assert!(Shard::parse("4/3").unwrap_err().contains("1..=N"));
        assert!(Shard::parse("1/0").unwrap_err().contains("at least 1"));
        assert!(Shard::parse("3").unwrap_err().contains("I/N"));
        assert!(Shard::parse("a/3").unwrap_err().contains("whole number"));
    }

    #[test]
    fn the_shards_of_a_table_take_every_run_once() {
        for n in 1..6u64 {
            let mut seen = vec![0; 17];
            for i in 1..=n {
                for (k, _) in select(vec![(); 17], Some(Shard { index: i, count: n })) {
                    seen[k] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "N = {n}: {seen:?}");
        }
        assert_eq!(select(vec![(); 4], None).len(), 4);
    }

    #[test]
    fn the_fingerprint_is_fnv_1a() {
        // the published FNV-1a 64 test vectors
        assert_eq!(fingerprint(""), "cbf29ce484222325");
        assert_eq!(fingerprint("a"), "af63dc4c8601ec8c");
    }
}
