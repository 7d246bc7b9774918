//! The projection solver on the shipped scenes (issue 4). Each run is its own
//! `mpsph` process; tolerances are the acceptance figures, which come
//! from the references (Martin & Moyce 1952, Morris et al. 1997, analytic
//! Taylor–Green and hydrostatic solutions).

pub mod common;
use common::*;
use mpsph::output::read_vtu;
use std::path::{Path, PathBuf};

/// A shipped scene by name, or a scene file by path.
fn scene(name: &str) -> PathBuf {
    if name.ends_with(".toml") {
        return PathBuf::from(name);
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(format!("{name}.toml"))
}

/// Runs a scene into a fresh folder; returns (summary, folder).
fn run_scene(test: &str, scene_name: &str, args: &[&str], petsc: &[&str]) -> (serde_json::Value, PathBuf) {
    let dir = scratch(test);
    let mut c = mpsph();
    c.arg("run")
        .arg(scene(scene_name))
        .arg("--quiet")
        .arg("--out")
        .arg(&dir)
        .args(args);
    if !petsc.is_empty() {
        c.arg("--").args(petsc);
    }
    let (ok, out, err) = run(&mut c);
    assert!(ok, "mpsph run {scene_name} {args:?} failed:\n{out}\n{err}");
    (read_json(&dir.join("summary.json")), dir)
}

/// The shipped tank (l0 = 0.0025 m, H = 0.2 m) at rest: a bottom error of
/// `l0/(2H)` to solver tolerance, and no noise beyond 1e-6 of ρgH.
fn tank_is_exact_up_to_the_surface_offset(s: &serde_json::Value) {
    let (l0, h) = (0.0025, 0.2);
    let e = metric(s, "mean_bottom_pressure_error");
    assert!(
        (e - l0 / (2.0 * h)).abs() < 1e-6,
        "bottom pressure error {e}, expected l0/2H = {}",
        l0 / (2.0 * h)
    );
    let noise = metric(s, "pressure_noise");
    assert!(noise < 1e-6, "pressure noise {noise} of ρgH in a tank at rest");
}

/// At rest the shipped scheme is exact but for the free surface's place:
/// `P = 0` at the surface particles' centres, `l0/2` below the top of the
/// water, so the bottom pressure is `ρ g (H − l0/2)` (README, "Hydrostatic
/// tank"): an error of `l0/(2H)` to solver tolerance, and no noise beyond it.
#[test]
fn hydrostatic_bottom_pressure_is_exact_up_to_the_surface_offset() {
    let (s, _) = run_scene("hydrostatic", "hydrostatic", &["--end", "1.0"], &[]);
    tank_is_exact_up_to_the_surface_offset(&s);
    assert!(metric(&s, "pressure_gradient_error") < 1e-6, "{s}");
    assert_eq!(s["metrics"]["particles_outside_tank"], 0, "a particle leaked: {s}");
    assert!(s["wall_crossings"].is_u64(), "wall crossings not reported: {s}");
}

/// The README: with the renormalised gradient (Randles & Libersky 1996) the
/// Taylor–Green error converges, 1.8 % at 50 × 50 and 0.75 % at 80 × 80 (t = 0.5 s),
/// where the plain operators stall near 1.2 %. Each within a quarter of its
/// figure, and the finer one at least 1.6^1.5 ≈ 2.0 times better: faster than
/// first order (1.6; the figures' ratio is 2.4, order 1.9).
#[test]
fn renormalised_taylor_green_converges_as_the_readme_says() {
    let file = shipped_scene_with(
        "taylor_green",
        "method",
        "gradient_correction = \"renormalised\"",
        "tg_renormalised_scene",
    );
    let f = file.to_str().unwrap();
    let mut err = Vec::new();
    for (n, spacing, claim) in [(50, "0.02", 0.018), (80, "0.0125", 0.0075)] {
        let (s, _) = run_scene(
            &format!("tg_renormalised_{n}"),
            f,
            &["--spacing", spacing, "--end", "0.5"],
            &[],
        );
        assert_eq!(s["fluid_particles"], n * n);
        let e = metric(&s, "l1_speed_error");
        assert!(
            e < 1.25 * claim,
            "renormalised Taylor–Green at {n}²: L1 {e}, README {claim}"
        );
        err.push(e);
    }
    assert!(
        err[0] > 1.6f64.powf(1.5) * err[1],
        "less than order 1.5 from 50² to 80²: {err:?}"
    );
}

#[test]
fn taylor_green_l1_error_near_the_readme_figure_at_one_second() {
    let (s, _) = run_scene("taylor_green", "taylor_green", &["--end", "1.0"], &[]);
    assert_eq!(s["fluid_particles"], 2500, "the scene is 50 × 50");
    // The README's figure is 1.2 % (1.06–1.22 % with the solve's tolerance
    // and stopping test): within a quarter of it.
    let e = metric(&s, "l1_speed_error");
    assert!(e < 1.25 * 0.012, "Taylor–Green L1 error {e} at t = 1 s: README 1.2 %");
    // A periodic box without walls or free surface computes neither.
    assert_eq!(
        s["stages_run"]["free_surface"], 0,
        "free-surface detection ran in a periodic box"
    );
    assert_eq!(s["stages_run"]["walls"], 0, "wall stages ran without walls");
    assert_eq!(s["stages_run"]["body_force"], 0, "a body force was applied without one");
    assert!(s["stages_run"]["viscous"].as_u64().unwrap() > 0);
}

/// The work–precision scene (README "Benchmarks", issue 10): the error of
/// PySPH's ISPH at 100 × 100, 0.41 %, is reached at 68 × 68 (0.28 %; 0.18–0.33 %
/// over the shifting coefficients 1–2.5 and the perturbed starts measured); the
/// test holds it to PySPH's figure. The scene names its solver
/// (`pressure.petsc_options`); an option on the command line wins over it.
#[test]
fn taylor_green_isph_reaches_pysphs_error_at_68_across() {
    let (s, _) = run_scene("tg_isph", "taylor_green_isph", &[], &[]);
    assert_eq!(s["fluid_particles"], 4624, "the scene is 68 × 68");
    let e = metric(&s, "l1_speed_error");
    assert!(
        e <= 0.0041,
        "L1 speed error {e} at t = 0.5 above PySPH's 0.41 % at 100 × 100"
    );
    assert_eq!(
        s["solver"], "cg + bjacobi",
        "the scene's petsc_options were not used: {s}"
    );
    let (s, _) = run_scene(
        "tg_isph_cli",
        "taylor_green_isph",
        &["--end", "0.01"],
        &["-pc_type", "jacobi"],
    );
    assert_eq!(
        s["solver"], "cg + jacobi",
        "the command line did not win over the scene: {s}"
    );
    // PETSC_OPTIONS, too, is the user's and wins.
    let dir = scratch("tg_isph_env");
    let mut c = mpsph();
    c.env("PETSC_OPTIONS", "-pc_type sor")
        .arg("run")
        .arg(scene("taylor_green_isph"))
        .args(["--quiet", "--end", "0.01", "--out"])
        .arg(&dir);
    let (ok, out, err) = run(&mut c);
    assert!(ok, "{out}\n{err}");
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["solver"], "cg + sor", "PETSC_OPTIONS did not win over the scene: {s}");
}

