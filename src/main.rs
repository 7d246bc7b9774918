//! The `mpsph` command line: parses arguments and dispatches to `commands`.

use clap::{Parser, Subcommand};
use mpsph::commands;
use mpsph::petsc::Session;
use std::process::ExitCode;

const PETSC_HELP: &str = "\
PETSc options:
  Everything after `--` goes to PETSc's options database, as do the
  PETSC_OPTIONS environment variable and `-options_file FILE`:
      mpsph poisson --n 256 -- -ksp_view -pc_type gamg
  Options prefixes (one per linear solve):
      (none)      the pressure Poisson solve: -ksp_type, -pc_type, -ksp_rtol,
                  -pc_hypre_boomeramg_*, -ksp_monitor, -ksp_view, ...
      -viscous_   the implicit viscous solve, where a scene asks for one
  Defaults (each overridden by any option you give): CG for a symmetric
  operator, GMRES otherwise; -pc_type hypre (BoomerAMG) with
  -pc_hypre_boomeramg_coarsen_type HMIS -pc_hypre_boomeramg_interp_type ext+i
  -pc_hypre_boomeramg_P_max 4 (strong threshold 0.25 in 2D, 0.5 in 3D);
  CG stops on the true residual ||b - A x|| <= rtol ||b||
  (-ksp_norm_type unpreconditioned unless you give -ksp_norm_type;
  the same for -viscous_).
  -log_view, -help and -options_left behave as in any PETSc program; options
  no solver read are reported at the end of the run.
Parallel runs: mpirun -n K mpsph run ... (each rank owns the particles of its
  part of the domain; halos, migration and the PPE rows through PETSc);
--threads N for the particle stages of each rank (same bits on any count).";

#[derive(Parser, Debug)]
#[command(name = "mpsph", version, about = "MPS and ISPH incompressible free-surface particle flows, pressure solved by PETSc", after_help = PETSC_HELP)]
struct Cli {
    /// Threads per process for the particle stages (neighbours, operators,
    /// assembly, shifting). Default: RAYON_NUM_THREADS, else every core, shared
    /// among the MPI ranks of the run. Results are bit-identical for any count.
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Manufactured-solution Poisson problem: the smoke test of the PETSc stack.
    Poisson {
        #[command(flatten)]
        args: commands::poisson::PoissonArgs,
        /// PETSc options (after `--`).
        #[arg(last = true, allow_hyphen_values = true)]
        petsc: Vec<String>,
    },
    /// Run a scene (default: the built-in dam break) and report its error and run time.
    Run {
        #[command(flatten)]
        args: commands::run::RunArgs,
        /// PETSc options (after `--`).
        #[arg(last = true, allow_hyphen_values = true)]
        petsc: Vec<String>,
    },
    /// An MPS weight or SPH kernel, its moments, MPS constants and derived kernels.
    Kernels(commands::kernels::KernelsArgs),
    /// Consistency study of MPS operators as l0 → 0 (Souto-Iglesias et al. 2013).
    Consistency(commands::consistency::ConsistencyArgs),
    /// Error against run time over resolutions and methods (each point a subprocess run).
    Study {
        #[command(flatten)]
        args: commands::study::StudyArgs,
        /// PETSc options for every point (after `--`).
        #[arg(last = true, allow_hyphen_values = true)]
        petsc: Vec<String>,
    },
    /// One scene with each PETSc option set of a file: iterations, times, errors, failures.
    Compare {
        #[command(flatten)]
        args: commands::compare::CompareArgs,
        /// PETSc options added to every set (after `--`).
        #[arg(last = true, allow_hyphen_values = true)]
        petsc: Vec<String>,
    },
    /// Re-solve a linear system dumped in PETSc binary format (a failed pressure solve).
    Resolve {
        #[command(flatten)]
        args: commands::resolve::ResolveArgs,
        /// PETSc options (after `--`).
        #[arg(last = true, allow_hyphen_values = true)]
        petsc: Vec<String>,
    },
    /// Stiff and extreme scenes, each with a pass criterion; table + plots.
    Stress(commands::stress::StressArgs),
    /// Each free-surface stabilisation or option, measured on the dam break, the hydrostatic tank and Lobovský's P1.
    Variants(commands::variants::VariantsArgs),
}

