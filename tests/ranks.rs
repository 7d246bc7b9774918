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
use std::time::{Duration, Instant};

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
    (read_vtu(&last_frame(&dir)).unwrap(), s)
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

/// The dam break (MPS, free surface, collisions, walls, the interior's
/// density relaxed, which reads the free-surface flags of the neighbours,
/// halo particles' among them): particles cross the cuts as the column
/// collapses, so crossing keeps ids and fields.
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
    // The measured series: the main body's front and residual height are
    // particle positions (1e-7 l0, as the states), the spray a count of
    // particles with few neighbours, which each rank takes of its own with
    // the others' within 2.1 l0 received: the same count, or one particle
    // off where a distance sits at the radius to round-off. Front and
    // height are scaled by the column: x/a and h/(2a), a = 0.146 m. The
    // interior's median n/n0 is a bin centre of a histogram the ranks add
    // up: the same bin, or the next where a value sits at a bin's edge.
    let a = 0.146;
    let fluid = s[0]["fluid_particles"].as_f64().unwrap();
    let columns = [
        ("front_Z", 1e-7 * l0 / a),
        ("height_eta", 1e-7 * l0 / (2.0 * a)),
        ("spray_fraction", 1.0 / fluid),
        ("interior_density", 1e-3 * (1.0 + 1e-9)),
    ];
    measured_alike("dam_break", &s, &columns, 50);
}

/// The PNG snapshots a run wrote into `dir`.
fn snapshots_in(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("snapshot_")
        })
        .count()
}

/// The columns `(name, bound)` of `tag`'s time series on 2 and 3 ranks
/// against one rank's (`rows` rows), and the gathers: nothing goes to rank
/// 0 to be measured, it gathers the start, each frame and snapshot it
/// writes, and the end, not each step.
fn measured_alike(tag: &str, summaries: &[serde_json::Value], columns: &[(&str, f64)], rows: usize) {
    let series = |ranks: usize| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("ranks_{tag}_{ranks}"));
        let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
        let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let at: Vec<usize> = columns
            .iter()
            .map(|(name, _)| {
                head.iter()
                    .position(|c| c == name)
                    .unwrap_or_else(|| panic!("no column {name}"))
            })
            .collect();
        let values: Vec<Vec<f64>> = csv
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
                at.iter().map(|&k| v[k]).collect()
            })
            .collect();
        let frames = Pvd::read(&dir.join("frames.pvd")).unwrap().entries().len();
        (values, frames + snapshots_in(&dir))
    };
    let (one, _) = series(1);
    assert_eq!(one.len(), rows);
    for (k, s) in summaries.iter().enumerate().skip(1) {
        let (values, written) = series(k + 1);
        for (step, (x, y)) in one.iter().zip(&values).enumerate() {
            for (c, (name, bound)) in columns.iter().enumerate() {
                assert!(
                    (x[c] - y[c]).abs() <= *bound,
                    "{tag}, {} ranks, step {}: {name} {} against {} on one rank",
                    k + 1,
                    step + 1,
                    y[c],
                    x[c]
                );
            }
        }
        let gathers = s["ranks_division"]["gathers"].as_u64().unwrap() as usize;
        assert!(
            gathers <= written + 1,
            "{tag}, {} ranks: {gathers} gathers for {written} frames and snapshots",
            k + 1
        );
    }
}

