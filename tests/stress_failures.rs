//! Issue 6: every failure stops the run at once with the step, the time, the
//! particles and the reason, leaving the last good frame and a checkpoint; a
//! restart from a checkpoint reproduces the unbroken run bit for bit; Ctrl-C
//! writes a checkpoint and exits cleanly; explicit viscosity states and
//! enforces its stability limit, the implicit solve has none.

pub mod common;

use common::{checkpoints_in, mpsph, read_json, run, scratch};
use mpsph::output::{read_vtu, Checkpoint};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn case(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("cases").join(name)
}

/// A scene file derived from `base`: the line of each key in `replace` is
/// replaced by the given line, and lines are inserted after table headers.
fn derived(dir: &Path, base: &str, replace: &[(&str, &str)], after: &[(&str, &str)]) -> PathBuf {
    let text = std::fs::read_to_string(case(base)).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let key = line.split('=').next().unwrap().trim();
        match replace.iter().find(|(k, _)| *k == key) {
            Some((_, v)) => {
                out.push_str(v);
                out.push('\n');
            }
            None => {
                out.push_str(line);
                out.push('\n');
            }
        }
        for (table, add) in after {
            if line.trim() == *table {
                out.push_str(add);
                out.push('\n');
            }
        }
    }
    let p = dir.join(format!("{}.toml", base.trim_end_matches(".toml")));
    std::fs::write(&p, out).unwrap();
    p
}

/// Koshizuka & Oka's gravity and walls, for the failures a tank at rest shows with them.
const LEGACY_WALLS: &str =
    "gravity = \"body-force\"\nwalls = \"rows\"\nwall_rows = \"source\"\nsurface_correction = false";

/// The failed step reported on stderr: "step N (t = T s): reason" → (N, T).
fn reported_step(stderr: &str) -> (usize, f64) {
    let at = stderr.rfind(" (t = ").expect("the failure names the step and time");
    let n = stderr[..at].rsplit(' ').next().unwrap().parse().unwrap();
    let t = stderr[at + 6..].split(" s)").next().unwrap().parse().unwrap();
    (n, t)
}

/// Checks the common shape of a failed run and returns its stderr.
fn failed_run(out: &Path, cmd: &mut std::process::Command, reason: &str) -> String {
    let (ok, _, err) = run(cmd);
    assert!(!ok, "the run must fail: {err}");
    assert!(err.contains(reason), "reason `{reason}` missing: {err}");
    let (step, t) = reported_step(&err);
    assert!(step >= 1 && t > 0.0, "{err}");
    // The last good state: a readable frame and checkpoint of step − 1.
    let ck = out.join(format!("checkpoint_{:06}.ckpt", step - 1));
    let mut c = Checkpoint::read(&ck).unwrap_or_else(|e| panic!("{}: {e:#}\n{err}", ck.display()));
    assert_eq!(c.step as usize, step - 1);
    assert!(c.time < t);
    let mut frames: Vec<_> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "vtu"))
        .collect();
    frames.sort();
    let last = read_vtu(frames.last().unwrap()).unwrap();
    assert_eq!(last.step as usize, step - 1, "{err}");
    // The same particles (a frame is read in id order, a checkpoint holds the run's order).
    c.particles.sort_by_id();
    assert_eq!(last.particles, c.particles);
    for p in &last.particles.p {
        assert!(p.is_finite());
    }
    err
}

#[test]
fn ksp_failure_is_reported_and_the_last_good_state_kept() {
    let d = scratch("fail-ksp");
    let out = d.join("run");
    failed_run(
        &out,
        mpsph()
            .args([
                "run",
                case("hydrostatic.toml").to_str().unwrap(),
                "--spacing",
                "0.02",
                "--quiet",
            ])
            .arg("--out")
            .arg(&out)
            .args(["--", "-ksp_type", "richardson", "-pc_type", "none", "-ksp_max_it", "1"]),
        "KSP_DIVERGED_ITS",
    );
}

/// The hydrostatic tank at 0.02 m with a test hook that damages the state
/// after step 3; the run must stop there, naming `reason` and particle 0.
fn injected_failure(name: &str, hook: &str, reason: &str) {
    let out = scratch(name).join("run");
    let err = failed_run(
        &out,
        mpsph()
            .args([
                "run",
                case("hydrostatic.toml").to_str().unwrap(),
                "--spacing",
                "0.02",
                "--quiet",
            ])
            .args([hook, "3", "--out"])
            .arg(&out),
        reason,
    );
    assert_eq!(reported_step(&err).0, 3);
    assert!(err.contains("particle ids: [0]"), "{err}");
}

#[test]
fn nan_is_detected() {
    injected_failure("fail-nan", "--inject-nan-after", "NaN or Inf");
}

