//! `mpsph stress [--quick]`: stiff and extreme scenes, each with a pass
//! criterion in physical terms (issue 6). Every case runs as a child process
//! of this binary (`mpsph run <scene> --out DIR --force --quiet`): PETSc has
//! one session per process, and a case that blows up must not take the suite
//! with it. The children's `summary.json`, `timeseries.csv` and stderr are
//! read back; every VTU and CSV a child wrote is checked for NaN/Inf.
//!
//! Output (`--out`, default `runs/stress`): `stress.csv`, `stress.md`, plots
//! `plot_<name>.png`, and one folder per child run with its scene file.

use crate::output::{read_vtu, write_atomic};
use crate::plot::{line_plot, Series};
use crate::reference::lobovsky;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct StressArgs {
    /// Small sizes for CI (a few minutes); without it, the full suite
    /// (adds a 10⁶-particle hydrostatic tank and finer dam breaks).
    #[arg(long)]
    pub quick: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/stress")]
    pub out: PathBuf,
    /// Run only the cases whose name contains this (dt_to_zero, viscous,
    /// closed_tank, courant_jitter, lobovsky; the full suite adds
    /// high_resolution and marin).
    #[arg(long)]
    pub only: Option<String>,
    /// Replace an earlier suite's table and runs in that folder.
    #[arg(long)]
    pub force: bool,
}

/// One line of the table.
#[derive(Clone, Debug)]
struct Row {
    case: String,
    criterion: String,
    measured: String,
    pass: bool,
    wall: f64,
}

/// A finished child run.
pub(crate) struct Child {
    pub(crate) ok: bool,
    pub(crate) stderr: String,
    pub(crate) summary: Option<Value>,
    dir: PathBuf,
    pub(crate) wall: f64,
    /// `Err(where)` when an output file holds NaN or Inf.
    finite: Result<(), String>,
}

impl Child {
    fn metric(&self, path: &[&str]) -> Option<f64> {
        let mut v = self.summary.as_ref()?;
        for k in path {
            v = v.get(k)?;
        }
        v.as_f64()
    }
    /// The last line of stderr: the child's diagnosis when it stopped.
    pub(crate) fn diagnosis(&self) -> String {
        let line = self.stderr.lines().rfind(|l| l.starts_with("error:")).unwrap_or("");
        // A failed step: from "step N (t = …)" on, the part that says what happened.
        let from = line.rfind(" (t = ").and_then(|k| line[..k].rfind("step ")).unwrap_or(0);
        let short: String = line[from..].chars().take(200).collect();
        short.replace('|', "/")
    }
    /// A time-series column as numbers.
    fn column(&self, name: &str) -> Vec<f64> {
        let Ok(text) = std::fs::read_to_string(self.dir.join("timeseries.csv")) else {
            return Vec::new();
        };
        let mut lines = text.lines();
        let Some(k) = lines.next().and_then(|h| h.split(',').position(|c| c == name)) else {
            return Vec::new();
        };
        lines
            .filter_map(|l| l.split(',').nth(k).and_then(|v| v.parse().ok()))
            .collect()
    }
}

/// Runs `mpsph run` on `scene` into `dir` with `extra` arguments.
pub(crate) fn run_child(scene: &Path, dir: &Path, extra: &[&str]) -> Result<Child> {
    let exe = std::env::current_exe().context("cannot find the mpsph binary")?;
    let t0 = Instant::now();
    let out = Command::new(exe)
        .arg("run")
        .arg(scene)
        .arg("--out")
        .arg(dir)
        .args(["--force", "--quiet"])
        .args(extra)
        .env_remove("PETSC_OPTIONS")
        .output()
        .with_context(|| format!("cannot run mpsph on {}", scene.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    let summary = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    Ok(Child {
        ok: out.status.success(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        summary,
        dir: dir.to_path_buf(),
        wall,
        finite: outputs_finite(dir),
    })
}

/// Every VTU frame and every numeric field of every CSV in `dir` is finite.
pub fn outputs_finite(dir: &Path) -> Result<(), String> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.ends_with(".vtu") {
            let v = read_vtu(&p).map_err(|e| format!("{name}: unreadable ({e:#})"))?;
            let s = &v.particles;
            let bad = s.x.iter().chain(&s.u).any(|x| !x.iter().all(|c| c.is_finite()))
                || s.p.iter().chain(&s.n).any(|x| !x.is_finite());
            if bad {
                return Err(format!("{name} holds NaN/Inf"));
            }
        } else if name.ends_with(".csv") {
            let text = std::fs::read_to_string(&p).map_err(|e| format!("{name}: {e}"))?;
            for (k, line) in text.lines().enumerate().skip(1) {
                for f in line.split(',') {
                    let low = f.trim().to_ascii_lowercase();
                    let nonfinite =
                        f.trim().parse::<f64>().is_ok_and(|x| !x.is_finite()) || low == "nan" || low.ends_with("inf");
                    if nonfinite {
                        return Err(format!("{name} line {}: `{f}`", k + 1));
                    }
                }
            }
        }
    }
    Ok(())
}

/// A scene derived from `base` (a file in `cases/`): the line of each key in
/// `replace` is replaced by the given text (several lines allowed), `append`
/// is added at the end. Written into `dir/scene.toml`.
fn derive(base: &str, replace: &[(&str, String)], append: &str, dir: &Path) -> Result<PathBuf> {
    let text = scene_text(base)?;
    let mut out = String::new();
    let mut used = vec![false; replace.len()];
    for line in text.lines() {
        let key = key_of(line);
        match replace.iter().position(|(k, _)| *k == key) {
            Some(i) => {
                used[i] = true;
                out.push_str(&replace[i].1);
            }
            None => out.push_str(line),
        }
        out.push('\n');
    }
    if let Some(i) = used.iter().position(|u| !u) {
        bail!("stress: scene {base} has no key `{}` to replace", replace[i].0);
    }
    out.push_str(append);
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let p = dir.join("scene.toml");
    write_atomic(&p, out.as_bytes())?;
    Ok(p)
}

/// The scene files the suite starts from, built in (the suite runs from any folder).
fn scene_text(base: &str) -> Result<&'static str> {
    Ok(match base {
        "hydrostatic.toml" => include_str!("../../cases/hydrostatic.toml"),
        "closed_tank.toml" => include_str!("../../cases/closed_tank.toml"),
        "dam_break.toml" => include_str!("../../cases/dam_break.toml"),
        "lobovsky_h300.toml" => include_str!("../../cases/lobovsky_h300.toml"),
        "marin.toml" => include_str!("../../cases/marin.toml"),
        _ => bail!("stress: no built-in scene {base}"),
    })
}