/// A scene's PETSc option that no solver reads is reported like the user's own.
#[test]
fn a_misspelt_scene_solver_option_is_reported() {
    let base = std::fs::read_to_string(scene("taylor_green_isph")).unwrap();
    let file = scratch("tg_isph_typo_scene").with_extension("toml");
    let typo = base.replace("-sub_pc_type icc", "-sub_pc_typo icc");
    assert_ne!(typo, base, "test setup: the scene has no -sub_pc_type");
    std::fs::write(&file, typo).unwrap();
    let dir = scratch("tg_isph_typo");
    let mut c = mpsph();
    c.arg("run")
        .arg(&file)
        .args(["--quiet", "--end", "0.01", "--out"])
        .arg(&dir);
    let (ok, out, err) = run(&mut c);
    assert!(ok, "{out}\n{err}");
    assert!(
        err.contains("-sub_pc_typo icc") && err.contains("never used"),
        "no warning: {err}"
    );
    // The scene's other option, which the solver did read, is not reported.
    assert!(
        !err.contains("-pc_type bjacobi"),
        "a scene option the solver read was reported unused: {err}"
    );
}

#[test]
fn dam_break_front_follows_the_experiment_to_the_far_wall() {
    // The shipped scene at l0 = a/40 to its end (README, "Free-surface flows"):
    // every Table 2 point until the front reaches the far wall.
    let (s, _) = run_scene("dam_break", "dam_break", &[], &[]);
    assert_eq!(s["status"], "finished");
    assert!(s["metrics"]["front_points_compared"].as_u64().unwrap() >= 12, "{s}");
    let mm = metric(&s, "front_rms_error");
    let ko = metric(&s, "front_rms_error_vs_ko1996_mps");
    assert!(mm < 0.15, "front RMS error {mm} ≥ 15% of Martin & Moyce Table 2");
    assert!(ko < 0.03, "front RMS error {ko} ≥ 3% of Koshizuka & Oka's MPS front");
    let spray = metric(&s, "spray_fraction_max_before_impact");
    assert!(spray < 0.01, "spray fraction {spray} ≥ 1 % before the impact");
}

