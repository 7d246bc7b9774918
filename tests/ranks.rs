//! Particles divided among MPI ranks (issue 12): each rank owns the
//! particles of its part of the domain and steps them with a halo of its
//! neighbours' (PetscSF). The answer must not depend on the number of ranks
//! beyond the pressure solve's tolerance.
//!
//! Tolerances: every run solves the PPE to rtol 1e-12; with a condition
//! number of order the unknown count (10³–10⁴ here) the pressure is then
//! exact to about 1e-8 relative, and the positions after 50 steps to Δt²
//! ∇P/ρ of that, far below 1e-8 l0. What differs between rank counts
//! otherwise is the order of the sums (round-off, 1e-13 relative a step).
//! The bounds, 1e-7 of the largest pressure and 1e-7 l0, leave a margin of
//! ten over the solver's share; a halo too thin, a wrong column number or a
//! lost particle gives differences of order one.

pub mod common;

use common::*;
use mpsph::output::{read_vtu, Pvd, VtuData};
use std::path::{Path, PathBuf};

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(format!("{name}.toml"))
}

/// The last frame and the summary of `scene` run on `ranks` ranks.
fn run_on(ranks: usize, scene_file: &Path, extra: &[&str], tag: &str) -> (VtuData, serde_json::Value) {
    let dir = scratch(&format!("ranks_{tag}_{ranks}"));
    let (ok, o, e) = run(mpirun(ranks)
        .arg("run")
        .arg(scene_file)
        .args(extra)
        .args(["--quiet", "--out"])
        .arg(&dir)
        .args(["--", "-ksp_rtol", "1e-12"]));
    assert!(ok, "{tag} on {ranks} ranks failed:\n{o}\n{e}");
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["ranks"].as_u64(), Some(ranks as u64));
    let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
    let last = &pvd.entries().last().unwrap().1;
    (read_vtu(&dir.join(last)).unwrap(), s)
}

/// The largest of `d` and its index.
fn largest(d: impl Iterator<Item = f64>) -> (f64, usize) {
    d.enumerate()
        .fold((0.0, 0), |m, (i, v)| if v > m.0 { (v, i) } else { m })
}

/// Two states particle by particle: positions to 1e-7 l0, velocities to
/// 1e-7 of the velocity scale, pressures to 1e-7 of the largest (module doc).
fn same_state(a: &VtuData, b: &VtuData, what: &str, l0: f64) {
    assert_eq!(a.step, b.step, "{what}: frames of different steps");
    let a = &a.particles;
    let p_max = a.p.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert!(p_max > 0.0, "{what}: no pressure");
    {
        let b = &b.particles;
        assert_eq!(a.id, b.id, "{what}: another set of particles");
        let (dx, wx) = largest(a.x.iter().zip(&b.x).map(|(x, y)| (x - y).norm()));
        let (du, wu) = largest(a.u.iter().zip(&b.u).map(|(x, y)| (x - y).norm()));
        let (dp, worst) = largest(a.p.iter().zip(&b.p).map(|(x, y)| (x - y).abs()));
        // The velocity scale of the time step: the flow's, or √(g l0) at rest.
        let u_max = a.u.iter().map(|u| u.norm()).fold(0.0, f64::max).max((9.81 * l0).sqrt());
        assert!(
            dx <= 1e-7 * l0,
            "{what}: positions differ by {dx:e} m, most at particle {} ({:?} at {:?}; P {} / {}, free surface {} / {})",
            a.id[wx],
            a.kind[wx],
            a.x[wx],
            a.p[wx],
            b.p[wx],
            a.free_surface[wx],
            b.free_surface[wx]
        );
        assert!(
            du <= 1e-7 * u_max,
            "{what}: velocities differ by {du:e} m/s (scale {u_max:e}), most at particle {}",
            a.id[wu]
        );
        assert!(
            dp <= 1e-7 * p_max,
            "{what}: pressures differ by {dp:e} Pa (max {p_max:e}), most at particle {} ({:?} at {:?}, free surface {} / {})",
            a.id[worst],
            a.kind[worst],
            a.x[worst],
            a.free_surface[worst],
            b.free_surface[worst]
        );
    }
}

