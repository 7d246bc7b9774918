//! The process's threads: rayon's global pool, sized once at start.

/// Sizes rayon's pool: `--threads`, else `RAYON_NUM_THREADS`, else the
/// machine's cores divided among `ranks` MPI ranks (at least one each). The
/// count is also exported as `RAYON_NUM_THREADS`, so that the runs a study
/// starts inherit it.
pub fn init(threads: Option<usize>, ranks: usize) -> anyhow::Result<()> {
    if threads == Some(0) {
        anyhow::bail!("--threads must be at least 1 (got 0)");
    }
    // Rayon's meaning: unset or 0 is every core; anything else must be a count.
    let from_env = match std::env::var("RAYON_NUM_THREADS") {
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) => Some(n),
            Err(_) => anyhow::bail!("RAYON_NUM_THREADS={v:?}: give a whole number of threads (0 or unset: every core)"),
        },
        Err(_) => None,
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let n = match threads.or(from_env).filter(|&n| n > 0) {
        Some(n) => n,
        None => (cores / ranks.max(1)).max(1),
    };
    // More threads than this only wait on each other (a thousand took 60
    // times as long as one on a small scene): a typing error.
    let most = 8 * cores;
    if n > most {
        anyhow::bail!(
            "{} threads: this machine has {cores} cores; give at most {most} (--threads or RAYON_NUM_THREADS)",
            n
        );
    }
    std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    // The main thread (PETSc's) is worker 0: a parallel loop runs on it, with
    // no hand-over to a pool thread and back, and on one thread nothing
    // else runs at all, not even a pool thread spinning while PETSc solves.
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .use_current_thread()
        .build_global()
        .map_err(|e| anyhow::anyhow!("cannot start {n} threads: {e}"))
}