#[test]
fn poiseuille_centreline_near_the_readme_figure() {
    let (s, _) = run_scene("poiseuille", "poiseuille", &["--end", "1.0"], &[]);
    let e = metric(&s, "centreline_velocity_error");
    // The README's figure is 1.4 %: within a quarter of it.
    assert!(
        e < 1.25 * 0.014,
        "centre-line velocity error {e} of the series solution: README 1.4 %"
    );
    assert_eq!(
        s["stages_run"]["free_surface"], 0,
        "free-surface detection ran in a channel"
    );
}

#[test]
fn closed_tank_converges_with_null_space_and_hydrostatic_gradient() {
    // Every step's solve converged (a negative reason stops the run), so the run's success is the first check.
    let (s, dir) = run_scene("closed_tank", "closed_tank", &[], &[]);
    // Hydrostatic is the discrete solution: what is left is the solve's
    // tolerance (rtol 1e-6), in the gradient and in the mean's drift.
    let e = metric(&s, "pressure_gradient_error");
    assert!(e < 1e-6, "closed-tank pressure gradient error {e} ≥ rtol of ρg");
    let drift = metric(&s, "mean_pressure_drift");
    assert!(drift < 1e-6, "mean pressure drifted by {drift} of ρgH");
    assert_eq!(
        s["stages_run"]["free_surface"], 0,
        "free-surface detection ran in a closed tank"
    );
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let reasons: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').nth(5).unwrap()).collect();
    assert!(
        !reasons.is_empty() && reasons.iter().all(|r| r.starts_with("KSP_CONVERGED")),
        "{reasons:?}"
    );
}

/// At ν = 0 the viscous step never runs.
#[test]
fn inviscid_scene_skips_the_viscous_step() {
    let text = std::fs::read_to_string(scene("closed_tank"))
        .unwrap()
        .replace("viscosity = 1.0e-6", "viscosity = 0.0");
    let dir = scratch("inviscid");
    let path = dir.join("inviscid.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.join("out");
    let (ok, o, e) = run(mpsph()
        .arg("run")
        .arg(&path)
        .args(["--quiet", "--max-steps", "5", "--out"])
        .arg(&out));
    assert!(ok, "{o}\n{e}");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["stages_run"]["viscous"], 0, "the viscous step ran at ν = 0: {s}");
    assert_eq!(s["stages_run"]["wall_velocities"], 0);
}