/// The dam break as a scene of shapes, with a front tracker of its own: its
/// integrals (sums over each rank's fluid: the kinetic energy, the centre
/// of mass and the extent to round-off of the states), its front and the
/// dam break's metrics are measured on the ranks as on one. The
/// free-surface particles kept inside by the asymmetry test are each
/// rank's own (a halo particle's are its owner's), to a particle or two
/// where a test sits at its threshold to round-off.
#[test]
fn a_scene_of_shapes_is_measured_on_its_ranks_as_on_one() {
    let l0 = 0.00365;
    let s = agree_on_one_two_three(
        &scene("shapes/dam_break"),
        &["--max-steps", "50"],
        "shapes_dam_break",
        l0,
    );
    let fluid = s[0]["fluid_particles"].as_f64().unwrap();
    let columns = [
        ("front_x", 1e-7 * l0),
        ("front_Z", 1e-7 * l0 / 0.146),
        ("spray_fraction", 1.0 / fluid),
        ("centre_x", 1e-7 * l0),
        ("centre_y", 1e-7 * l0),
        ("extent_x", 2e-7 * l0),
        (
            "kinetic_energy",
            1e-6 * s[0]["metrics"]["kinetic_energy_end"].as_f64().unwrap(),
        ),
        ("surface_kept_inside", 2.0),
    ];
    measured_alike("shapes_dam_break", &s, &columns, 50);
}

/// `--frames-per-rank`: each rank writes its own particles of every frame
/// and rank 0 a `.pvtu` of the pieces; the pieces together are the frame
/// one rank writes whole (to the states' bounds, in id order), each piece
/// a rank's share, and no frame is gathered to rank 0.
#[test]
fn frames_written_by_every_rank_are_the_one_rank_frames() {
    let l0 = 0.0073;
    let extra = ["--spacing", "0.0073", "--max-steps", "30"];
    let (whole, _) = run_on(1, &scene("dam_break"), &extra, "pieces");
    let dir = scratch("ranks_pieces_split");
    let (ok, o, e) = run(mpirun(2)
        .arg("run")
        .arg(scene("dam_break"))
        .args(extra)
        .args(["--frames-per-rank", "--quiet", "--out"])
        .arg(&dir)
        .args(["--", "-ksp_rtol", "1e-12"]));
    assert!(ok, "--frames-per-rank on 2 ranks failed:\n{o}\n{e}");
    let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
    let one = Pvd::read(&Path::new(env!("CARGO_TARGET_TMPDIR")).join("ranks_pieces_1/frames.pvd")).unwrap();
    assert_eq!(pvd.entries().len(), one.entries().len(), "frames");
    for (time, file) in pvd.entries() {
        assert!(file.ends_with(".pvtu"), "{file} at t = {time}: not a frame in pieces");
        let pieces = mpsph::output::vtu::pvtu_pieces(&dir.join(file)).unwrap();
        assert_eq!(pieces.len(), 2, "{file}: pieces");
        let sizes: Vec<usize> = pieces.iter().map(|p| read_vtu(p).unwrap().particles.len()).collect();
        assert!(
            sizes.iter().all(|&n| n > 0),
            "{file}: a rank wrote no particle: {sizes:?}"
        );
    }
    let last = mpsph::output::read_frame(&dir.join(&pvd.entries().last().unwrap().1)).unwrap();
    same_state(&whole, &last, "frames in pieces on 2 ranks against one rank's", l0);
    let s = read_json(&dir.join("summary.json"));
    let snapshots = snapshots_in(&dir);
    // The start (the first sample), the snapshots and the end: no frame.
    let gathers = s["ranks_division"]["gathers"].as_u64().unwrap() as usize;
    assert!(
        gathers <= snapshots + 2,
        "{gathers} gathers for {snapshots} snapshots and {} frames",
        pvd.entries().len()
    );
}

/// A piece that cannot be written (a folder in its place on rank 1) stops
/// both ranks after that frame with one diagnosis naming the rank, the
/// frame and the reason; the index lists only the frames written whole,
/// the last good state the last of them.
#[test]
fn a_piece_that_cannot_be_written_stops_every_rank_with_the_reason() {
    let dir = scratch("ranks_pieces_blocked");
    std::fs::create_dir_all(dir.join("frame_000001_1.vtu")).unwrap();
    let (ok, _, e) = run(mpirun(2)
        .arg("run")
        .arg(scene("dam_break"))
        .args([
            "--spacing",
            "0.0073",
            "--max-steps",
            "30",
            "--frames-per-rank",
            "--force",
            "--quiet",
            "--out",
        ])
        .arg(&dir));
    assert!(!ok, "the run went on without rank 1's piece");
    assert!(
        e.contains("frame 1 (step ")
            && e.contains("rank 1 could not write its piece: cannot rename")
            && e.contains("Is a directory"),
        "{e}"
    );
    assert!(!e.contains("MPI_ABORT"), "a rank was aborted: {e}");
    // Frame 0, then the last good state (the step before), whole from rank 0.
    let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
    assert_eq!(pvd.entries().len(), 2, "{:?}", pvd.entries());
    assert!(!dir.join("frame_000001.pvtu").exists());
    assert!(dir.join("frame_000001.vtu").is_file());
    assert_eq!(read_json(&dir.join("summary.json"))["status"], "failed");
}