#[test]
fn a_particle_leaving_the_domain_is_detected() {
    // The test hook moves particle 0 beyond the right wall after step 3 (an
    // open tank has no ceiling: spray may fly over the box and fall back).
    injected_failure("fail-domain", "--inject-escape-after", "left the domain");
}

/// A blow-up stops the run however slowly Δt shrinks: a fluid particle faster
/// than `[time] speed_limit` (default ten times the free-fall speed √(2 g L)
/// over the fluid's initial height L) is a failure. Here the limit is set to
/// 0.5 m/s, which the collapsing column passes within a few hundredths of a
/// second: the run stops at the first step past it, and the last good state
/// on disk is at or below it.
#[test]
fn a_particle_faster_than_the_speed_limit_stops_the_run() {
    let d = scratch("fail-speed");
    let scene = derived(
        &d,
        "dam_break.toml",
        &[("spacing", "spacing = 0.0073")],
        &[("[time]", "speed_limit = 0.5")],
    );
    let out = d.join("run");
    let err = failed_run(
        &out,
        mpsph().arg("run").arg(&scene).args(["--quiet", "--out"]).arg(&out),
        "faster than the speed limit 5.000e-1 m/s",
    );
    assert!(err.contains("particle ids: [") && err.contains("fastest"), "{err}");
    let last = last_frame(&out);
    let fastest = (0..last.particles.len())
        .filter(|&i| last.particles.kind[i] == mpsph::particles::Kind::Fluid)
        .map(|i| last.particles.u[i].norm())
        .fold(0.0, f64::max);
    assert!(
        fastest <= 0.5 && fastest > 0.0,
        "the last good state's fastest particle: {fastest} m/s"
    );
    // The default: ten times √(2 g L), L = H − l0 between the fluid's lowest and highest centres.
    let out = d.join("default");
    let (ok, o, e) = run(mpsph()
        .arg("run")
        .arg(case("dam_break.toml"))
        .args(["--spacing", "0.0073", "--max-steps", "2", "--quiet", "--out"])
        .arg(&out));
    assert!(ok, "{o}{e}");
    let s = read_json(&out.join("summary.json"));
    let want = 10.0 * (2.0 * 9.81f64 * (0.292 - 0.0073)).sqrt();
    let got = s["speed_limit"].as_f64().unwrap();
    assert!(
        (got - want).abs() < 1e-9 * want,
        "default speed limit {got}, expected {want}"
    );
}

#[test]
fn a_particle_inside_a_wall_is_detected() {
    // A fixed Δt = 0.05 s with gravity as a force: one step drops the fluid
    // g Δt² = 2.5 cm, more than a spacing, through the floor's wall particles.
    let d = scratch("fail-wall");
    let scene = derived(
        &d,
        "hydrostatic.toml",
        &[("dt_max", "dt = 0.05"), ("spacing", "spacing = 0.02")],
        &[("[pressure]", LEGACY_WALLS)],
    );
    let out = d.join("run");
    let err = failed_run(
        &out,
        mpsph().arg("run").arg(&scene).args(["--quiet", "--out"]).arg(&out),
        "inside a wall",
    );
    assert!(err.contains("particle ids: ["), "{err}");
}

/// The particles of the last frame of a folder.
fn last_frame(dir: &Path) -> mpsph::output::VtuData {
    let mut frames: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "vtu"))
        .collect();
    frames.sort();
    read_vtu(frames.last().unwrap()).unwrap()
}