/// The key a scene line sets (what precedes its `=`; the whole line, trimmed, if none).
fn key_of(line: &str) -> &str {
    line.split('=').next().unwrap_or("").trim()
}

/// The line of a built-in scene that sets `key` (the first).
fn scene_line(base: &str, key: &str) -> Result<&'static str> {
    scene_text(base)?
        .lines()
        .find(|l| key_of(l) == key)
        .with_context(|| format!("stress: scene {base} has no key `{key}`"))
}

/// A scene written from scratch into `dir/scene.toml`.
fn write_scene(text: &str, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let p = dir.join("scene.toml");
    write_atomic(&p, text.as_bytes())?;
    Ok(p)
}

fn f(x: Option<f64>) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.4}"))
}

/// The pressure solve's tolerance in the Δt → 0 cases: far below the
/// noise they judge, so that they measure the scheme, not where CG stops
/// (at the shipped 1e-6 the tank's noise wanders over 0.5–3.5e-6 with the
/// order of the sums alone).
const DT_TO_ZERO_RTOL: f64 = 1e-10;

/// Δt → 0 with each pressure source. The density source's right-hand side
/// `γ (ρ/Δt²)(n* − n0)/n0` scales as Δt⁻² for a fixed lattice noise in n*:
/// its pressure noise must grow at every halving of Δt (or the run stop with
/// a diagnosis once it has grown). The divergence source `(ρ/Δt) ∇·u*` must
/// stay bounded, and so must the mixed source in its small-weight regime
/// (α = 0.01; Tanaka & Masunaga 2010). The mixed source at the scene's
/// α = 0.05 keeps a Δt⁻² part that takes over as Δt shrinks: reported. The
/// divergence source with the interior's density relaxed over τ (weight
/// Δt/τ, `pressure.density_relaxation_time`, the shipped scene's) must stay
/// bounded too; every other case runs without the relaxation.
fn dt_to_zero(out: &Path, quick: bool, rows: &mut Vec<Row>) -> Result<()> {
    let dts = [1.0e-3, 5.0e-4, 2.5e-4, 1.25e-4];
    let (l0, end) = if quick { (0.02, 0.2) } else { (0.01, 0.5) };
    let mut series = Vec::new();
    let shipped_tau = scene_line("hydrostatic.toml", "density_relaxation_time")?;
    for (source, extra, tau) in [
        ("density", "source = \"density\"", ""),
        ("divergence", "source = \"divergence\"", ""),
        ("mixed_0.01", "source = \"mixed\"\nmixed_weight = 0.01", ""),
        ("mixed_0.05", "source = \"mixed\"\nmixed_weight = 0.05", ""),
        // The shipped source: the interior's density relaxed over τ, a Δt⁻¹
        // term, bounded as the divergence is.
        ("relaxed", "source = \"divergence\"", shipped_tau),
    ] {
        let mut pts = Vec::new();
        let mut wall = 0.0;
        let mut notes = Vec::new();
        // The smallest Δt that completed, and whether every stop was clean and after it.
        let mut stops_ok = true;
        // Every run completed or stopped with a diagnosis, and wrote no NaN.
        let mut clean = true;
        for dt in dts {
            let dir = out.join(format!("dt_to_zero_{source}_{dt:e}"));
            let scene = derive(
                "hydrostatic.toml",
                &[
                    ("spacing", format!("spacing = {l0}")),
                    ("source", format!("{extra}\nrtol = {DT_TO_ZERO_RTOL:e}")),
                    ("density_relaxation_time", tau.to_string()),
                    ("dt_max", format!("dt = {dt:e}")),
                    ("end", format!("end = {end}")),
                ],
                "",
                &dir,
            )?;
            let c = run_child(&scene, &dir, &[])?;
            wall += c.wall;
            clean &= (c.ok || c.stderr.contains("the run stopped")) && c.finite.is_ok();
            match (c.ok, c.metric(&["metrics", "pressure_noise"])) {
                (true, Some(noise)) => {
                    // A completed run after a stopped one: not a clean trend.
                    stops_ok &= notes.is_empty();
                    pts.push((dt, noise));
                }
                _ => {
                    stops_ok &= c.stderr.contains("the run stopped");
                    notes.push(format!("Δt = {dt:e} stopped: {}", c.diagnosis()));
                }
            }
            if let Err(e) = &c.finite {
                stops_ok = false;
                notes.push(format!("NaN in output: {e}"));
            }
        }
        let noise: Vec<String> = pts.iter().map(|(dt, n)| format!("{dt:e}: {n:.3e}")).collect();
        let slope = fitted_exponent(&pts);
        let grows = pts.len() >= 2 && pts.windows(2).all(|w| w[1].1 > w[0].1);
        let first = pts.first().map_or(f64::NAN, |p| p.1);
        // Bounded: within twice the first value, or at the solver's own
        // floor, where a tank at rest is exact: the pressure's relative error
        // is at most κ · rtol, κ of order 10² for the quick suite's 200
        // unknowns (for the full suite's 800 the floor is stricter than that).
        let floor = 1e2 * DT_TO_ZERO_RTOL;
        let bounded = pts.len() == dts.len() && pts.iter().all(|p| p.1 <= (2.0 * first).max(floor));
        let (criterion, pass) = match source {
            "density" => (
                "noise grows at every halving of Δt (Δt⁻² source), or stops with a diagnosis after growing",
                grows && stops_ok,
            ),
            // Reported, not judged: its Δt⁻² part at weight 0.05 takes over
            // below some Δt (measured here); only a clean outcome is required.
            "mixed_0.05" => (
                "reported (Δt⁻² part at weight 0.05): each run completes or stops with a diagnosis, no NaN",
                clean,
            ),
            _ => (
                "noise/ρgH ≤ 2 × its value at Δt = 1e-3 s (or ≤ 1e-8: κ · rtol, the solve's floor) for every Δt",
                bounded && notes.is_empty(),
            ),
        };
        rows.push(Row {
            case: format!("dt_to_zero_{source}"),
            criterion: criterion.to_string(),
            measured: format!(
                "std(p_bottom)/ρgH at Δt {}; slope {} {}",
                noise.join(", "),
                f(slope),
                notes.join("; ")
            ),
            pass,
            wall,
        });
        series.push(Series {
            label: source.into(),
            points: pts,
            markers: true,
        });
    }
    line_plot(
        &out.join("plot_dt_to_zero.png"),
        "Hydrostatic tank: pressure noise against the time step",
        "Δt [s]",
        "std(p_bottom)/(ρgH)",
        &series,
        true,
        true,
    )
}

