//! `mpsph resolve`: reloads a linear system written in PETSc binary format
//! (a failed pressure solve's `ppe_failed_A.bin`, `ppe_failed_b.bin`) and
//! solves it again with the pressure solve's defaults and any PETSc options,
//! so that a failure can be studied, and a fix tried, without the run.

use crate::petsc::{Ksp, KspConfig, Matrix, NullSpace, Session, SolveStats, Vector};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ResolveArgs {
    /// The matrix A, PETSc binary format (`MatLoad`).
    #[arg(long)]
    pub matrix: PathBuf,
    /// The right-hand side b, PETSc binary format (`VecLoad`).
    #[arg(long)]
    pub rhs: PathBuf,
    /// A is singular with the constant null space (pure Neumann, periodic):
    /// attach it and make b consistent, as the pressure solve does.
    #[arg(long)]
    pub null_space: bool,
    /// A is not symmetric: the default Krylov method is GMRES, not CG.
    #[arg(long)]
    pub nonsymmetric: bool,
    /// Dimension of the problem (BoomerAMG strong threshold 0.25 in 2D, 0.5 in 3D).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    pub dim: u8,
    /// Relative tolerance (the scene's `pressure.rtol`; `-ksp_rtol` overrides).
    #[arg(long, default_value_t = 1e-6)]
    pub rtol: f64,
}

/// What `resolve` found.
pub struct Resolved {
    pub stats: SolveStats,
    pub solver: String,
    /// `‖b − A x‖₂ / ‖b‖₂`, computed apart from the KSP's own norm.
    pub true_relative_residual: f64,
    pub unknowns: usize,
}

/// Loads, solves and prints; an error when the solve did not converge.
pub fn run(session: &Session, args: &ResolveArgs) -> Result<()> {
    let r = resolve(session, args)?;
    let line = format!(
        "{} unknowns, solver {}: {} iterations, residual norm {:.6e}, true relative residual {:.3e}, converged reason {}",
        r.unknowns, r.solver, r.stats.iterations, r.stats.residual_norm, r.true_relative_residual, r.stats.reason
    );
    if session.rank() == 0 {
        println!("{line}");
    }
    if !r.stats.reason.converged() {
        bail!("the solve diverged: {}", r.stats.reason);
    }
    Ok(())
}

/// Loads `A`, `b` and solves `A x = b` from `x = 0`.
pub fn resolve(session: &Session, args: &ResolveArgs) -> Result<Resolved> {
    if !(args.rtol > 0.0 && args.rtol < 1.0) {
        bail!("--rtol {}: a relative tolerance lies in (0, 1)", args.rtol);
    }
    let mut a = Matrix::load_binary(session, &args.matrix)
        .with_context(|| format!("cannot load the matrix {} (PETSc binary)", args.matrix.display()))?;
    let mut b = Vector::load_binary(session, &args.rhs)
        .with_context(|| format!("cannot load the right-hand side {} (PETSc binary)", args.rhs.display()))?;
    let n = a.global_rows();
    if b.global_len() != n {
        bail!(
            "{} has {} rows but {} has {} entries",
            args.matrix.display(),
            n,
            args.rhs.display(),
            b.global_len()
        );
    }
    a.set_symmetric(!args.nonsymmetric)?;
    let _ns = if args.null_space {
        let ns = NullSpace::constant(session)?;
        a.set_null_space(&ns, true)?;
        ns.remove_from(&mut b)?;
        Some(ns)
    } else {
        None
    };
    let mut config = KspConfig::pressure(!args.nonsymmetric, args.dim == 3);
    config.rtol = args.rtol;
    let mut ksp = Ksp::new(session, config)?;
    ksp.set_operators(&a)?;
    let mut x = b.duplicate()?;
    x.fill(0.0)?;
    // A negative reason is an error from `solve`; the stats are kept either way.
    let outcome = ksp.solve(&b, &mut x);
    let stats = match (outcome, ksp.last_stats()) {
        (Ok(s), _) => s,
        (Err(_), Some(s)) => s.clone(),
        (Err(e), None) => return Err(e).context("the solve stopped before it ran"),
    };
    let mut ax = b.duplicate()?;
    a.mult(&x, &mut ax)?;
    ax.axpy(-1.0, &b)?;
    let bn = b.norm2()?;
    let true_relative_residual = ax.norm2()? / if bn > 0.0 { bn } else { 1.0 };
    Ok(Resolved {
        stats,
        solver: ksp.describe()?,
        true_relative_residual,
        unknowns: n,
    })
}