/// A frame rank 0 cannot write (gathered, the default) or a checkpoint
/// stops every rank after that step, with the frame or the step, the time
/// and the reason, without `MPI_Abort`; the index keeps the frames before
/// it. One rank says the same.
#[test]
fn output_rank_0_cannot_write_stops_every_rank_with_the_reason() {
    let cases = [
        ("frame_000001.vtu", &[][..], "frame 1 (step ", Some(1)),
        (
            "checkpoint_000010.ckpt",
            &["--checkpoint-every", "10"][..],
            "the output of step 10 (",
            None,
        ),
    ];
    for (blocked, extra, when, frames) in cases {
        for ranks in [1, 2] {
            let dir = scratch(&format!("ranks_output_blocked_{ranks}"));
            std::fs::create_dir_all(dir.join(blocked)).unwrap();
            let (ok, _, e) = run(mpirun(ranks)
                .arg("run")
                .arg(scene("dam_break"))
                .args(["--spacing", "0.0073", "--max-steps", "30", "--force", "--quiet"])
                .args(extra)
                .arg("--out")
                .arg(&dir));
            assert!(!ok, "{ranks} ranks: the run went on without {blocked}");
            assert!(
                e.contains(when) && e.contains("could not be written") && e.contains("Is a directory"),
                "{ranks} ranks, {blocked}: {e}"
            );
            if ranks > 1 {
                let others = format!("rank 1: stopped with the other ranks (rank 0 could not write {when}");
                assert!(e.contains(&others), "{blocked}: {e}");
            }
            assert!(
                !e.contains("MPI_ABORT"),
                "{ranks} ranks, {blocked}: a rank was aborted: {e}"
            );
            let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
            let kept = pvd.entries().len();
            assert!(
                kept > 0 && frames.is_none_or(|f| kept == f),
                "{ranks} ranks, {blocked}: {kept} frames"
            );
            // Stopped as a failed step is: the summary says so, the state
            // before the step is kept, and no temporary is left behind.
            let s = read_json(&dir.join("summary.json"));
            assert_eq!(s["status"], "failed", "{ranks} ranks, {blocked}: {s}");
            let failed = s["failed_step"].as_u64().unwrap();
            assert_eq!(s["steps"].as_u64(), Some(failed - 1), "{ranks} ranks, {blocked}: {s}");
            if frames.is_none() {
                assert_eq!(failed, 10, "{ranks} ranks: {s}");
                assert!(
                    dir.join("checkpoint_000009.ckpt").is_file(),
                    "{ranks} ranks: no checkpoint of step 9"
                );
            }
            let temporaries: Vec<_> = std::fs::read_dir(&dir)
                .unwrap()
                .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
                .filter(|n| n.starts_with('.'))
                .collect();
            assert!(temporaries.is_empty(), "{ranks} ranks, {blocked}: {temporaries:?}");
        }
    }
}

