//! mpsph: incompressible free-surface particle flows by MPS and ISPH, one
//! projection scheme (Souto-Iglesias et al. 2013), the pressure Poisson
//! equation solved by PETSc.

pub mod cases;
pub mod commands;
pub mod geometry;
pub mod kernels;
pub mod memory;
pub mod neighbours;
pub mod operators;
pub mod output;
pub mod pair_list;
pub mod parallel;
pub mod particles;
pub mod petsc;
pub mod plot;
pub mod poisson;
pub mod reference;
pub mod scene;
#[cfg(test)]
mod scratch;
pub mod solver;
pub mod study;
pub mod threads;
pub mod workspace;

/// The process's start, as early as `main` can take it (see [`process_seconds`]).
static PROCESS_START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();

/// Marks the process's start; `main` calls it first. Later calls do nothing.
pub fn mark_process_start() {
    PROCESS_START.get_or_init(std::time::Instant::now);
}

/// Writes `line` and a newline to standard error in one `write`: under
/// `mpirun` every rank's standard error reaches one terminal, and Rust's
/// unbuffered `eprintln!` writes each formatted piece on its own, so two
/// ranks' messages interleaved letter by letter (seen in CI). A pipe keeps
/// a write of up to `PIPE_BUF` (4096) bytes whole.
pub fn eprint_line(line: &str) {
    use std::io::Write;
    let mut whole = String::with_capacity(line.len() + 1);
    whole.push_str(line);
    whole.push('\n');
    // Nothing useful is left to do if standard error is gone.
    let _ = std::io::stderr().lock().write_all(whole.as_bytes());
}

/// Seconds since [`mark_process_start`] (or since the first call, if it was never marked).
pub fn process_seconds() -> f64 {
    PROCESS_START
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_secs_f64()
}