/// Runs `tag` on 1, 2 and 3 ranks and compares the last frames particle by
/// particle (frames are in id order whatever the number of ranks).
fn agree_on_one_two_three(scene_file: &Path, extra: &[&str], tag: &str, l0: f64) -> Vec<serde_json::Value> {
    let mut frames = Vec::new();
    let mut summaries = Vec::new();
    for ranks in [1, 2, 3] {
        let (f, s) = run_on(ranks, scene_file, extra, tag);
        frames.push(f);
        summaries.push(s);
    }
    for (k, f) in frames.iter().enumerate().skip(1) {
        same_state(&frames[0], f, &format!("{tag}: 1 and {} ranks", k + 1), l0);
    }
    summaries
}

/// On 2 and 3 ranks (the summaries after the one-rank run's) some particle
/// moved to another rank during the run.
fn particles_crossed_cuts(summaries: &[serde_json::Value]) {
    for (k, s) in summaries.iter().enumerate().skip(1) {
        let moved = s["ranks_division"]["moved_per_step"].as_f64().unwrap();
        assert!(moved > 0.0, "{} ranks: no particle crossed a cut", k + 1);
    }
}

/// The dam break (MPS, free surface, collisions, walls): particles cross
/// the cuts as the column collapses, so crossing keeps ids and fields.
#[test]
fn dam_break_on_one_two_and_three_ranks_agree() {
    let l0 = 0.0073;
    let s = agree_on_one_two_three(
        &scene("dam_break"),
        &["--spacing", "0.0073", "--max-steps", "50"],
        "dam_break",
        l0,
    );
    particles_crossed_cuts(&s);
}

/// The hydrostatic tank (the free surface at rest, gravity in the pressure).
#[test]
fn hydrostatic_tank_on_one_two_and_three_ranks_agree() {
    agree_on_one_two_three(
        &scene("hydrostatic"),
        &["--spacing", "0.005", "--max-steps", "50"],
        "hydrostatic",
        0.005,
    );
}

/// Taylor–Green (ISPH, periodic in x and y, shifting): halos wrap round
/// the box, and particles leave one side of a rank's part for the other.
#[test]
fn periodic_taylor_green_on_one_two_and_three_ranks_agree() {
    let s = agree_on_one_two_three(
        &scene("taylor_green_isph"),
        &["--spacing", "0.025", "--max-steps", "50"],
        "taylor_green",
        0.025,
    );
    particles_crossed_cuts(&s);
}

/// The 3D hydrostatic tank: cuts across a 3D box.
#[test]
fn three_d_tank_on_one_two_and_three_ranks_agree() {
    agree_on_one_two_three(
        &scene("hydrostatic_3d"),
        &["--spacing", "0.00625", "--max-steps", "30"],
        "hydrostatic_3d",
        0.00625,
    );
}

/// A checkpoint holds every particle in id order whatever the rank count:
/// a run checkpointed on one rank continues on two, and the reverse, to the
/// state of the unbroken run (dam break, 40 steps, checkpoint at 20).
#[test]
fn a_checkpoint_restarts_on_another_number_of_ranks() {
    let l0 = 0.0073;
    for (first, then) in [(1, 2), (2, 1)] {
        let dir = scratch(&format!("ranks_ckpt_{first}"));
        let (ok, o, e) = run(mpirun(first)
            .arg("run")
            .arg(scene("dam_break"))
            .args(["--spacing", "0.0073", "--max-steps", "40", "--checkpoint-every", "20"])
            .args(["--quiet", "--out"])
            .arg(&dir)
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "unbroken run on {first} ranks failed:\n{o}\n{e}");
        let again = scratch(&format!("ranks_ckpt_{first}_restart_{then}"));
        let (ok, o, e) = run(mpirun(then)
            .arg("run")
            .arg("--restart")
            .arg(dir.join("checkpoint_000020.ckpt"))
            .args(["--max-steps", "40", "--quiet", "--out"])
            .arg(&again)
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "restart on {then} ranks failed:\n{o}\n{e}");
        let last = |d: &Path| {
            let pvd = Pvd::read(&d.join("frames.pvd")).unwrap();
            read_vtu(&d.join(&pvd.entries().last().unwrap().1)).unwrap()
        };
        let (a, b) = (last(&dir), last(&again));
        assert!(a.step > 20, "the last frame ({}) is after the checkpoint", a.step);
        same_state(&a, &b, &format!("unbroken on {first}, restarted on {then}"), l0);
    }
}