/// The same dam break cut again whenever the ranks' counts differ
/// (`--rebalance-above 1`): new cuts in the middle of the run, each a
/// migration of whole parts of the domain, change nothing in the answer.
#[test]
fn a_dam_break_cut_again_during_the_run_agrees_with_one_rank() {
    let l0 = 0.0073;
    let s = agree_on_one_two_three(
        &scene("dam_break"),
        &["--spacing", "0.0073", "--max-steps", "50", "--rebalance-above", "1"],
        "dam_break_rebalanced",
        l0,
    );
    for (k, s) in s.iter().enumerate().skip(1) {
        let d = &s["ranks_division"];
        assert_eq!(d["rebalance_above"].as_f64(), Some(1.0), "{d}");
        assert!(
            d["rebalances"].as_u64().unwrap() > 0,
            "{} ranks: never cut again: {d}",
            k + 1
        );
    }
}

/// The hydrostatic tank (the free surface at rest, gravity in the pressure).
/// Its metrics are sums (`CaseMetrics::tally`): on 2 and 3 ranks each rank
/// sums its own particles and nothing is gathered to rank 0 but the start
/// and the end (the two frames of this run), as for the dam break, whose
/// spray count also reads the other ranks' particles near the cuts. The
/// measured series agree with one rank's to the solve's tolerance (the
/// pressure to 1e-8 relative, module doc).
#[test]
fn hydrostatic_tank_on_one_two_and_three_ranks_agree() {
    let summaries = agree_on_one_two_three(
        &scene("hydrostatic"),
        &["--spacing", "0.005", "--max-steps", "50"],
        "hydrostatic",
        0.005,
    );
    let series = |ranks: usize| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("ranks_hydrostatic_{ranks}"));
        let frames = Pvd::read(&dir.join("frames.pvd")).unwrap().entries().len();
        let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
        let column = csv
            .lines()
            .next()
            .unwrap()
            .split(',')
            .position(|c| c == "bottom_pressure");
        let column = column.expect("a bottom_pressure column");
        let bottom: Vec<f64> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(column).unwrap().parse().unwrap())
            .collect();
        (frames, bottom)
    };
    let (_, one) = series(1);
    assert_eq!(one.len(), 50);
    for (k, s) in summaries.iter().enumerate().skip(1) {
        let (frames, bottom) = series(k + 1);
        assert_eq!(
            frames, 2,
            "frames between the start and the end: the count below assumes none"
        );
        assert_eq!(
            s["ranks_division"]["gathers"].as_u64(),
            Some(2),
            "{} ranks: gathers to rank 0 beyond the start and the end",
            k + 1
        );
        for (step, (a, b)) in one.iter().zip(&bottom).enumerate() {
            assert!(
                (a - b).abs() <= 1e-8 * a.abs(),
                "{} ranks, step {}: bottom pressure {b} against {a} on one rank",
                k + 1,
                step + 1
            );
        }
    }
}

