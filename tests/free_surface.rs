//! Free-surface flows that hold together (issue 9): the built-in dam break
//! runs to its end with both methods, its outcome does not hinge on
//! round-off, MPS with a kernel's weights is its ISPH twin, the integral
//! normalisation runs, and a failed run still writes its summary. Each run
//! is its own `mpsph` process; the tolerances are the README's claims at
//! l0 = a/20 (README, "Free-surface flows").

pub mod common;
use common::*;
use mpsph::output::read_vtu;
use std::path::{Path, PathBuf};

/// l0 = a/20 for the built-in dam break (a = 0.146 m).
const A20: &str = "0.0073";

fn default_scene_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/dam_break.toml")).unwrap()
}

/// The built-in scene (no scene file) at a/20 with `args`; returns (summary, folder).
fn built_in(test: &str, args: &[&str], petsc: &[&str]) -> (serde_json::Value, PathBuf) {
    let dir = scratch(test);
    let mut c = mpsph();
    c.args(["run", "--quiet", "--spacing", A20])
        .args(args)
        .arg("--out")
        .arg(&dir);
    if !petsc.is_empty() {
        c.arg("--").args(petsc);
    }
    let (ok, out, err) = run(&mut c);
    assert!(ok, "mpsph run {args:?} failed:\n{out}\n{err}");
    (read_json(&dir.join("summary.json")), dir)
}

/// `(T, Z)` of the front from a run's time series, until the impact.
fn front_series(dir: &Path) -> Vec<(f64, f64)> {
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (ct, cz) = (col("front_T"), col("front_Z"));
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            (v[ct], v[cz])
        })
        .take_while(|p| p.1 < 3.9)
        .collect()
}

#[test]
fn the_built_in_dam_break_runs_to_its_end_with_mps_and_isph() {
    for m in ["mps", "isph"] {
        let (s, _) = built_in(&format!("default_{m}"), &["--method", m], &[]);
        assert_eq!(s["status"], "finished", "{m}: {s}");
        assert!(
            (s["time"].as_f64().unwrap() - 0.9).abs() < 1e-12,
            "{m}: stopped early: {s}"
        );
        // It reached the far wall (T ≈ 3.1 of 10.4), ran up it and fell back;
        // the residual height follows Table 6 to its last point (τ = 7.4):
        // README at a/20 4.0 % (MPS) and 4.1 % (ISPH), 4.3–6.8 % over
        // jittered starts (after the impact it is a matter of round-off),
        // within a quarter of the top.
        assert!(metric(&s, "height_rms_error") < 1.25 * 0.068, "{m}: {s}");
        assert!(
            s["metrics"]["height_points_compared"].as_u64().unwrap() >= 16,
            "{m}: {s}"
        );
        let impact = metric(&s, "impact_T");
        assert!(impact > 2.5 && impact < 3.6, "{m}: impact at T = {impact}");
        // README at a/20 (the summary's metrics, "Resolution, Courant number,
        // round-off"): 9.3 % from Martin & Moyce over every Table 2 point
        // until the wall, 4.0 % from Koshizuka & Oka's own MPS front; each
        // within a quarter of its figure.
        assert!(metric(&s, "front_rms_error") < 1.25 * 0.093, "{m}: {s}");
        assert!(metric(&s, "front_rms_error_vs_ko1996_mps") < 1.25 * 0.040, "{m}: {s}");
        // Points beyond T = 2.5 count: Table 2 has 9 points up to T = 2.5.
        assert!(
            s["metrics"]["front_points_compared"].as_u64().unwrap() >= 12,
            "{m}: {s}"
        );
        // No fluid particle faster than the shallow-water front, 2√(gH)
        // (Ritter 1892; H = 0.292 m: 3.38 m/s), before the impact.
        assert!(
            metric(&s, "max_speed_before_impact") < 2.0 * (9.81 * 0.292f64).sqrt(),
            "{m}: {s}"
        );
    }
}