/// Runs a command that needs PETSc: starts the session, reports options no
/// solver read, and on any error in a parallel run aborts every rank.
fn with_petsc(petsc: &[String], threads: Option<usize>, f: impl FnOnce(&Session) -> anyhow::Result<()>) -> ExitCode {
    let session = match Session::init(petsc) {
        Ok(s) => s,
        Err(e) => return report(&e.into()),
    };
    if let Err(e) = mpsph::threads::init(threads, session.size()) {
        return report(&e);
    }
    let code = match f(&session) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let together = e.downcast_ref::<mpsph::parallel::Collective>().is_some()
                || e.downcast_ref::<commands::run::Interrupted>().is_some();
            if session.size() > 1 && !together {
                mpsph::eprint_line(&format!("error (rank {}): {e:#}", session.rank()));
                session.abort(1);
            }
            // Said before the barrier: once one rank has left with an error,
            // mpirun ends the others, perhaps before they would have said it.
            report(&e)
        }
    };
    if session.size() > 1 {
        // No rank leaves before rank 0 has written everything: mpirun ends the
        // whole job (SIGTERM, then SIGKILL) once one rank exits with an error.
        if let Err(e) = session.barrier() {
            return report(&e.into());
        }
    }
    if session.rank() == 0 {
        match session.unused_options() {
            Ok(left) => {
                for o in left {
                    eprintln!("WARNING: PETSc option `{o}` was given but never used (misspelt, or for a solver this run does not have)");
                }
            }
            Err(e) => return report(&e.into()),
        }
    }
    code
}

/// Prints `e` as the command's error and gives its exit code: 128 + the
/// signal for a run a signal stopped, as a shell reports a job, else 1.
fn report(e: &anyhow::Error) -> ExitCode {
    mpsph::eprint_line(&format!("error: {e:#}"));
    let signal = e
        .downcast_ref::<commands::run::Interrupted>()
        .map(|i| i.signal)
        .or_else(|| {
            e.downcast_ref::<mpsph::study::point::PointInterrupted>()
                .map(|i| i.signal)
        });
    match signal {
        Some(s) => ExitCode::from((128 + s).clamp(0, 255) as u8),
        None => ExitCode::FAILURE,
    }
}

/// Started without a launcher (no `mpirun`), the process is an MPI singleton
/// that talks to nobody but itself, yet OpenMPI 4.1's `MPI_Init` forks an
/// `orted` daemon for it (0.13 s) and probes UCX (0.19 s, sleeping in
/// 125 µs steps) of a 0.43 s start (docs/PETSC.md). An isolated singleton
/// with the `ob1` messaging layer over `self` skips both; a user's own
/// setting of any of these, or a launcher, wins.
fn tune_mpi_singleton() {
    const LAUNCHED: [&str; 4] = ["OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"];
    if LAUNCHED.iter().any(|v| std::env::var_os(v).is_some()) {
        return;
    }
    for (name, value) in [
        ("OMPI_MCA_ess_singleton_isolated", "1"),
        ("OMPI_MCA_pml", "ob1"),
        ("OMPI_MCA_btl", "self"),
    ] {
        if std::env::var_os(name).is_none() {
            // Before any thread exists and before MPI reads its environment.
            std::env::set_var(name, value);
        }
    }
}

/// This process's rank and the number of ranks, when a launcher (mpirun,
/// srun, hydra) started it: read from the environment the launcher sets.
fn launched_ranks() -> Option<(usize, usize)> {
    let var = |name: &str| std::env::var(name).ok()?.parse::<usize>().ok();
    [
        ("OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"),
        ("PMI_RANK", "PMI_SIZE"),
        ("PMIX_RANK", "PMIX_SIZE"),
    ]
    .iter()
    .find_map(|(r, n)| Some((var(r)?, var(n)?)))
}

fn main() -> ExitCode {
    mpsph::mark_process_start();
    mpsph::memory::restore_allocator();
    tune_mpi_singleton();
    let cli = Cli::parse();
    let threads = cli.threads;
    let one_rank = |f: &dyn Fn() -> anyhow::Result<()>| {
        if let Some((rank, size)) = launched_ranks().filter(|&(_, size)| size > 1) {
            // Each rank would run the whole command into the same files (a
            // study's children into the same folders): refused, said once.
            if rank == 0 {
                mpsph::eprint_line(&format!(
                    "error: this command runs on one process (its runs are child processes of their own); it was started as {size} MPI ranks: start it without mpirun"
                ));
            }
            return ExitCode::FAILURE;
        }
        match mpsph::threads::init(threads, 1).and_then(|_| f()) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => report(&e),
        }
    };
    match cli.command {
        Command::Poisson { args, petsc } => with_petsc(&petsc, threads, |s| commands::poisson::run(s, &args)),
        Command::Run { args, petsc } => with_petsc(&petsc, threads, |s| commands::run::run(s, &args).map(|_| ())),
        Command::Kernels(args) => one_rank(&|| commands::kernels::run(&args)),
        Command::Consistency(args) => one_rank(&|| commands::consistency::run(&args)),
        Command::Study { args, petsc } => one_rank(&|| commands::study::run(&args, &petsc)),
        Command::Compare { args, petsc } => one_rank(&|| commands::compare::run(&args, &petsc)),
        Command::Resolve { args, petsc } => with_petsc(&petsc, threads, |s| commands::resolve::run(s, &args)),
        Command::Stress(args) => one_rank(&|| commands::stress::run(&args)),
        Command::Variants(args) => one_rank(&|| commands::variants::run(&args)),
    }
}