/// A rank holds its particles in the order of the neighbour search's cells,
/// put so every `--reorder-every` steps (each rank its own; migration
/// appends the arrivals): only the order of the sums changes, so runs
/// reordered every step, on one rank and on two, agree with one never
/// reordered as runs on different rank counts do (module doc), on the dam
/// break (free surface, walls, collisions) and on Taylor–Green (periodic,
/// the hierarchy kept across steps but rebuilt on each new numbering).
#[test]
fn the_particles_order_in_memory_changes_only_round_off() {
    for (name, l0, steps) in [("dam_break", 0.0073, "50"), ("taylor_green_isph", 0.025, "50")] {
        let spacing = l0.to_string();
        let base = ["--spacing", &spacing, "--max-steps", steps, "--reorder-every"];
        let tag = format!("reorder_{name}");
        let runs: Vec<_> = [(1, "0"), (1, "1"), (2, "1")]
            .iter()
            .map(|&(ranks, k)| {
                let args: Vec<&str> = base.iter().copied().chain([k]).collect();
                run_on(ranks, &scene(name), &args, &format!("{tag}_{k}"))
            })
            .collect();
        let (never, _) = &runs[0];
        for ((a, s), what) in runs[1..].iter().zip(["one rank", "two ranks"]) {
            assert_eq!(s["steps"], 50, "{name}: {s}");
            assert!(a.step > 40, "{name}: the last frame is of step {}", a.step);
            same_state(
                a,
                never,
                &format!("{name}: reordered every step on {what}, and never"),
                l0,
            );
        }
    }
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

/// A checkpoint holds every particle with its id (on one rank in the run's
/// order by cell, gathered from several in id order): a run checkpointed
/// on one rank continues on two, and the reverse, to the state of the
/// unbroken run (dam break, 40 steps, checkpoint at 20).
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
/// step: rank 1 finds it in its own particles, rank 0 gathers every
/// particle, reports it once, with the step, time and id, and keeps the last
/// good state; rank 1 stops without aborting rank 0's writing. The same when
/// the run measures only every 10th step (`--sample-every 10`, nothing
/// gathered between): failures are checked every step.
#[test]
fn a_failure_on_one_rank_stops_every_rank_with_one_message() {
    for sampling in [&[][..], &["--sample-every", "10"][..]] {
        let dir = scratch(&format!("ranks_failure_{}", sampling.len()));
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
            .args(sampling)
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
        assert_eq!(
            Some(last.particles.len() as u64),
            s["particles"].as_u64(),
            "every particle in the last good frame"
        );
    }
}

/// Measuring every 7th step only (`--sample-every 7`): on two ranks nothing
/// is gathered between, and the run is the one-rank run, its time series
/// rows at the same steps (every 7th and the last).
#[test]
fn a_run_sampled_every_seventh_step_agrees_on_one_and_two_ranks() {
    let l0 = 0.0073;
    let extra = ["--spacing", "0.0073", "--max-steps", "30", "--sample-every", "7"];
    let (a, _) = run_on(1, &scene("dam_break"), &extra, "sampled");
    let (b, _) = run_on(2, &scene("dam_break"), &extra, "sampled");
    same_state(&a, &b, "sampled every 7th step, 1 and 2 ranks", l0);
    for ranks in [1, 2] {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("ranks_sampled_{ranks}"));
        let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
        let steps: Vec<u64> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(steps, [7, 14, 21, 28, 30], "{ranks} ranks: rows at steps {steps:?}");
    }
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
    last_good_frame_holds_every_particle(&dir, &s);
}

/// The last frame of the run in `dir` (its last good state, when it
/// failed) is every particle of the summary `s`, not rank 0's part.
fn last_good_frame_holds_every_particle(dir: &Path, s: &serde_json::Value) {
    let pvd = Pvd::read(&dir.join("frames.pvd")).unwrap();
    let last = read_vtu(&dir.join(&pvd.entries().last().unwrap().1)).unwrap();
    assert_eq!(
        Some(last.particles.id.len() as u64),
        s["particles"].as_u64(),
        "the last good frame"
    );
}

#[test]
fn a_pressure_equation_with_no_row_on_any_rank_stops_them_together() {
    // The dam break of shapes with its column one particle high: every
    // particle is free-surface, so the PPE has no unknowns at the first step,
    // on every rank at once (its row count is every rank's). Until this was
    // an error of all ranks, each rank said it and aborted the others.
    let dir = scratch("ranks_no_unknowns");
    let shapes = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/shapes");
    let text = std::fs::read_to_string(shapes.join("dam_break.toml")).unwrap();
    let film = text.replace("hi = [0.146, 0.292]", "hi = [0.146, 0.00365]").replace(
        "file = \"../reference/",
        &format!("file = \"{}/", shapes.join("../reference").display()),
    );
    assert_ne!(film, text, "the column's box");
    let scene_file = dir.join("film.toml");
    std::fs::write(&scene_file, film).unwrap();
    let (ok, o, e) = run(mpirun(2)
        .arg("run")
        .arg(&scene_file)
        .args(["--quiet", "--max-steps", "5", "--out"])
        .arg(dir.join("out")));
    assert!(!ok, "the run must fail:\n{o}\n{e}");
    assert!(e.contains("has no unknowns"), "the reason:\n{e}");
    assert!(e.contains("step 1 (t = "), "the step and the time:\n{e}");
    assert!(!e.contains("MPI_ABORT"), "no rank aborts the others:\n{e}");
    let out = dir.join("out");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "failed", "{s}");
    assert!(out.join("checkpoint_000000.ckpt").is_file(), "the last good checkpoint");
    last_good_frame_holds_every_particle(&out, &s);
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

