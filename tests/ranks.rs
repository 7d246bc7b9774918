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
    let a = &frames[0].particles;
    let p_max = a.p.iter().fold(0.0f64, |m, p| m.max(p.abs()));
    assert!(p_max > 0.0, "{tag}: no pressure");
    for (k, f) in frames.iter().enumerate().skip(1) {
        let b = &f.particles;
        assert_eq!(a.id, b.id, "{tag}: {} ranks wrote another set of particles", k + 1);
        let (dx, wx) =
            a.x.iter()
                .zip(&b.x)
                .enumerate()
                .map(|(i, (x, y))| ((x - y).norm(), i))
                .fold((0.0, 0), |m, d| if d.0 > m.0 { d } else { m });
        let (du, wu) =
            a.u.iter()
                .zip(&b.u)
                .enumerate()
                .map(|(i, (x, y))| ((x - y).norm(), i))
                .fold((0.0, 0), |m, d| if d.0 > m.0 { d } else { m });
        let (dp, worst) =
            a.p.iter()
                .zip(&b.p)
                .enumerate()
                .map(|(i, (x, y))| ((x - y).abs(), i))
                .fold((0.0, 0), |m, d| if d.0 > m.0 { d } else { m });
        // The velocity scale of the time step: the flow's, or √(g l0) at rest.
        let u_max = a.u.iter().map(|u| u.norm()).fold(0.0, f64::max).max((9.81 * l0).sqrt());
        assert!(
            dx <= 1e-7 * l0,
            "{tag}: 1 and {} ranks: positions differ by {dx:e} m, most at particle {} ({:?} at {:?}; P {} / {}, free surface {} / {})",
            k + 1,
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
            "{tag}: 1 and {} ranks: velocities differ by {du:e} m/s (scale {u_max:e}), most at particle {}",
            k + 1,
            a.id[wu]
        );
        assert!(
            dp <= 1e-7 * p_max,
            "{tag}: 1 and {} ranks: pressures differ by {dp:e} Pa (max {p_max:e}), most at particle {} ({:?} at {:?}, free surface {} / {})",
            k + 1,
            a.id[worst],
            a.kind[worst],
            a.x[worst],
            a.free_surface[worst],
            b.free_surface[worst]
        );
    }
    summaries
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
    for (k, s) in s.iter().enumerate().skip(1) {
        let moved = s["ranks_division"]["moved_per_step"].as_f64().unwrap();
        assert!(moved > 0.0, "{} ranks: no particle crossed a cut in 50 steps", k + 1);
    }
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
    for (k, s) in s.iter().enumerate().skip(1) {
        let moved = s["ranks_division"]["moved_per_step"].as_f64().unwrap();
        assert!(moved > 0.0, "{} ranks: no particle crossed a cut in 50 steps", k + 1);
    }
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
