//! `mpsph poisson`: the PETSc stack end to end (issue 2).

pub mod common;
use common::*;

fn solve_json(name: &str, args: &[&str], petsc: &[&str]) -> serde_json::Value {
    let dir = scratch(name);
    let json = dir.join("r.json");
    let mut c = mpsph();
    c.arg("poisson").args(args).arg("--json").arg(&json);
    if !petsc.is_empty() {
        c.arg("--").args(petsc);
    }
    let (ok, out, err) = run(&mut c);
    assert!(ok, "mpsph poisson {args:?} -- {petsc:?} failed:\n{out}\n{err}");
    read_json(&json)
}

fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("no number {key} in {v}"))
}

/// Observed orders between successive resolutions.
fn orders(results: &serde_json::Value) -> Vec<f64> {
    let r = results.as_array().unwrap();
    r.windows(2)
        .map(|w| (f(&w[0], "error_max") / f(&w[1], "error_max")).ln() / (f(&w[1], "n") / f(&w[0], "n")).ln())
        .collect()
}

/// The 5-point Laplacian is second order: the max error falls by 4 per
/// halving of h. Between n = 16 and 64 the next term of the expansion,
/// O(h⁴)/O(h²) ≈ (πh)²/12 < 0.3 %, shifts the order by less than 0.05.
#[test]
fn dirichlet_error_falls_at_second_order() {
    let r = solve_json("dirichlet_order", &["--n", "16,32,64"], &[]);
    for o in orders(&r) {
        assert!((o - 2.0).abs() < 0.1, "observed order {o}, expected 2");
    }
    for p in r.as_array().unwrap() {
        assert_eq!(p["reason"], "KSP_CONVERGED_RTOL");
        assert_eq!(p["solver"], "cg + hypre", "default solver is CG + BoomerAMG");
    }
}

/// Pure Neumann: singular operator, constant null space attached and the
/// right-hand side made consistent; the error (up to a constant) is second order.
#[test]
fn neumann_converges_with_null_space() {
    let r = solve_json("neumann_order", &["--n", "16,32,64", "--boundary", "neumann"], &[]);
    for o in orders(&r) {
        assert!((o - 2.0).abs() < 0.1, "observed order {o}, expected 2");
    }
    for p in r.as_array().unwrap() {
        assert!(p["reason"].as_str().unwrap().starts_with("KSP_CONVERGED"));
    }
}

/// BoomerAMG, GAMG, ML and MUMPS all solve the same discrete system: their
/// discretisation errors agree far below the error itself (rtol 1e-10 times
/// the condition number ≈ 4n²/π² ≈ 6.6e3 at n = 128 gives < 1e-6 relative).
#[test]
fn option_sets_reach_the_same_discrete_solution() {
    let sets: [(&str, &[&str]); 4] = [
        ("hypre", &[]),
        ("gamg", &["-pc_type", "gamg"]),
        ("ml", &["-pc_type", "ml"]),
        (
            "mumps",
            &[
                "-ksp_type",
                "preonly",
                "-pc_type",
                "lu",
                "-pc_factor_mat_solver_type",
                "mumps",
            ],
        ),
    ];
    let mut errors = Vec::new();
    for (name, opts) in sets {
        let r = solve_json(&format!("sets_{name}"), &["--n", "128"], opts);
        let p = &r[0];
        assert!(
            p["reason"].as_str().unwrap().starts_with("KSP_CONVERGED"),
            "{name}: {p}"
        );
        errors.push((name, f(p, "error_max")));
    }
    let reference = errors[3].1; // the direct solve
    for (name, e) in errors {
        assert!(
            (e - reference).abs() <= 1e-6 * reference,
            "{name}: error {e} vs direct {reference}"
        );
    }
}

#[test]
fn ksp_view_shows_boomeramg() {
    let (ok, out, err) = run(mpsph().args(["poisson", "--n", "64", "--", "-ksp_view"]));
    assert!(ok, "{err}");
    assert!(
        out.contains("HYPRE BoomerAMG"),
        "-ksp_view output lacks BoomerAMG:\n{out}"
    );
    assert!(out.contains("HMIS"), "default coarsening HMIS not applied:\n{out}");
}

#[test]
fn user_options_override_defaults() {
    let (ok, out, err) = run(mpsph().args([
        "poisson",
        "--n",
        "32",
        "--",
        "-ksp_type",
        "gmres",
        "-pc_hypre_boomeramg_coarsen_type",
        "Falgout",
        "-ksp_view",
        // Read in PetscFinalize, after mpsph's report: not unused either.
        "-options_left",
    ]));
    assert!(ok, "{err}");
    assert!(out.contains("solver gmres + hypre"), "{out}");
    assert!(out.contains("Falgout"), "user coarsening not applied:\n{out}");
    assert!(
        !err.contains("never used"),
        "an applied option was reported unused:\n{err}"
    );
}

#[test]
fn a_solve_that_cannot_converge_exits_nonzero_with_reason() {
    let (ok, _out, err) = run(mpsph().args([
        "poisson",
        "--n",
        "64",
        "--",
        "-ksp_type",
        "richardson",
        "-pc_type",
        "none",
        "-ksp_max_it",
        "3",
    ]));
    assert!(!ok, "a diverged solve must fail the run");
    assert!(
        err.contains("KSP_DIVERGED_ITS"),
        "converged reason missing from the message:\n{err}"
    );
}

#[test]
fn unused_options_are_reported() {
    let (ok, _out, err) = run(mpsph().args(["poisson", "--n", "16", "--", "-ksp_tpye", "cg"]));
    assert!(ok, "{err}");
    assert!(
        err.contains("-ksp_tpye") && err.contains("never used"),
        "misspelt option not reported:\n{err}"
    );
}

/// PETSC_OPTIONS reaches the database like command-line options.
#[test]
fn petsc_options_environment_is_read() {
    let (ok, out, err) = run(mpsph()
        .args(["poisson", "--n", "16"])
        .env("PETSC_OPTIONS", "-ksp_type bcgs"));
    assert!(ok, "{err}");
    assert!(out.contains("solver bcgs + hypre"), "{out}");
}

/// One rank and two ranks solve the same problem to solver tolerance:
/// with rtol 1e-10 and κ ≈ 4n²/π² ≈ 1.7e3 (n = 64) the solutions differ by
/// at most 2κ·rtol ≈ 3.4e-7 relative.
#[test]
fn one_and_two_ranks_agree() {
    let dir = scratch("mpi");
    let mut out = Vec::new();
    for ranks in [1, 2] {
        let json = dir.join(format!("r{ranks}.json"));
        let (ok, o, e) = run(mpirun(ranks).args(["poisson", "--n", "64", "--json"]).arg(&json));
        assert!(ok, "mpirun -n {ranks} failed:\n{o}\n{e}");
        let r = read_json(&json);
        assert_eq!(r[0]["ranks"].as_u64(), Some(ranks as u64));
        out.push(r[0].clone());
    }
    let bound = 2.0 * 4.0 * 64.0f64.powi(2) / std::f64::consts::PI.powi(2) * 1e-10;
    for key in ["solution_norm2", "solution_sum", "error_max"] {
        let (a, b) = (f(&out[0], key), f(&out[1], key));
        let rel = (a - b).abs() / a.abs().max(b.abs());
        assert!(
            rel <= bound,
            "{key}: 1 rank {a}, 2 ranks {b}, relative {rel:.2e} > {bound:.2e}"
        );
    }
}