#[test]
fn a_restart_reproduces_the_unbroken_run_bit_for_bit() {
    let d = scratch("restart");
    let (a, b) = (d.join("unbroken"), d.join("restarted"));
    let dam = case("dam_break.toml");
    let base = [
        "--spacing",
        "0.0073",
        "--max-steps",
        "60",
        "--checkpoint-every",
        "20",
        // Reordered by cell after the restart too (steps 30 and 45).
        "--reorder-every",
        "15",
        "--quiet",
    ];
    let (ok, _, err) = run(mpsph().arg("run").arg(&dam).args(base).arg("--out").arg(&a));
    assert!(ok, "{err}");
    let ck = a.join("checkpoint_000020.ckpt");
    let (ok, _, err) = run(mpsph()
        .args([
            "run",
            "--max-steps",
            "60",
            "--reorder-every",
            "15",
            "--quiet",
            "--restart",
        ])
        .arg(&ck)
        .arg("--out")
        .arg(&b));
    assert!(ok, "{err}");
    // The last frame both wrote (t = 0.01 s) and the final states (step 60).
    let (fa, fb) = (last_frame(&a), last_frame(&b));
    assert_eq!((fa.step, fa.time), (fb.step, fb.time));
    assert!(
        fa.step > 20,
        "the last frame (step {}) is not after the restart",
        fa.step
    );
    let end = |d: &Path| Checkpoint::read(&d.join("checkpoint_000060.ckpt")).unwrap().particles;
    // Bit for bit: equal bits of every position, velocity and pressure.
    let bits = |p: &mpsph::particles::Particles| {
        let x = p.x.iter().chain(&p.u).flat_map(|v| [v.x, v.y, v.z]);
        x.chain(p.p.iter().copied()).map(f64::to_bits).collect::<Vec<u64>>()
    };
    assert_eq!(bits(&fa.particles), bits(&fb.particles));
    assert_eq!(bits(&end(&a)), bits(&end(&b)));
    // The restart kept the checkpoint interval: its checkpoints are the same files.
    for k in [40, 60] {
        let name = format!("checkpoint_{k:06}.ckpt");
        assert_eq!(
            std::fs::read(a.join(&name)).unwrap(),
            std::fs::read(b.join(&name)).unwrap()
        );
    }
    // Something moved, so the comparison is not trivially true.
    let c0 = Checkpoint::read(&ck).unwrap();
    assert_ne!(c0.particles.x, end(&a).x);
    let s = read_json(&b.join("summary.json"));
    assert_eq!(s["steps"], 60);
}

