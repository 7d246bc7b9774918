//! `mpsph poisson`: the manufactured Poisson problem, one or several resolutions.

use crate::petsc::Session;
use crate::poisson::{self, Boundary, PoissonResult};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PoissonArgs {
    /// Unknowns per side; a comma list (e.g. 32,64,128) prints the observed order.
    #[arg(long, value_delimiter = ',', default_value = "256")]
    pub n: Vec<usize>,
    /// Boundary condition: Dirichlet, or pure Neumann (singular, constant null space).
    #[arg(long, value_enum, default_value = "dirichlet")]
    pub boundary: Boundary,
    /// Relative tolerance of the solve (`-ksp_rtol` after `--` overrides it).
    #[arg(long, default_value_t = 1e-10)]
    pub rtol: f64,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(session: &Session, args: &PoissonArgs) -> Result<()> {
    if !(args.rtol > 0.0 && args.rtol < 1.0) {
        anyhow::bail!("--rtol {}: a relative tolerance lies in (0, 1)", args.rtol);
    }
    let root = session.rank() == 0;
    let mut results: Vec<PoissonResult> = Vec::new();
    for &n in &args.n {
        let r = poisson::solve(session, n, args.boundary, args.rtol)?;
        if root {
            if results.is_empty() {
                println!(
                    "poisson ({:?}, {} rank{}, solver {}):",
                    r.boundary,
                    r.ranks,
                    if r.ranks == 1 { "" } else { "s" },
                    r.solver
                );
                println!(
                    "{:>6} {:>10} {:>12} {:>12} {:>6} {:>5} {:>26} {:>9} {:>9} {:>9}",
                    "n", "unknowns", "err_max", "err_l2", "order", "its", "reason", "assemb_s", "setup_s", "solve_s"
                );
            }
            let order = results
                .last()
                .map(|p| (p.error_max / r.error_max).ln() / (r.n as f64 / p.n as f64).ln())
                .map(|o| format!("{o:.2}"))
                .unwrap_or_else(|| "-".into());
            println!(
                "{:>6} {:>10} {:>12.4e} {:>12.4e} {:>6} {:>5} {:>26} {:>9.4} {:>9.4} {:>9.4}",
                r.n,
                r.unknowns,
                r.error_max,
                r.error_l2,
                order,
                r.iterations,
                r.reason,
                r.assembly_seconds,
                r.setup_seconds,
                r.solve_seconds
            );
        }
        results.push(r);
    }
    if let (Some(path), true) = (&args.json, root) {
        crate::output::write_atomic(path, serde_json::to_string_pretty(&results)?.as_bytes())?;
    }
    Ok(())
}