/// Least-squares slope of ln y against ln x.
fn fitted_exponent(pts: &[(f64, f64)]) -> Option<f64> {
    let p: Vec<(f64, f64)> = pts
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if p.len() < 2 {
        return None;
    }
    let n = p.len() as f64;
    let (sx, sy) = p.iter().fold((0.0, 0.0), |a, q| (a.0 + q.0, a.1 + q.1));
    let (sxx, sxy) = p.iter().fold((0.0, 0.0), |a, q| (a.0 + q.0 * q.0, a.1 + q.0 * q.1));
    Some((n * sxy - sx * sy) / (n * sxx - sx * sx))
}

/// A channel at ν = 1 m²/s, l0 = 0.01 m (`C l0²/ν` ≈ 1e-4 s at r_e = 3.1).
fn viscous_channel(dt: f64, time_extra: &str, fluid_extra: &str, end: f64) -> String {
    format!(
        "title = \"viscous channel, nu = 1 m2/s\"\nspacing = 0.01\n\
         [case]\nkind = \"poiseuille\"\nwidth = 0.2\nlength = 0.1\nbody_force = 100.0\nwall_layers = 4\n\
         [fluid]\ndensity = 1000.0\nviscosity = 1.0\n{fluid_extra}\n\
         [method]\nkind = \"mps\"\n[pressure]\nsource = \"divergence\"\ngradient = \"difference\"\n\
         [time]\nend = {end}\ndt = {dt:e}\n{time_extra}\n"
    )
}