/// The ISPH twin of an MPS weight reproduces the MPS run (paper §5). The twin
/// is a plain ISPH run on tables of `W_Σ`, `W_∇`, `W_Δ` built by quadrature
/// (nothing in it reads `w`), accurate to 3e-9 of each kernel's scale: after
/// 200 dam-break steps of 2e-4 s with -ksp_rtol 1e-12, positions agree to
/// 3e-9 l0 and pressures to 3e-9 of the largest pressure (measured 1e-10 and
/// 2e-10). `tests/operators.rs` shows a coarse table failing the same check.
/// (Later, once the splash has particles at the free-surface threshold, a
/// flag flipped by round-off parts the two runs locally. The shipped scene's
/// weight is a kernel's, whose twin is the kernel: `tests/free_surface.rs`.)
#[test]
fn isph_twin_matches_mps_on_the_dam_break() {
    let dir = scratch("twin_scene");
    let text = std::fs::read_to_string(scene("dam_break"))
        .unwrap()
        .lines()
        .map(|l| {
            if l.starts_with("courant") {
                "courant = 0.2\ndt_max = 2.0e-4".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(dir.join("twin.toml"), text).unwrap();
    let mut frames = Vec::new();
    for m in ["mps", "isph-twin"] {
        let (s, dir) = run_scene(
            &format!("twin_{m}"),
            dir.join("twin.toml").to_str().unwrap(),
            &["--method", m, "--weight", "cubic", "--max-steps", "200"],
            &["-ksp_rtol", "1e-12"],
        );
        assert_eq!(s["steps"], 200);
        if m == "isph-twin" {
            assert!(
                s["method"].as_str().unwrap().contains("tables of W_Σ"),
                "{}",
                s["method"]
            );
        }
        frames.push(read_vtu(&last_frame(&dir)).unwrap().particles);
    }
    let (a, b) = (&frames[0], &frames[1]);
    let l0 = 0.00365;
    let p_max = a.p.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert!(p_max > 0.0);
    let dx = a.x.iter().zip(&b.x).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
    let dp = a.p.iter().zip(&b.p).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(dx <= 3e-9 * l0, "positions differ by {dx} m");
    assert!(dp <= 3e-9 * p_max, "pressures differ by {dp} Pa (max {p_max})");
}

/// Each of the five built-in cases runs with MPS and with ISPH and prints
/// its metric and run time (the scenes of shapes and the 3D tank run in
/// `tests/shapes.rs`, Lobovský's in the stress suite; every shipped scene
/// file is parsed in `tests/scene_files.rs`).
#[test]
fn every_built_in_case_runs_with_mps_and_isph() {
    for name in ["hydrostatic", "dam_break", "taylor_green", "poiseuille", "closed_tank"] {
        for m in ["mps", "isph"] {
            let dir = scratch(&format!("all_{name}_{m}"));
            let (ok, out, err) = run(mpsph()
                .arg("run")
                .arg(scene(name))
                .args(["--method", m, "--max-steps", "20", "--out"])
                .arg(&dir));
            assert!(ok, "{name} with {m} failed:\n{out}\n{err}");
            assert!(out.contains("wall_seconds:"), "{name}/{m}: no run time printed:\n{out}");
            assert!(out.contains("metrics."), "{name}/{m}: no metric printed:\n{out}");
        }
    }
}

/// `--method isph` on each built-in case, at the README's ISPH figures
/// (scenes table): each within a quarter of its figure, or at the solver's
/// tolerance where the scheme is exact.
#[test]
fn isph_on_every_built_in_case_near_the_readme_figures() {
    let isph = |scene: &str, args: &[&str]| {
        let mut a = vec!["--method", "isph"];
        a.extend_from_slice(args);
        let (s, _) = run_scene(&format!("isph_{scene}"), scene, &a, &[]);
        assert_eq!(s["status"], "finished", "{scene}: {s}");
        s
    };
    let s = isph("taylor_green", &["--end", "1.0"]);
    let e = metric(&s, "l1_speed_error");
    assert!(e < 1.25 * 0.018, "ISPH Taylor–Green L1 {e}: README 1.8 %");
    let s = isph("poiseuille", &["--end", "1.0"]);
    let e = metric(&s, "centreline_velocity_error");
    assert!(e < 1.25 * 0.036, "ISPH Poiseuille centre-line error {e}: README 3.6 %");
    let s = isph("closed_tank", &[]);
    for k in ["pressure_gradient_error", "mean_pressure_drift"] {
        assert!(metric(&s, k) < 1e-6, "ISPH closed tank {k}: {}", metric(&s, k));
    }
    let s = isph("hydrostatic", &[]);
    let (l0, h) = (0.0025, 0.2);
    let e = metric(&s, "mean_bottom_pressure_error");
    assert!(
        (e - l0 / (2.0 * h)).abs() < 1e-6,
        "ISPH hydrostatic bottom error {e}, l0/2H"
    );
    assert!(metric(&s, "pressure_noise") < 1e-6, "{s}");
    let s = isph("dam_break", &[]);
    let (mm, ko) = (
        metric(&s, "front_rms_error"),
        metric(&s, "front_rms_error_vs_ko1996_mps"),
    );
    assert!(mm < 0.15 && ko < 0.03, "ISPH dam-break front: {mm} (MM), {ko} (KO)");
    assert!(metric(&s, "spray_fraction_max_before_impact") < 0.01, "{s}");
}

/// Beyond one machine PETSc's MPI distributes the PPE rows; every rank
/// carries all particles. One and two ranks agree to solver tolerance: with
/// rtol 1e-12 and a condition number of about the unknown count (600 in the
/// closed tank, 800 in the dam break at a/20), a pressure to 1e-9 relative
/// and positions to 1e-9 l0 (Δt² times that) after 30 steps, particle by
/// particle (frames are in id order on every rank count).
#[test]
fn two_ranks_match_one_rank() {
    let mut g = Vec::new();
    let mut frames = Vec::new();
    for ranks in [1, 2] {
        let dir = scratch(&format!("ranks{ranks}"));
        let (ok, o, e) = run(mpirun(ranks)
            .arg("run")
            .arg(scene("closed_tank"))
            .args(["--max-steps", "20", "--quiet", "--out"])
            .arg(&dir)
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "{ranks} ranks failed:\n{o}\n{e}");
        let s = read_json(&dir.join("summary.json"));
        assert_eq!(s["ranks"].as_u64(), Some(ranks as u64));
        g.push(s["metrics"]["pressure_gradient"].as_f64().unwrap());

        let dir = scratch(&format!("ranks{ranks}_dam_break"));
        let (ok, o, e) = run(mpirun(ranks)
            .arg("run")
            .arg(scene("dam_break"))
            .args(["--spacing", "0.0073", "--max-steps", "30", "--quiet", "--out"])
            .arg(&dir)
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "dam break on {ranks} ranks failed:\n{o}\n{e}");
        frames.push(read_vtu(&last_frame(&dir)).unwrap().particles);
    }
    let rel = (g[0] - g[1]).abs() / g[0].abs();
    assert!(rel < 1e-8, "1 rank {} vs 2 ranks {}: relative {rel:e}", g[0], g[1]);
    let (a, b) = (&frames[0], &frames[1]);
    assert_eq!(a.id, b.id, "frames in another particle order");
    let l0 = 0.0073;
    let p_max = a.p.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert!(p_max > 0.0);
    let dx = a.x.iter().zip(&b.x).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
    let dp = a.p.iter().zip(&b.p).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(dx <= 1e-9 * l0, "1 and 2 ranks: positions differ by {dx} m");
    assert!(
        dp <= 1e-9 * p_max,
        "1 and 2 ranks: pressures differ by {dp} Pa (max {p_max})"
    );
}

/// The shipped density relaxation (`pressure.density_relaxation_time`,
/// README "The fluid's volume") leaves the surface band out, where `n* < n0`
/// from the surface alone: at rest the tank stays exact. Solved here to
/// rtol 1e-10, the solve's own bound on the noise, κ·rtol with κ up to ~10⁴
/// for its 2·10⁴ unknowns, is the test above's 1e-6 of ρgH: any noise above
/// it is the scheme's.
#[test]
fn the_density_relaxation_keeps_the_tank_at_rest_exact() {
    let (s, _) = run_scene(
        "relaxed_tank",
        "hydrostatic",
        &["--end", "0.5"],
        &["-ksp_rtol", "1e-10"],
    );
    tank_is_exact_up_to_the_surface_offset(&s);
}

/// A spacing that does not divide the tank (0.4 m / 0.0045 m = 88.9, and
/// 44 rows for a 0.2 m depth) still puts the mirror walls one spacing beyond
/// the outermost sites: at rest the scheme is exact to the solver's
/// tolerance (1e-10 here), the bottom error the surface offset of the rows
/// there are, `(H − 44 l0 + l0/2)/H`. With the plane half a spacing beyond
/// the face instead, 0.67 l0 from the last column, the noise was 2e-4 of ρgH.
#[test]
fn a_tank_whose_width_is_no_whole_number_of_spacings_stays_at_rest() {
    let (l0, h): (f64, f64) = (0.0045, 0.2);
    let (s, _) = run_scene(
        "tank_between_sites",
        "hydrostatic",
        &["--spacing", "0.0045", "--end", "0.5"],
        &["-ksp_rtol", "1e-10"],
    );
    let rows = (h / l0 - 0.5).floor() + 1.0;
    let offset = (h - rows * l0 + 0.5 * l0) / h;
    let e = metric(&s, "mean_bottom_pressure_error");
    assert!(
        (e - offset).abs() < 1e-8,
        "bottom pressure error {e}, expected {offset}"
    );
    let noise = metric(&s, "pressure_noise");
    assert!(noise < 1e-8, "pressure noise {noise} of ρgH in a tank at rest");
    assert!(metric(&s, "pressure_gradient_error") < 1e-8, "{s}");
}

/// `--source density` or `mixed` on a shipped free-surface scene runs that
/// source alone: the scene's relaxation, the divergence source's density
/// term, is dropped with it (the scene file would be refused with both).
/// The run is, to the bit, that of the scene without its relaxation.
#[test]
fn a_source_override_drops_the_divergence_sources_relaxation() {
    let bare = shipped_scene_without("dam_break", "density_relaxation_time", "source_override_bare_scene");
    let last_bytes = |dir: &Path| std::fs::read(last_frame(dir)).unwrap();
    for src in ["density", "mixed"] {
        let args = ["--source", src, "--spacing", "0.0146", "--max-steps", "3"];
        let (s, shipped) = run_scene(&format!("source_override_{src}"), "dam_break", &args, &[]);
        assert_eq!(s["steps"], 3, "{src}");
        let (_, without) = run_scene(
            &format!("source_override_{src}_bare"),
            bare.to_str().unwrap(),
            &args,
            &[],
        );
        assert!(
            last_bytes(&shipped) == last_bytes(&without),
            "--source {src}: not the run of the scene without its relaxation"
        );
    }
}

/// On the dam break (a/20, to its end) the divergence source alone lets the
/// fluid grow under shifting (the interior's `n/n0` falls); the shipped
/// relaxation over τ = 0.02 s keeps the error of order (drift rate)·τ
/// instead of (drift rate)·t, τ/t ≈ 1/45 at the end: the shipped run's
/// lowest interior density is required at least twice as close to n0, a
/// wide margin under that estimate.
#[test]
fn the_density_relaxation_holds_the_dam_breaks_volume() {
    let file = shipped_scene_without("dam_break", "density_relaxation_time", "unrelaxed_dam_scene");
    let args = ["--spacing", "0.0073"];
    let (unrelaxed, _) = run_scene("dam_volume_unrelaxed", file.to_str().unwrap(), &args, &[]);
    let (shipped, _) = run_scene("dam_volume_shipped", "dam_break", &args, &[]);
    let lowest = |s: &serde_json::Value| metric(s, "interior_density_min");
    let (a, b) = (lowest(&unrelaxed), lowest(&shipped));
    assert!(a < 1.0, "the unrelaxed run's interior did not fall: {a}");
    assert!(
        1.0 - b <= 0.5 * (1.0 - a),
        "shipped: lowest interior n/n0 {b}, unrelaxed {a}"
    );
}

/// Lobovský et al. (2014), H = 300 mm, at l0 = H/120 (below the 3 mm of
/// the sensor): the impact comes within 5 % + l0/H of the measured t*, and
/// P1's plateau over 3 < t* < 5.5 within the spread of published 2D
/// single-phase computations about De Courcy et al.'s 0.993 ρgH (11 %, the
/// stress suite's bounds). README "Hydrostatic tank and Lobovský's P1":
/// 0.904, 0.922 and 0.913 from three starts, against the experiment's 0.707
/// (event 5) and 0.632–0.924 over its 100 repetitions.
#[test]
fn lobovskys_p1_at_h120_lies_with_the_2d_computations() {
    use mpsph::reference::lobovsky;
    let l0 = 0.0025;
    let (s, _) = run_scene("lobovsky_h120", "lobovsky_h300", &["--spacing", "0.0025"], &[]);
    let probe = &s["metrics"]["pressure_probes"][0];
    let (impact, plateau) = (
        probe["impact_t_star"].as_f64().unwrap(),
        probe["plateau_p_star"].as_f64().unwrap(),
    );
    let measured = lobovsky::impact_time(&lobovsky::pressure(lobovsky::Sensor::P1, lobovsky::Block::Mean)).unwrap();
    assert!(
        (impact - measured).abs() <= lobovsky::impact_tolerance(measured, l0),
        "impact t* {impact} against {measured}"
    );
    let computed = lobovsky::plateau_mean_interpolated(&lobovsky::computed_2d(lobovsky::Sensor::P1)).unwrap();
    assert!(
        lobovsky::within_computed_2d_spread(plateau, computed),
        "plateau {plateau} ρgH, the 2D computation's {computed}"
    );
}
