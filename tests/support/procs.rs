//! Processes found by their command line (only processes a test's own child started: every
//! test's run ids are unique). Shared by the tests of several packages: `#[path]`-included.

/// Pids of live processes whose argument list satisfies `keep`.
pub fn pids_where(keep: impl Fn(&[String]) -> bool) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|b| *b == 0)
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect();
        if keep(&args) && swarmseg_ipc::pid_alive(pid) {
            out.push(pid);
        }
    }
    out
}

/// Pids of live processes whose command line contains `--run <id>` (and `extra`, if given).
pub fn pids_of_run(run_id: &str, extra: Option<&str>) -> Vec<u32> {
    pids_where(|args| {
        args.windows(2).any(|w| w[0] == "--run" && w[1] == run_id)
            && extra.is_none_or(|x| args.join(" ").contains(x))
    })
}

/// Pids of live processes whose command line contains `text`.
pub fn pids_of_cmd(text: &str) -> Vec<u32> {
    pids_where(|args| args.join(" ").contains(text))
}