#[test]
fn damaged_or_foreign_checkpoints_are_refused() {
    let d = scratch("restart-bad");
    let a = d.join("run");
    let (ok, _, err) = run(mpsph()
        .args([
            "run",
            "--spacing",
            "0.0146",
            "--max-steps",
            "2",
            "--checkpoint-every",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(&a));
    assert!(ok, "{err}");
    let bytes = std::fs::read(a.join("checkpoint_000002.ckpt")).unwrap();
    let cut = d.join("cut.ckpt");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (ok, _, err) = run(mpsph()
        .args(["run", "--restart"])
        .arg(&cut)
        .arg("--out")
        .arg(d.join("o1")));
    assert!(!ok && err.contains("truncated"), "{err}");
    let foreign = a.join("frame_000000.vtu");
    let (ok, _, err) = run(mpsph()
        .args(["run", "--restart"])
        .arg(&foreign)
        .arg("--out")
        .arg(d.join("o2")));
    assert!(!ok && err.contains("not an mpsph checkpoint"), "{err}");
    let mut flipped = bytes.clone();
    let k = flipped.len() - 5;
    flipped[k] ^= 0x10;
    let bad = d.join("flipped.ckpt");
    std::fs::write(&bad, &flipped).unwrap();
    let (ok, _, err) = run(mpsph()
        .args(["run", "--restart"])
        .arg(&bad)
        .arg("--out")
        .arg(d.join("o3")));
    assert!(!ok && err.contains("checksum"), "{err}");
    // A sound checkpoint with options that would change its scene, or an
    // end it has passed: refused, naming the option, before any output.
    let good = a.join("checkpoint_000002.ckpt");
    for (k, (extra, named)) in [
        (&["--weight", "cubic_spline"][..], "--weight"),
        (&["--source", "density"][..], "--source"),
        (&["--kernel", "wendland_c2"][..], "--kernel"),
        (&["--end", "0.001"][..], "not after the checkpoint's time"),
    ]
    .into_iter()
    .enumerate()
    {
        let out = d.join(format!("refused{k}"));
        let (ok, _, err) = run(mpsph()
            .args(["run", "--restart"])
            .arg(&good)
            .args(extra)
            .arg("--out")
            .arg(&out));
        assert!(!ok && err.contains(named), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?}: the output folder was made");
    }
}

#[test]
fn sigint_writes_a_checkpoint_and_exits_cleanly() {
    let d = scratch("sigint");
    let out = d.join("run");
    let child = mpsph()
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the run is stepping (its time series has rows).
    let t0 = Instant::now();
    loop {
        let rows = std::fs::read_to_string(out.join("timeseries.csv")).map_or(0, |s| s.lines().count());
        if rows > 3 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the run did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let st = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted (SIGINT)"), "{err}");
    let ck = checkpoints_in(&out);
    assert_eq!(ck.len(), 1, "{err}");
    let mut c = Checkpoint::read(&ck[0]).unwrap();
    assert!(c.step > 0);
    // The frame written on the way out is the checkpoint's state (a frame
    // is read in id order, a checkpoint holds the run's order).
    c.particles.sort_by_id();
    assert_eq!(last_frame(&out).particles, c.particles);
    // And the run continues from it.
    let (ok, _, err) = run(mpsph()
        .args(["run", "--quiet", "--max-steps"])
        .arg((c.step + 2).to_string())
        .arg("--restart")
        .arg(&ck[0])
        .arg("--out")
        .arg(d.join("resumed")));
    assert!(ok, "{err}");
    assert_eq!(read_json(&d.join("resumed/summary.json"))["steps"], c.step + 2);
}

/// A viscous channel at ν = 1 m²/s, l0 = 0.01 m: explicit limit C l0²/ν ≈ 1e-4 s.
fn viscous_channel(dir: &Path, dt: &str, extra_time: &str, extra_fluid: &str) -> PathBuf {
    let p = dir.join("channel.toml");
    std::fs::write(
        &p,
        format!(
            "spacing = 0.01\n[case]\nkind = \"poiseuille\"\nwidth = 0.2\nlength = 0.1\nbody_force = 100.0\nwall_layers = 4\n\
             [fluid]\ndensity = 1000.0\nviscosity = 1.0\n{extra_fluid}\n[method]\nkind = \"mps\"\n\
             [pressure]\nsource = \"divergence\"\ngradient = \"difference\"\n\
             [time]\nend = 0.2\ndt = {dt}\n{extra_time}\n"
        ),
    )
    .unwrap();
    p
}

#[test]
fn explicit_viscosity_refuses_a_step_past_its_limit_and_implicit_has_none() {
    let d = scratch("viscous");
    // C = 1.00 for r_e = 3.1 (reference CSV): the limit is 1.00e-4 s.
    let scene = viscous_channel(&d, "1.0e-3", "", "");
    let (ok, _, err) = run(mpsph().arg("run").arg(&scene).arg("--out").arg(d.join("refused")));
    assert!(
        !ok && err.contains("exceeds the explicit viscous stability limit"),
        "{err}"
    );
    assert!(err.contains("C = 0.99") || err.contains("C = 1.00"), "{err}");

    // Within the limit (0.95 of it), explicit: the reference steady profile.
    let scene = viscous_channel(&d, "0.95e-4", "", "");
    let (ok, _, err) = run(mpsph()
        .arg("run")
        .arg(&scene)
        .args(["--quiet", "--out"])
        .arg(d.join("explicit")));
    assert!(ok, "{err}");
    let ex = read_json(&d.join("explicit/summary.json"));
    let u_ex = ex["metrics"]["centreline_velocity"].as_f64().unwrap();

    // Just past it (1.05 of it), ignored: the run blows up and is stopped.
    let scene = viscous_channel(&d, "1.05e-4", "viscous_limit = \"ignore\"", "");
    let (ok, _, err) = run(mpsph()
        .arg("run")
        .arg(&scene)
        .args(["--quiet", "--out"])
        .arg(d.join("ignored")));
    assert!(!ok && err.contains("the run stopped"), "{err}");

    // Implicit at 10 × the limit: stable, the same steady profile up to the
    // O(Δt ν / L²) = 2.5 % splitting difference of the two schemes.
    let scene = viscous_channel(&d, "1.0e-3", "", "implicit_viscosity = true");
    let (ok, _, err) = run(mpsph()
        .arg("run")
        .arg(&scene)
        .args(["--quiet", "--out"])
        .arg(d.join("implicit")));
    assert!(ok, "{err}");
    let im = read_json(&d.join("implicit/summary.json"));
    let u_im = im["metrics"]["centreline_velocity"].as_f64().unwrap();
    assert!(
        (u_im - u_ex).abs() / u_ex < 1e-3 / 0.04,
        "implicit {u_im} explicit {u_ex}"
    );
    assert!(im["viscous_ksp_iterations"].as_u64().unwrap() > 0);
    assert!(im["explicit_viscous_limit"].is_null());
}

/// A solver option PETSc cannot take (an unknown preconditioner) is an
/// error before the run touches its output folder: `--force` over an
/// earlier run's folder keeps that run's files, byte for byte.
#[test]
fn an_unknown_solver_type_is_refused_before_the_output_is_replaced() {
    let d = scratch("unknown-pc");
    let out = d.join("run");
    // The built-in dam break, two steps at a/10, into `out`.
    let coarse = |extra: &[&str]| {
        run(mpsph()
            .args(["run", "--spacing", "0.0146", "--max-steps", "2", "--quiet", "--out"])
            .arg(&out)
            .args(extra))
    };
    let (ok, _, err) = coarse(&[]);
    assert!(ok, "{err}");
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let files = std::fs::read_dir(&out).unwrap().count();
    let (ok, _, err) = coarse(&["--force", "--", "-pc_type", "nosuchpc"]);
    assert!(!ok, "ran with an unknown preconditioner");
    assert!(
        err.contains("nosuchpc") && err.contains("PETSc options of the pressure solve"),
        "{err}"
    );
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), before);
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), files);
}