#[test]
fn three_perturbed_starts_finish_and_their_fronts_agree() {
    // Jitter of 1e-6 l0 with three seeds: round-off-sized changes of the start.
    let d = scratch("perturbed");
    let mut fronts = Vec::new();
    for seed in [1, 2, 3] {
        let scene = d.join(format!("seed{seed}.toml"));
        std::fs::write(
            &scene,
            format!(
                "{}\n[jitter]\namplitude = 1.0e-6\nseed = {seed}\n",
                default_scene_text()
            ),
        )
        .unwrap();
        let out = d.join(format!("run{seed}"));
        let (ok, o, e) = run(mpsph()
            .arg("run")
            .arg(&scene)
            .args(["--quiet", "--spacing", A20, "--out"])
            .arg(&out));
        assert!(ok, "seed {seed} failed:\n{o}\n{e}");
        assert_eq!(read_json(&out.join("summary.json"))["status"], "finished");
        fronts.push(front_series(&out));
    }
    // Fronts agree until the impact within a tenth of a spacing (l0 = a/20:
    // 5e-3 a) at every step the three share (Z = x/a): round-off does not
    // move the discrete front by a particle (README: 4.9e-5 a measured).
    for k in 1..3 {
        let (a, b) = (&fronts[0], &fronts[k]);
        let n = a.len().min(b.len());
        assert!(n > 100, "{n} common samples");
        let worst = (0..n).map(|i| (a[i].1 - b[i].1).abs()).fold(0.0, f64::max);
        assert!(
            worst <= 0.1 / 20.0,
            "seed 1 and seed {}: fronts differ by {worst} a",
            k + 1
        );
    }
}

#[test]
fn mps_with_a_kernels_weights_is_its_isph_twin() {
    // The default scene is MPS with the weights of Wendland C2 (eqs. 28–29)
    // and the integral constants; `--method isph` is ISPH with the kernel.
    // After 50 steps at rtol 1e-12 they agree to solver tolerance.
    let mut frames = Vec::new();
    for m in ["mps", "isph"] {
        let (s, dir) = built_in(
            &format!("kernel_twin_{m}"),
            &["--method", m, "--max-steps", "50"],
            &["-ksp_rtol", "1e-12"],
        );
        assert_eq!(s["steps"], 50);
        frames.push(read_vtu(&last_frame(&dir)).unwrap().particles);
    }
    let (a, b) = (&frames[0], &frames[1]);
    let l0: f64 = A20.parse().unwrap();
    let p_max = a.p.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert!(p_max > 0.0);
    let dx = a.x.iter().zip(&b.x).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
    let dp = a.p.iter().zip(&b.p).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(dx <= 1e-8 * l0, "positions differ by {dx} m");
    assert!(dp <= 1e-8 * p_max, "pressures differ by {dp} Pa (max {p_max})");
}