/// The dam break with implicit viscosity (`fluid.implicit_viscosity`): the
/// viscous solve's rows are the owned fluid particles, its halo columns
/// numbered by their owners and the halo's `u*` sent back by them, as the
/// PPE's. The same answer on 1, 2 and 3 ranks, particles crossing the cuts
/// (its rtol 1e-10: far below the bounds, module doc).
#[test]
fn implicit_viscosity_on_one_two_and_three_ranks_agrees() {
    let file = shipped_scene_with(
        "dam_break",
        "fluid",
        "implicit_viscosity = true",
        "ranks_implicit_scene",
    );
    let l0 = 0.0073;
    let s = agree_on_one_two_three(
        &file,
        &["--spacing", "0.0073", "--max-steps", "50"],
        "dam_break_implicit",
        l0,
    );
    particles_crossed_cuts(&s);
    for (k, s) in s.iter().enumerate() {
        let its = s["viscous_ksp_iterations"].as_u64().unwrap_or(0);
        assert!(its > 0, "{} ranks: no implicit viscous solve", k + 1);
    }
}

/// Two pools with a free surface, and between them water sealed in a
/// cavity of a solid (walls as PPE rows): the cavity's rows reach no known
/// value, a floating group, pinned (`ppe_floating`, 144 rows: its water
/// and walls) on one rank by a search of the rows. On 2 ranks the cut runs
/// through the middle of the cavity (162 of its particles on each side)
/// and the search goes on across it through a star forest: the same rows
/// pinned, the same answer. (Unpinned, the group left the distributed
/// matrix singular, and the run failed.)
#[test]
fn a_floating_group_across_ranks_is_pinned_as_on_one() {
    let dir = scratch("ranks_floating_scene");
    let file = dir.join("sealed_cavity.toml");
    std::fs::write(&file, SEALED_CAVITY).unwrap();
    let s = agree_on_one_two_three(&file, &["--max-steps", "4"], "floating", 0.01);
    measured_alike("floating", &s, &[("ppe_floating", 0.0)], 4);
    let csv = std::fs::read_to_string(Path::new(env!("CARGO_TARGET_TMPDIR")).join("ranks_floating_1/timeseries.csv"))
        .unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|c| *c == "ppe_floating").unwrap();
    // The cavity's 10 × 10 water and the ring of wall particles around it
    // (wall particles have rows; the dummies beyond them do not).
    let group = (0.1f64 / 0.01 + 2.0).powi(2);
    for l in csv.lines().skip(1) {
        let pinned: f64 = l.split(',').nth(col).unwrap().parse().unwrap();
        assert_eq!(pinned, group, "rows pinned: {l}");
    }
}

const SEALED_CAVITY: &str = r#"title = "Two pools, and water sealed in a cavity of a solid between them"
spacing = 0.01

[case]
kind = "shapes"
wall_layers = 4
container = { lo = [0.0, 0.0], hi = [1.2, 0.5], open = ["+y"] }
domain = { lo = [-0.04, -0.04], hi = [1.24, 0.6] }

[[case.fluid]]
shape = "box"
lo = [0.0, 0.0]
hi = [0.4, 0.1]

[[case.fluid]]
shape = "box"
lo = [0.8, 0.0]
hi = [1.2, 0.1]

[[case.fluid]]
shape = "box"
lo = [0.55, 0.25]
hi = [0.65, 0.35]

[[case.solid]]
shape = "box"
lo = [0.51, 0.21]
hi = [0.69, 0.39]

[[case.solid]]
shape = "box"
lo = [0.55, 0.25]
hi = [0.65, 0.35]
subtract = true

[fluid]
density = 1000.0
viscosity = 1.0e-6
gravity = 9.81