/// A NaN put into a particle that rank 1 owns stops both ranks at that
/// step: rank 0 (which gathers every particle) reports it once, with the
/// step, time and id, and keeps the last good state; rank 1 stops without
/// aborting rank 0's writing.
#[test]
fn a_failure_on_one_rank_stops_every_rank_with_one_message() {
    let dir = scratch("ranks_failure");
    let (ok, o, e) = run(mpirun(2)
        .args([
            "run",
            "--spacing",
            "0.0073",
            "--quiet",
            "--inject-nan-after",
            "3",
            "--inject-on-rank",
            "1",
        ])
        .arg("--out")
        .arg(&dir));
    assert!(!ok, "the run must fail:\n{o}\n{e}");
    assert_eq!(e.matches("NaN or Inf").count(), 1, "one report:\n{e}");
    assert!(e.contains("step 3 (t = ") && e.contains("particle ids: ["), "{e}");
    assert!(e.contains("rank 1: stopped with the other ranks"), "{e}");
    assert!(!e.contains("MPI_ABORT"), "no rank aborts the others:\n{e}");
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["status"], "failed", "{s}");
    assert_eq!(s["failed_step"], 3);
    assert!(
        dir.join("checkpoint_000002.ckpt").is_file(),
        "the last good state's checkpoint"
    );
    let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
    let last = read_vtu(&dir.join(&pvd.entries().last().unwrap().1)).unwrap();
    assert_eq!(last.step, 2, "the last frame is the last good state");
    assert!(last.particles.p.iter().all(|p| p.is_finite()));
}

/// A pressure solve that does not converge (one CG iteration allowed) fails
/// on every rank at once: both ranks stop with the same diagnosis, the
/// failed system is written (a collective PETSc view), and rank 0 keeps the
/// last good state.
#[test]
fn a_solve_that_fails_on_every_rank_stops_them_together() {
    let dir = scratch("ranks_ksp_failure");
    let (ok, o, e) = run(mpirun(2)
        .args(["run", "--spacing", "0.0073", "--quiet", "--max-steps", "5", "--out"])
        .arg(&dir)
        .args(["--", "-ksp_max_it", "1", "-ksp_rtol", "1e-14"]));
    assert!(!ok, "the run must fail:\n{o}\n{e}");
    assert_eq!(e.matches("KSP_DIVERGED_ITS").count(), 2, "both ranks say why:\n{e}");
    assert!(!e.contains("MPI_ABORT"), "no rank aborts the others:\n{e}");
    for f in ["ppe_failed_A.bin", "ppe_failed_b.bin", "checkpoint_000000.ckpt"] {
        assert!(dir.join(f).is_file(), "{f} is missing");
    }
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["status"], "failed", "{s}");
}

/// The same with every fluid particle moved by up to 1e-6 l0: no answer may
/// hinge on a particle sitting exactly on a threshold of the lattice (this
/// start found a free-surface correction that did, through an eigensolver).
#[test]
fn a_perturbed_3d_tank_on_one_two_and_three_ranks_agrees() {
    let dir = scratch("ranks_jittered_scene");
    let text = std::fs::read_to_string(scene("hydrostatic_3d")).unwrap();
    let at = text.find("[case]").expect("a [case] table");
    let jittered = format!("{}[jitter]\namplitude = 1e-6\nseed = 1\n\n{}", &text[..at], &text[at..]);
    let file = dir.join("hydrostatic_3d_jittered.toml");
    std::fs::write(&file, jittered).unwrap();
    agree_on_one_two_three(
        &file,
        &["--spacing", "0.00625", "--max-steps", "30"],
        "hydrostatic_3d_jittered",
        0.00625,
    );
}
