//! The configuration of the property tests: in `cargo test`, a fixed number of inputs from a
//! fixed seed (the same inputs on every machine, so CI is repeatable); for a fuzzing run,
//! `SWARMSEG_FUZZ_CASES` inputs and, unless `SWARMSEG_FUZZ_SEED` fixes it, a fresh random seed
//! (docs/reliability.md gives the commands).

use proptest::test_runner::{Config, RngSeed};

pub fn config(default_cases: u32) -> Config {
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    let cases = env("SWARMSEG_FUZZ_CASES");
    Config {
        cases: cases.map_or(default_cases, |c| c as u32),
        rng_seed: match (cases, env("SWARMSEG_FUZZ_SEED")) {
            (_, Some(s)) => RngSeed::Fixed(s),
            (Some(_), None) => RngSeed::Random,
            (None, None) => RngSeed::Fixed(14),
        },
        failure_persistence: None,
        ..Config::default()
    }
}