/// A hierarchy rebuilt every step (the dam break's surface moves, so its
/// unknowns change) is built with aggressive coarsening from step 9 on (6 of
/// the last 8 solves rebuilt), one built once a run (the tank at rest) never
/// is, and a value the user gives wins (README, "PETSc options"). BoomerAMG
/// says what it built in `-ksp_view`, after every solve.
#[test]
fn a_hierarchy_rebuilt_every_step_coarsens_aggressively_unless_told_not_to() {
    let levels = |test: &str, scene: Option<&str>, petsc: &[&str]| {
        let dir = scratch(test);
        let mut c = mpsph();
        c.arg("run").args(scene);
        c.args(["--quiet", "--spacing", A20, "--max-steps", "12", "--out"])
            .arg(&dir)
            .args(["--", "-ksp_view"])
            .args(petsc);
        let (ok, out, err) = run(&mut c);
        assert!(ok, "{test}: {err}");
        let key = "Number of levels of aggressive coarsening";
        let levels: Vec<u32> = out
            .lines()
            .filter_map(|l| l.trim().strip_prefix(key))
            .map(|v| v.trim().parse().unwrap())
            .collect();
        assert_eq!(levels.len(), 12, "{test}: one view a solve:\n{out}");
        let s = read_json(&dir.join("summary.json"));
        (s["pc_aggressive_from_step"].clone(), levels)
    };
    let (from, l) = levels("aggressive_dam_break", None, &[]);
    assert_eq!(from, 9);
    assert_eq!(l, [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1]);
    let (from, l) = levels("aggressive_told_not", None, &["-pc_hypre_boomeramg_agg_nl", "0"]);
    assert!(from.is_null(), "{from}");
    assert!(l.iter().all(|&k| k == 0), "{l:?}");
    let tank = format!("{}/cases/hydrostatic.toml", env!("CARGO_MANIFEST_DIR"));
    let (from, l) = levels("aggressive_tank", Some(&tank), &[]);
    assert!(from.is_null(), "{from}");
    assert!(l.iter().all(|&k| k == 0), "{l:?}");
}

#[test]
fn the_integral_normalisation_runs_on_the_dam_break() {
    // A classical weight under the integral constants: n* would sit at half
    // the integral n0; the free-surface criterion compares with the n0 the
    // lattice reaches, so only the surface is free. To t = 0.2 s, before the
    // particles pile up in the corner the column leaves (t ≈ 0.23 s at a/20;
    // the cubic weight's gradient vanishes at r = 0) and the impact, where
    // this weight blows up (README, "Every option, measured"): whether it
    // survives that at a/20 changes with the solver's tolerance (rtol 1e-7 on
    // the build of 9fcdf46 stops at step 112, 1e-6 passes).
    let (s, dir) = built_in("integral", &["--weight", "cubic", "--end", "0.2"], &[]);
    assert_eq!(s["status"], "finished", "{s}");
    assert!((s["time"].as_f64().unwrap() - 0.2).abs() < 1e-9, "{s}");
    // The first step (Δt 0.0136 s) is longer than the frame interval (0.01 s): frame 1 is step 1.
    let first = read_vtu(&dir.join("frame_000001.vtu")).unwrap();
    assert_eq!(first.step, 1);
    let p = &first.particles;
    let free = (0..p.len())
        .filter(|&i| p.kind[i] == mpsph::particles::Kind::Fluid && p.free_surface[i])
        .count();
    // The column (20 × 40 particles at a/20) has an outline of its top row
    // and its right side, 20 + 40 − 1 particles; a misread n0 would free the
    // rows below it too (a second layer: twice as many) or the whole column.
    let outline = 20 + 40 - 1;
    assert!(
        (outline..2 * outline).contains(&free),
        "{free} fluid particles free-surface at step 1; the outline has {outline}"
    );
}

#[test]
fn a_failed_run_writes_its_summary_with_status_and_diagnosis() {
    let dir = scratch("failed_summary");
    let (ok, _, err) = run(mpsph()
        .args(["run", "--quiet", "--spacing", A20, "--inject-nan-after", "5", "--out"])
        .arg(&dir));
    assert!(!ok, "the run must fail");
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["status"], "failed", "{s}");
    let why = s["failure"].as_str().unwrap();
    assert!(why.contains("NaN or Inf") && why.contains("step 5"), "{why}");
    assert!(err.contains("NaN or Inf"), "{err}");
    assert_eq!(s["failed_step"], 5);
    // Steps and time are the last good state's, as after a failed solve.
    assert_eq!(s["steps"], 4);
    assert_eq!(s["time"], s["last_good_time"]);
    // The metrics of the last good state are there.
    assert!(s["metrics"]["front_Z_last"].is_number(), "{s}");
}