[method]
kind = "mps"

[time]
end = 0.05
courant = 0.2

[pressure]
walls = "rows"

[free_surface]
beta = 0.97
asymmetry = 0.2
"#;

/// The ranks `mpirun` (process `launcher`) started: (rank, process id).
fn ranks_of(launcher: u32) -> Vec<(usize, u32)> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // The parent's id is the second field after the parenthesised name.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().nth(1)?.parse::<u32>().ok());
        if ppid != Some(launcher) {
            continue;
        }
        let Ok(env) = std::fs::read(format!("/proc/{pid}/environ")) else {
            continue;
        };
        let rank = env.split(|&b| b == 0).find_map(|v| {
            std::str::from_utf8(v)
                .ok()?
                .strip_prefix("OMPI_COMM_WORLD_RANK=")?
                .parse()
                .ok()
        });
        if let Some(r) = rank {
            found.push((r, pid));
        }
    }
    found.sort_unstable();
    found
}

/// A stop asked by a signal under `mpirun` (issue 12): SIGUSR1 to mpirun,
/// which forwards it to every rank at once; Ctrl-C to mpirun (SIGINT), which
/// waits `odls_base_sigkill_timeout` seconds (1 by default, 5 here), sends
/// every rank a SIGTERM and as long again later a SIGKILL; SIGTERM to rank 1
/// alone (the ranks learn of it through the step's reduction). Each
/// time both ranks stop after the same step, rank 0 writes one checkpoint
/// and a frame of it, and a restart from it on two ranks reaches the
/// unbroken run's state.
#[test]
fn a_signal_under_mpirun_stops_every_rank_after_one_step_with_one_checkpoint() {
    // The built-in dam break (a/40): long enough to be stopped on its way.
    let l0 = 0.00365;
    let base = ["run", "--quiet", "--out"];
    for (how, signal, named) in [
        ("usr1", "-USR1", "SIGUSR1"),
        ("ctrl_c", "-INT", "SIGTERM"),
        ("rank1", "-TERM", "SIGTERM"),
    ] {
        let dir = scratch(&format!("ranks_signal_{how}"));
        let out = dir.join("run");
        let child = mpirun_direct(2, &["--mca", "odls_base_sigkill_timeout", "5"])
            .args(base)
            .arg(&out)
            .args(["--", "-ksp_rtol", "1e-12"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while std::fs::read_to_string(out.join("timeseries.csv")).map_or(0, |s| s.lines().count()) < 4 {
            assert!(t0.elapsed() < Duration::from_secs(60), "{how}: the run did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        let target = match how {
            "rank1" => {
                let ranks = ranks_of(child.id());
                assert_eq!(ranks.len(), 2, "{how}: mpirun's ranks: {ranks:?}");
                ranks[1].1
            }
            _ => child.id(),
        };
        let st = std::process::Command::new("kill")
            .args([signal, &target.to_string()])
            .status()
            .unwrap();
        assert!(st.success(), "{how}: kill {signal} {target}");
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "{how}: an interrupted run must not report success:\n{err}"
        );
        // Every rank says where it stopped: the same step (a rank's line may be
        // cut when mpirun ends the job once rank 0 has left); rank 0 names
        // the checkpoint.
        let said = format!("interrupted ({named}) after step ");
        let steps: Vec<u64> = err
            .match_indices(&said)
            .filter_map(|(k, _)| err[k + said.len()..].split(' ').next()?.parse().ok())
            .collect();
        assert!(!steps.is_empty(), "{how}: no report:\n{err}");
        assert!(
            steps.iter().all(|&s| s == steps[0]),
            "{how}: the ranks stopped after different steps:\n{err}"
        );
        assert_eq!(
            err.matches("; checkpoint ").count(),
            1,
            "{how}: one checkpoint named:\n{err}"
        );
        assert!(!err.contains("MPI_ABORT"), "{how}: no rank aborts the others:\n{err}");
        let ck = checkpoints_in(&out);
        assert_eq!(ck.len(), 1, "{how}: one checkpoint: {ck:?}");
        let step = steps[0];
        assert!(ck[0].ends_with(format!("checkpoint_{step:06}.ckpt")), "{how}: {ck:?}");
        let pvd = Pvd::read(&out.join("frames.pvd")).unwrap();
        let frame = read_vtu(&out.join(&pvd.entries().last().unwrap().1)).unwrap();
        assert_eq!(frame.step, step, "{how}: the frame written on the way out");
        // The run goes on from the checkpoint as if it had not stopped.
        let until = (step + 40).to_string();
        let resumed = dir.join("resumed");
        let (ok, o, e) = run(mpirun(2)
            .args(["run", "--restart"])
            .arg(&ck[0])
            .args(["--max-steps", &until, "--quiet", "--out"])
            .arg(&resumed)
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "{how}: the restart failed:\n{o}\n{e}");
        let unbroken = dir.join("unbroken");
        let (ok, o, e) = run(mpirun(2)
            .args(["run", "--max-steps", &until, "--quiet", "--out"])
            .arg(&unbroken)
            .args(["--checkpoint-every", &step.to_string()])
            .args(["--", "-ksp_rtol", "1e-12"]));
        assert!(ok, "{how}: the unbroken run failed:\n{o}\n{e}");
        // Their last frame of the same step after the stop.
        let frames = |d: &Path| -> Vec<VtuData> {
            let pvd = Pvd::read(&d.join("frames.pvd")).unwrap();
            pvd.entries().iter().map(|e| read_vtu(&d.join(&e.1)).unwrap()).collect()
        };
        let (a, b) = (frames(&unbroken), frames(&resumed));
        let b = b
            .iter()
            .rev()
            .find(|f| f.step > step && a.iter().any(|g| g.step == f.step))
            .unwrap_or_else(|| panic!("{how}: no frame of the same step after step {step}"));
        let a = a.iter().find(|g| g.step == b.step).unwrap();
        same_state(a, b, &format!("{how}: resumed after step {step}"), l0);
    }
}

/// What every rank meets at the start (a scene value out of range, an
/// unknown preconditioner) stops every rank together: rank 0 gives the
/// reason once, the others that they stopped with it, and no rank aborts.
#[test]
fn a_start_every_rank_fails_stops_them_together_with_one_reason() {
    let dir = scratch("ranks_bad_start");
    let cases: [(&[&str], &[&str], &str); 2] = [
        (&["--spacing", "-1"], &[], "must be a positive number"),
        (&["--max-steps", "2"], &["--", "-pc_type", "nosuchpc"], "nosuchpc"),
    ];
    for (k, (args, petsc, reason)) in cases.into_iter().enumerate() {
        let out = dir.join(format!("run{k}"));
        let (ok, _, e) = run(mpirun(2)
            .arg("run")
            .arg(scene("dam_break"))
            .args(args)
            .args(["--quiet", "--out"])
            .arg(&out)
            .args(petsc));
        assert!(!ok, "{args:?}: accepted");
        assert_eq!(e.matches(reason).count(), 1, "{args:?}: the reason not once: {e}");
        assert!(
            e.contains("rank 1: stopped with the other ranks (rank 0 says why)"),
            "{e}"
        );
        assert!(!e.contains("MPI_ABORT"), "{args:?}: a rank was aborted: {e}");
        assert!(!out.exists(), "{args:?}: the output folder was made");
    }
}

/// The commands that run on one process (their runs are child processes)
/// refuse to start as several ranks, saying so once, and write nothing.
#[test]
fn one_process_commands_refuse_several_ranks() {
    let out = scratch("ranks_one_process").join("kernels");
    let (ok, _, e) = run(mpirun(2).args(["kernels", "--weight", "kondo", "--out"]).arg(&out));
    assert!(!ok, "ran as two ranks");
    assert_eq!(e.matches("start it without mpirun").count(), 1, "{e}");
    assert!(!out.exists());
}
