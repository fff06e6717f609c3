//! The lines a user reads. Everything else a binary says goes through `tracing` (stderr, level
//! from `RUST_LOG`); these are the results, the run id, and errors that end a command, and they
//! are printed whatever the log level.

use std::fmt::Display;

/// A result line on stdout (a summary, a path).
pub fn line(text: impl Display) {
    println!("{text}");
}

/// A note for the user on stderr, beside the results (the run id, a picture not drawn).
pub fn note(text: impl Display) {
    eprintln!("{text}");
}

/// The error that ends a command: `error: …`, or `<program>: error: …` for the process
/// binaries whose stderr a launcher interleaves.
pub fn error(program: Option<&str>, text: impl Display) {
    match program {
        Some(p) => eprintln!("{p}: error: {text}"),
        None => eprintln!("error: {text}"),
    }
}