/// While the built-in dam break's column drains, the fluid at the back wall
/// falls: the surge comes back from the far wall only after T ≈ 6 (t ≈
/// 0.5 s). With the shift kept from carrying particles past the wall's limit
/// (shipped, `shifting.limit_at_walls`), no fluid particle within 6 l0 of the back
/// wall rises faster than a tenth of √(g a) (0.12 m/s) from t = 0.2 to
/// 0.4 s at a/40. Without it the first column runs up the wall (0.53 m/s
/// by t = 0.36 s at a/40, 2.7 m/s at a/80: README, "Resolution, Courant
/// number, round-off").
#[test]
fn the_fluid_at_the_back_wall_falls_while_the_column_drains() {
    let dir = scratch("limited_shift");
    let (ok, o, e) = run(mpsph().arg("run").args(["--quiet", "--end", "0.4", "--out"]).arg(&dir));
    assert!(ok, "{o}\n{e}");
    let (a, l0, g): (f64, f64, f64) = (0.146, 0.00365, 9.81);
    let bound = 0.1 * (g * a).sqrt();
    let pvd = mpsph::output::Pvd::read(&dir.join("frames.pvd")).unwrap();
    let mut frames = 0;
    for (_, file) in pvd.entries() {
        let f = read_vtu(&dir.join(file)).unwrap();
        if f.time < 0.2 {
            continue;
        }
        frames += 1;
        let s = &f.particles;
        let fluid = || (0..s.len()).filter(|&i| s.kind[i] == mpsph::particles::Kind::Fluid);
        let wall = fluid().map(|i| s.x[i].x).fold(f64::INFINITY, f64::min);
        let rise = fluid()
            .filter(|&i| s.x[i].x < wall + 6.0 * l0)
            .map(|i| s.u[i].y)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            rise < bound,
            "t = {}: a particle at the back wall rises at {rise} m/s (bound {bound})",
            f.time
        );
    }
    assert!(frames >= 20, "{frames} frames from t = 0.2 s");
}

/// `pressure.clamp_negative` (the MARIN scene's; Koshizuka's textbook): the
/// pressure the gradient and the frames take is `P = max(Π, −ρ g·x) + ρ g·x`,
/// exactly ≥ 0 in floating point (`−h + h` is 0, and a sum above 0 rounds to
/// ≥ 0), so no fluid particle of any frame of the dam break's first 0.1 s at
/// a/20 shows a negative pressure: the scene key reaches the step. The same
/// run without it has negative pressures in the fluid (down to −0.4 kPa, at
/// t = 0.06 s): the check sees what the option does.
#[test]
fn clamped_negative_pressures_never_reach_the_fluid() {
    let min_fluid_pressure = |tag: &str, scene: &Path| {
        let dir = scratch(tag);
        let (ok, o, e) = run(mpsph()
            .arg("run")
            .arg(scene)
            .args(["--quiet", "--spacing", A20, "--end", "0.1", "--out"])
            .arg(&dir));
        assert!(ok, "{o}\n{e}");
        let pvd = mpsph::output::Pvd::read(&dir.join("frames.pvd")).unwrap();
        assert!(pvd.entries().len() >= 10, "frames every 0.01 s to 0.1 s");
        let mut least = f64::INFINITY;
        for (_, file) in pvd.entries() {
            let p = read_vtu(&dir.join(file)).unwrap().particles;
            for i in 0..p.len() {
                if p.kind[i] == mpsph::particles::Kind::Fluid {
                    least = least.min(p.p[i]);
                }
            }
        }
        least
    };
    let clamped = shipped_scene_with("dam_break", "pressure", "clamp_negative = true", "clamp_on");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/dam_break.toml");
    let on = min_fluid_pressure("clamp_on_run", &clamped);
    let off = min_fluid_pressure("clamp_off_run", &shipped);
    assert!(on >= 0.0, "least fluid pressure with the clamp: {on} Pa");
    assert!(
        off < -1.0,
        "least fluid pressure without it: {off} Pa (the check would see nothing)"
    );
}