/// Explicit viscosity at its computed limit, and the implicit solve past it.
fn high_viscosity(out: &Path, quick: bool, rows: &mut Vec<Row>) -> Result<()> {
    let end = if quick { 0.2 } else { 0.4 };
    // The limit as the solver computes it: refused at a step just past it.
    let dir = out.join("viscous_refused");
    let scene = write_scene(&viscous_channel(1.0e-3, "", "", end), &dir)?;
    let c = run_child(&scene, &dir, &[])?;
    let msg = c.diagnosis();
    let limit = msg
        .split("C l0²/ν = ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse::<f64>().ok());
    rows.push(Row {
        case: "viscous_explicit_refused".into(),
        criterion: "Δt = 1e-3 s > C l0²/ν refused before the run, naming the limit".into(),
        measured: msg.clone(),
        pass: !c.ok && limit.is_some(),
        wall: c.wall,
    });
    let Some(limit) = limit else { return Ok(()) };
    for (name, factor, extra, stable) in [
        ("viscous_explicit_0.95_limit", 0.95, "", true),
        ("viscous_explicit_1.05_limit", 1.05, "viscous_limit = \"ignore\"", false),
        (
            "viscous_explicit_substep_10x",
            10.0,
            "viscous_limit = \"substep\"",
            true,
        ),
    ] {
        let dir = out.join(name);
        let dt = factor * limit;
        let scene = write_scene(&viscous_channel(dt, extra, "", end), &dir)?;
        let c = run_child(&scene, &dir, &[])?;
        let err = c.metric(&["metrics", "profile_linf_error"]);
        let (criterion, pass, measured) = if stable {
            (
                format!("Δt = {factor} × C l0²/ν: stable, steady profile L∞ error ≤ 5 %"),
                c.ok && err.is_some_and(|e| e <= 0.05),
                format!("profile L∞ error {}", f(err)),
            )
        } else {
            (
                format!("Δt = {factor} × C l0²/ν (limit ignored): blows up, stopped with a diagnosis"),
                !c.ok && c.stderr.contains("the run stopped"),
                c.diagnosis(),
            )
        };
        rows.push(Row {
            case: name.into(),
            criterion,
            measured,
            pass: pass && c.finite.is_ok(),
            wall: c.wall,
        });
    }
    let mut curves = Vec::new();
    for factor in [10.0, 50.0] {
        let dir = out.join(format!("viscous_implicit_{factor}x"));
        let scene = write_scene(
            &viscous_channel(factor * limit, "", "implicit_viscosity = true", end),
            &dir,
        )?;
        let c = run_child(&scene, &dir, &[])?;
        let err = c.metric(&["metrics", "profile_linf_error"]);
        let u = c.column("centreline_u");
        let t = c.column("t");
        curves.push(Series {
            label: format!("implicit, Δt = {factor} × limit"),
            points: t.into_iter().zip(u).collect(),
            markers: false,
        });
        rows.push(Row {
            case: format!("viscous_implicit_{factor}x"),
            criterion: format!("implicit, Δt = {factor} × C l0²/ν: stable, steady profile L∞ error ≤ 5 %"),
            measured: format!(
                "profile L∞ error {}, centre-line error {}, viscous KSP its {:.0}",
                f(err),
                f(c.metric(&["metrics", "centreline_velocity_error"])),
                c.metric(&["viscous_ksp_iterations"]).unwrap_or(f64::NAN)
            ),
            pass: c.ok && err.is_some_and(|e| e <= 0.05) && c.finite.is_ok(),
            wall: c.wall,
        });
    }
    if curves.iter().all(|s| !s.points.is_empty()) {
        line_plot(
            &out.join("plot_viscous_implicit.png"),
            "Viscous channel ν = 1 m²/s: centre-line velocity (steady 0.5 m/s)",
            "t [s]",
            "u_centre [m/s]",
            &curves,
            false,
            false,
        )?;
    }
    Ok(())
}

/// The closed tank: pure Neumann PPE with the constant null space.
fn closed_tank(out: &Path, quick: bool, rows: &mut Vec<Row>) -> Result<()> {
    let l0 = if quick { 0.02 } else { 0.01 };
    let dir = out.join("closed_tank");
    let scene = derive("closed_tank.toml", &[("spacing", format!("spacing = {l0}"))], "", &dir)?;
    let c = run_child(&scene, &dir, &[])?;
    let drift = c.metric(&["metrics", "mean_pressure_drift"]);
    let grad = c.metric(&["metrics", "pressure_gradient_error"]);
    let reasons_ok = {
        let text = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap_or_default();
        let n = text.lines().count().saturating_sub(1);
        n > 0 && text.lines().skip(1).all(|l| l.contains("CONVERGED"))
    };
    rows.push(Row {
        case: "closed_tank".into(),
        criterion: "every PPE converges; mean pressure drift ≤ 1 % of ρgH; dp/dy error ≤ 5 %".into(),
        measured: format!(
            "drift {}, dp/dy error {}, all steps converged: {reasons_ok} {}",
            f(drift),
            f(grad),
            if c.ok { String::new() } else { c.diagnosis() }
        ),
        pass: c.ok && reasons_ok && drift.is_some_and(|d| d.abs() <= 0.01) && grad.is_some_and(|g| g <= 0.05),
        wall: c.wall,
    });
    Ok(())
}

/// Courant numbers 0.5 and 1 and a start jittered by ±0.3 l0 (dam break).
/// The Courant number is `u Δt / l0` with the surge front's speed
/// `u = 2 √(g H)` (H the column height), as in the scene's own `dt_max`;
/// one run has no cap at all (at rest the step is then set by `√(g l0)`).
fn courant_and_jitter(out: &Path, quick: bool, rows: &mut Vec<Row>) -> Result<()> {
    let (l0, end) = if quick { (0.0073, 0.15) } else { (0.00365, 0.35) };
    let u_front = 2.0 * (9.81f64 * 0.292).sqrt();
    // The cases whose purpose is stability must run to their end; at Courant 1
    // a clean stop (step, time, reason, no NaN on disk) is reported, not failed.
    for (name, courant, jitter, capped, must_finish) in [
        ("courant_0.5", 0.5, None, true, true),
        ("courant_1.0", 1.0, None, true, false),
        ("courant_1.0_uncapped", 1.0, None, false, false),
        ("jitter_0.3", 0.2, Some(0.3), true, true),
        ("jitter_0.3_courant_1.0", 1.0, Some(0.3), true, false),
    ] {
        let cap = if capped {
            format!("dt_max = {:e}", courant * l0 / u_front)
        } else {
            String::new()
        };
        let dir = out.join(name);
        let append = jitter.map_or(String::new(), |a| format!("\n[jitter]\namplitude = {a}\nseed = 1\n"));
        let scene = derive(
            "dam_break.toml",
            &[
                ("spacing", format!("spacing = {l0}")),
                ("courant", format!("courant = {courant}\n{cap}")),
                ("end", format!("end = {end}")),
            ],
            &append,
            &dir,
        )?;
        let c = run_child(&scene, &dir, &[])?;
        let stopped_cleanly = !c.ok && c.stderr.contains("the run stopped") && c.stderr.contains("step ");
        let front = c.metric(&["metrics", "front_rms_error"]);
        let spray = c.metric(&["metrics", "spray_fraction_max_before_impact"]);
        let measured = match &c.finite {
            Err(e) => format!("NaN in output: {e}"),
            Ok(()) if c.ok => format!(
                "stable to t = {end} s; front RMS error {}; spray before impact {}; wall crossings {:.0}",
                f(front),
                f(spray),
                c.metric(&["wall_crossings"]).unwrap_or(f64::NAN)
            ),
            Ok(()) => format!("stopped: {}", c.diagnosis()),
        };
        rows.push(Row {
            case: name.into(),
            criterion: if must_finish {
                "runs to its end (a blow-up fails, however cleanly it stops); never NaN in any VTU/CSV".into()
            } else {
                "stable, or stopped with step/time/reason (reported); never NaN in any VTU/CSV".into()
            },
            measured,
            pass: (c.ok || (stopped_cleanly && !must_finish)) && c.finite.is_ok(),
            wall: c.wall,
        });
    }
    Ok(())
}

/// What a Lobovský case checks of P1's plateau (3 < t* < 5.5).
#[derive(Clone, Copy, PartialEq)]
enum Plateau {
    /// Reported only: too coarse for a sensor 3 mm above the floor.
    Reported,
    /// Within the spread of published 2D single-phase computations about
    /// De Courcy et al.'s (2024): what a 2D single-phase model gives, 28–40 %
    /// above the experiment's single run (README, "Hydrostatic tank and
    /// Lobovský's P1"); the experiment's band is reported beside it.
    Computed2d,
}

/// Lobovský et al. (2014), H = 300 mm: P1 pressure (3 mm, downstream wall).
/// `--quick`: l0 = H/20, five times the sensor's height above the floor, too
/// coarse for the plateau: only the impact time is checked there. The full
/// suite: H/30 and H/120 (l0 = 2.5 mm, below the sensor's height) against
/// the 2D computations (README, "Hydrostatic tank and Lobovský's P1").
fn violent_impact(out: &Path, quick: bool, rows: &mut Vec<Row>) -> Result<()> {
    let cases: &[(f64, Plateau)] = if quick {
        &[(0.015, Plateau::Reported)]
    } else {
        &[(0.01, Plateau::Computed2d), (0.0025, Plateau::Computed2d)]
    };
    let exp = lobovsky::pressure(lobovsky::Sensor::P1, lobovsky::Block::Mean);
    let (t_exp, p_exp) = (lobovsky::impact_time(&exp), lobovsky::plateau_mean(&exp));
    let computed = lobovsky::computed_2d(lobovsky::Sensor::P1);
    let p_2d = lobovsky::plateau_mean_interpolated(&computed);
    let band = lobovsky::repetitions_plateau_band();
    let mut series = vec![
        Series {
            label: "experiment (event 5, block means)".into(),
            points: exp.clone(),
            markers: false,
        },
        Series {
            label: "2D computation (De Courcy et al. 2024)".into(),
            points: computed,
            markers: false,
        },
    ];
    for &(l0, check) in cases {
        let dir = out.join(format!("lobovsky_h300_{l0}"));
        let scene = derive(
            "lobovsky_h300.toml",
            &[("spacing", format!("spacing = {l0}"))],
            "",
            &dir,
        )?;
        let c = run_child(&scene, &dir, &[])?;
        let probe = c
            .summary
            .as_ref()
            .and_then(|s| s["metrics"]["pressure_probes"].get(0).cloned())
            .unwrap_or(Value::Null);
        let (t_sim, p_sim) = (probe["impact_t_star"].as_f64(), probe["plateau_p_star"].as_f64());
        let t_tol = |b: f64| lobovsky::impact_tolerance(b, l0);
        let t_ok = matches!((t_sim, t_exp), (Some(a), Some(b)) if (a - b).abs() <= t_tol(b));
        let t_text = format!(
            "P1 impact t* within 5 % + l0/H = {:.3} of experiment",
            t_exp.map_or(f64::NAN, t_tol)
        );
        let (p_ok, p_text) = match check {
            Plateau::Reported => (true, "(plateau reported, not checked at this l0)".to_string()),
            Plateau::Computed2d => (
                matches!((p_sim, p_2d), (Some(a), Some(b)) if lobovsky::within_computed_2d_spread(a, b)),
                format!(
                    ", plateau (3 < t* < 5.5) within {:.0} % of the 2D computation (De Courcy et al. 2024)",
                    1e2 * lobovsky::COMPUTED_2D_SPREAD
                ),
            ),
        };
        rows.push(Row {
            case: format!("lobovsky_h300_l0_{l0}"),
            criterion: format!("{t_text}{p_text}"),
            measured: format!(
                "impact t* {} (exp. {}), plateau p/ρgH {} (2D computation {}, exp. {}, repetitions {:.3}–{:.3}), peak {} {}",
                f(t_sim),
                f(t_exp),
                f(p_sim),
                f(p_2d),
                f(p_exp),
                band.0,
                band.1,
                f(probe["peak_p_star"].as_f64()),
                if c.ok { String::new() } else { c.diagnosis() }
            ),
            pass: c.ok && t_ok && p_ok && c.finite.is_ok(),
            wall: c.wall,
        });
        let t = c.column("t");
        let p = c.column("probe_1");
        let g = 9.81f64;
        let sim: Vec<(f64, f64)> = t
            .iter()
            .zip(&p)
            .map(|(&t, &p)| (lobovsky::time_star(t, g, lobovsky::H), p))
            .collect();
        if !sim.is_empty() {
            series.push(Series {
                label: format!("mpsph, l0 = {l0} m"),
                points: sim,
                markers: false,
            });
        }
    }
    line_plot(
        &out.join("plot_lobovsky_p1.png"),
        "Lobovský et al. (2014) H = 300 mm: pressure at P1 (3 mm)",
        "t* = t √(g/H)",
        "p/(ρgH)",
        &series,
        false,
        false,
    )?;
    Ok(())
}

/// The MARIN dam break with a box (Kleefsman et al. 2005), 3D, from a start
/// jittered by 1e-6 l0 (seed 3, the start that blew up before negative pressures
/// were clamped; the README's other starts are the shipped one and seeds 1, 2
/// and 4): its end and its gauges must not hinge on round-off
/// (README, MARIN). The criterion is the scene's target: to its end (6 s), every
/// gauge within 10 % RMS of the column height, P1's arrival within 0.02 s.
/// About 20 min on one core.
fn marin_jittered(out: &Path, rows: &mut Vec<Row>) -> Result<()> {
    let dir = out.join("marin_jittered");
    let scene = marin_scene(&dir)?;
    let t_end = crate::scene::Scene::load(&scene)?.time.end;
    let c = run_child(&scene, &dir, &[])?;
    let metric = |k: &str| c.metric(&["metrics", k]);
    let gauges: Vec<Option<f64>> = ["H1", "H2", "H3", "H4"]
        .iter()
        .map(|g| metric(&format!("{g}_rms_error")))
        .collect();
    let arrival = metric("P1_arrival_error");
    let end = c.metric(&["time"]);
    let ended = c.ok && end.is_some_and(|t| t >= t_end * (1.0 - 1e-9));
    let gauges_ok = gauges.iter().all(|g| g.is_some_and(|e| e <= 0.10));
    let arrival_ok = arrival.is_some_and(|a| a.abs() <= 0.02);
    let pct = |x: &Option<f64>| x.map_or("n/a".into(), |v| format!("{:.1} %", 1e2 * v));
    rows.push(Row {
        case: "marin_jittered".into(),
        criterion: "a start jittered by 1e-6 l0 runs to t = 6 s; gauges H1–H4 within 10 % RMS of 0.55 m, P1 arrival within 0.02 s (Kleefsman et al. 2005)".into(),
        measured: format!(
            "to t = {} s; gauges {}; P1 arrival {} s off; P1 plateau {} Pa (exp. {}), P3 {} (exp. {}) {}",
            f(end),
            gauges.iter().map(pct).collect::<Vec<_>>().join(" / "),
            f(arrival),
            f(metric("P1_plateau")),
            f(metric("P1_plateau_reference")),
            f(metric("P3_plateau")),
            f(metric("P3_plateau_reference")),
            if c.ok { String::new() } else { c.diagnosis() }
        ),
        pass: ended && gauges_ok && arrival_ok && c.finite.is_ok(),
        wall: c.wall,
    });
    Ok(())
}

/// `dir/scene.toml`: the shipped MARIN scene jittered (seed 3), with its
/// references written beside it as in `cases/`.
fn marin_scene(dir: &Path) -> Result<PathBuf> {
    let scene = derive("marin.toml", &[], "\n[jitter]\namplitude = 1e-6\nseed = 3\n", dir)?;
    let refs = dir.join("reference");
    std::fs::create_dir_all(&refs).with_context(|| format!("cannot create {}", refs.display()))?;
    for (name, text) in [
        (
            "dambreak3d_Kleefsman2005_MARIN_waterheights.csv",
            include_str!("../../cases/reference/dambreak3d_Kleefsman2005_MARIN_waterheights.csv"),
        ),
        (
            "dambreak3d_Kleefsman2005_MARIN_pressure.csv",
            include_str!("../../cases/reference/dambreak3d_Kleefsman2005_MARIN_pressure.csv"),
        ),
    ] {
        write_atomic(&refs.join(name), text.as_bytes())?;
    }
    Ok(scene)
}

/// 10⁶ particles, a few steps: bytes per particle and AMG iterations per step.
fn high_resolution(out: &Path, rows: &mut Vec<Row>) -> Result<()> {
    let dir = out.join("hydrostatic_1e6");
    // 2 m × 0.5 m of water at l0 = 1 mm: 1,000,000 fluid particles.
    let scene = derive(
        "hydrostatic.toml",
        &[
            ("spacing", "spacing = 0.001".into()),
            ("width", "width = 2.0".into()),
            ("depth", "depth = 0.5".into()),
        ],
        "",
        &dir,
    )?;
    let c = run_child(&scene, &dir, &["--max-steps", "3"])?;
    let n = c.metric(&["particles"]);
    let rss = c.metric(&["peak_rss_bytes"]);
    let its = c.metric(&["ksp_iterations_mean"]);
    let per = match (rss, n) {
        (Some(r), Some(n)) if n > 0.0 => Some(r / n),
        _ => None,
    };
    rows.push(Row {
        case: "hydrostatic_1e6".into(),
        criterion: "10⁶ fluid particles run 3 steps; report bytes/particle and AMG iterations".into(),
        measured: format!(
            "{:.0} particles, {:.0} bytes/particle (peak RSS), {:.1} CG+AMG its/step, {:.1} s/step {}",
            n.unwrap_or(f64::NAN),
            per.unwrap_or(f64::NAN),
            its.unwrap_or(f64::NAN),
            c.metric(&["wall_seconds"]).unwrap_or(f64::NAN) / 3.0,
            if c.ok { String::new() } else { c.diagnosis() }
        ),
        pass: c.ok && c.finite.is_ok() && c.metric(&["fluid_particles"]).is_some_and(|k| k >= 1.0e6),
        wall: c.wall,
    });
    Ok(())
}

fn write_tables(out: &Path, rows: &[Row]) -> Result<()> {
    let q = |s: &str| format!("\"{}\"", s.replace('"', "'"));
    let mut csv = String::from("case,criterion,measured,pass,wall_seconds\n");
    let mut md = String::from("| case | criterion | measured | pass | wall [s] |\n|---|---|---|---|---|\n");
    for r in rows {
        csv.push_str(&format!(
            "{},{},{},{},{:.2}\n",
            r.case,
            q(&r.criterion),
            q(&r.measured),
            r.pass,
            r.wall
        ));
        md.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} |\n",
            r.case,
            r.criterion,
            r.measured.trim(),
            if r.pass { "pass" } else { "FAIL" },
            r.wall
        ));
    }
    write_atomic(&out.join("stress.csv"), csv.as_bytes())?;
    write_atomic(&out.join("stress.md"), md.as_bytes())?;
    Ok(())
}

pub fn run(args: &StressArgs) -> Result<()> {
    let out = &args.out;
    // Each case's child run replaces its folder: an earlier suite is kept
    // unless it is meant to go.
    if out.join("stress.csv").exists() && !args.force {
        bail!(
            "{} holds an earlier suite's table; give --force to replace it",
            out.display()
        );
    }
    type Case = fn(&Path, bool, &mut Vec<Row>) -> Result<()>;
    let mut cases: Vec<(&str, Case)> = vec![
        ("dt_to_zero", dt_to_zero),
        ("viscous", high_viscosity),
        ("closed_tank", closed_tank),
        ("courant_jitter", courant_and_jitter),
        ("lobovsky", violent_impact),
    ];
    if !args.quick {
        cases.push(("high_resolution", |o, _, r| high_resolution(o, r)));
        cases.push(("marin", |o, _, r| marin_jittered(o, r)));
    }
    if let Some(o) = &args.only {
        if !cases.iter().any(|(name, _)| name.contains(o.as_str())) {
            let names: Vec<&str> = cases.iter().map(|(n, _)| *n).collect();
            bail!(
                "--only {o}: no case of the {} suite has it in its name (cases: {}{})",
                if args.quick { "quick" } else { "full" },
                names.join(", "),
                if args.quick {
                    "; high_resolution and marin are in the full suite only"
                } else {
                    ""
                }
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let t0 = Instant::now();
    let mut rows = Vec::new();
    for (name, case) in cases {
        if args.only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        eprintln!("stress: {name} ...");
        let before = rows.len();
        case(out, args.quick, &mut rows).with_context(|| format!("stress case {name}"))?;
        for r in &rows[before..] {
            eprintln!(
                "  {:<32} {:<4} {:>6.1} s  {}",
                r.case,
                if r.pass { "pass" } else { "FAIL" },
                r.wall,
                r.measured.chars().take(160).collect::<String>()
            );
        }
        write_tables(out, &rows)?;
    }
    let failed: Vec<&str> = rows.iter().filter(|r| !r.pass).map(|r| r.case.as_str()).collect();
    println!(
        "stress{}: {} of {} cases pass in {:.0} s; table {}",
        if args.quick { " --quick" } else { "" },
        rows.len() - failed.len(),
        rows.len(),
        t0.elapsed().as_secs_f64(),
        out.join("stress.md").display()
    );
    if !failed.is_empty() {
        bail!("stress cases failed: {}", failed.join(", "));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn the_marin_case_loads_with_its_references_beside_it() {
        let d = Scratch::unmade("stress-marin");
        let scene = marin_scene(&d).unwrap();
        let s = crate::scene::Scene::load(&scene).unwrap();
        let j = s.jitter.as_ref().unwrap();
        assert_eq!((j.amplitude, j.seed), (1e-6, 3));
        // Every reference the scene names is where the run will read it.
        let text = std::fs::read_to_string(&scene).unwrap();
        let files: Vec<&str> = text
            .split("file = \"")
            .skip(1)
            .map(|t| &t[..t.find('"').unwrap()])
            .collect();
        assert_eq!(files.len(), 6, "{files:?}");
        for f in files {
            let csv = std::fs::read_to_string(d.join(f)).unwrap();
            assert!(csv.starts_with("# SOURCE"), "{f}");
        }
    }

    #[test]
    fn an_earlier_suite_is_kept_without_force() {
        let d = Scratch::new("stress-earlier");
        std::fs::write(d.join("stress.csv"), "case,pass\n").unwrap();
        let args = StressArgs {
            quick: true,
            out: d.to_path_buf(),
            only: Some("no case has this name".into()),
            force: false,
        };
        let e = run(&args).unwrap_err().to_string();
        assert!(
            e.contains("give --force") && e.contains(&d.display().to_string()),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(d.join("stress.csv")).unwrap(), "case,pass\n");
        // With --force, a selection of no case is an error naming the cases.
        let e = run(&StressArgs { force: true, ..args }).unwrap_err().to_string();
        assert!(e.contains("no case") && e.contains("dt_to_zero, viscous"), "{e}");
        assert_eq!(std::fs::read_to_string(d.join("stress.csv")).unwrap(), "case,pass\n");
    }

    #[test]
    fn non_finite_csv_fields_are_found() {
        let d = Scratch::new("stress-finite");
        std::fs::write(d.join("timeseries.csv"), "step,t,reason\n1,0.1,KSP_CONVERGED_RTOL\n").unwrap();
        assert!(outputs_finite(&d).is_ok());
        for bad in ["NaN", "inf", "-inf"] {
            std::fs::write(d.join("timeseries.csv"), format!("step,t\n1,0.1\n2,{bad}\n")).unwrap();
            let e = outputs_finite(&d).unwrap_err();
            assert!(e.contains("line 3"), "{e}");
        }
    }

    #[test]
    fn a_nan_in_a_frame_is_found() {
        use crate::geometry::Vec3;
        use crate::particles::{Kind, Particles};
        let d = Scratch::new("stress-vtu");
        let mut p = Particles::default();
        p.push(Kind::Fluid, Vec3::new(0.1, 0.2, 0.0), Vec3::zeros());
        crate::output::write_vtu(&d.join("frame_000000.vtu"), &p, 0.0, 0).unwrap();
        assert!(outputs_finite(&d).is_ok());
        p.u[0].y = f64::NAN;
        crate::output::write_vtu(&d.join("frame_000001.vtu"), &p, 0.1, 1).unwrap();
        let e = outputs_finite(&d).unwrap_err();
        assert!(e.contains("frame_000001.vtu"), "{e}");
    }

    #[test]
    fn fitted_exponent_recovers_a_power_law() {
        let pts: Vec<(f64, f64)> = [1e-3, 5e-4, 2.5e-4]
            .iter()
            .map(|&x: &f64| (x, 3.0 * x.powi(-2)))
            .collect();
        assert!((fitted_exponent(&pts).unwrap() + 2.0).abs() < 1e-12);
    }
}
