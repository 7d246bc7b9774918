//! Bad scene files are rejected before anything runs, naming the file, the
//! key and the allowed range; output is never overwritten without --force.

pub mod common;
use common::*;
use mpsph::scene::Scene;

const DAM: &str = include_str!("../cases/dam_break.toml");

/// Parses `DAM` with `from` replaced by `to`; returns the error text.
fn rejected(from: &str, to: &str) -> String {
    assert!(DAM.contains(from), "test setup: {from:?} not in the scene");
    match Scene::parse("dam.toml", &DAM.replacen(from, to, 1)) {
        Ok(_) => panic!("scene with {to:?} accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn shipped_scenes_are_valid() {
    let files = mpsph::scene::shipped_scene_files();
    assert!(files.len() >= 17, "{files:?}");
    for path in files {
        Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn petsc_options_that_are_not_options_are_refused() {
    let e = rejected("[pressure]\n", "[pressure]\npetsc_options = \"pc_type icc\"\n");
    assert!(
        e.contains("dam.toml") && e.contains("pressure.petsc_options") && e.contains("pc_type"),
        "{e}"
    );
    let e = rejected("[pressure]\n", "[pressure]\npetsc_options = \"-pc_type icc 2\"\n");
    assert!(e.contains("pressure.petsc_options") && e.contains("`2`"), "{e}");
}

#[test]
fn unknown_key_is_named() {
    let e = rejected("[fluid]\n", "[fluid]\nviscosty = 1.0\n");
    assert!(e.starts_with("dam.toml"), "{e}");
    assert!(e.contains("viscosty"), "{e}");
}

#[test]
fn wrong_type_is_named() {
    let e = rejected("spacing = 0.00365", "spacing = \"fine\"");
    assert!(e.contains("dam.toml") && e.contains("spacing"), "{e}");
}

#[test]
fn negative_spacing_is_rejected_with_range() {
    let e = rejected("spacing = 0.00365", "spacing = -0.01");
    assert!(e.contains("`spacing`") && e.contains("positive"), "{e}");
}

#[test]
fn re_not_above_l0_is_rejected() {
    let e = rejected("re_laplacian = 3.1", "re_laplacian = 1.0");
    assert!(e.contains("method.re_laplacian") && e.contains("(1, 8]"), "{e}");
}

#[test]
fn a_density_relaxation_time_not_positive_is_rejected_with_range() {
    for bad in ["0.0", "-0.02", "nan"] {
        let e = rejected(
            "density_relaxation_time = 0.02 ",
            &format!("density_relaxation_time = {bad} "),
        );
        assert!(
            e.contains("dam.toml") && e.contains("pressure.density_relaxation_time") && e.contains("(0, 1000000]"),
            "{e}"
        );
    }
}

/// The relaxation is the divergence source's density term: beside another
/// source (which has its own) it is refused, naming the field.
#[test]
fn a_density_relaxation_with_another_source_is_rejected() {
    for other in ["density", "mixed", "hs"] {
        let e = rejected("source = \"divergence\"", &format!("source = \"{other}\""));
        assert!(
            e.contains("dam.toml") && e.contains("pressure.density_relaxation_time") && e.contains(other),
            "{e}"
        );
    }
}

#[test]
fn beta_outside_unit_interval_is_rejected() {
    for bad in ["1.2", "0.0", "1.0"] {
        let e = rejected("beta = 0.97", &format!("beta = {bad}"));
        assert!(
            e.contains("free_surface.beta") && (e.contains("(0, 1)") || e.contains("(0, 1]")),
            "{e}"
        );
    }
}

#[test]
fn column_outside_the_tank_is_rejected() {
    let e = rejected("column_width = 0.146", "column_width = 0.7");
    assert!(e.contains("case.column_width") && e.contains("outside the tank"), "{e}");
}

#[test]
fn unknown_method_names_are_listed() {
    let e = rejected("weight = \"wendland_c2\"", "weight = \"gaussian\"");
    assert!(
        e.contains("method.weight") && e.contains("gaussian") && e.contains("koshizuka"),
        "{e}"
    );
    let e = rejected("source = \"divergence\"", "source = \"pressure\"");
    assert!(
        e.contains("pressure") && e.contains("mixed") && e.contains("kondo-koshizuka"),
        "{e}"
    );
}

#[test]
fn free_surface_table_in_a_closed_case_is_rejected() {
    let tg = include_str!("../cases/taylor_green.toml").to_string() + "\n[free_surface]\nbeta = 0.97\n";
    let e = Scene::parse("tg.toml", &tg).expect_err("accepted").to_string();
    assert!(e.contains("free_surface") && e.contains("no free surface"), "{e}");
}

/// A bad scene stops before anything is written.
#[test]
fn bad_scene_writes_nothing() {
    let dir = scratch("bad_scene");
    let path = dir.join("bad.toml");
    std::fs::write(&path, DAM.replacen("spacing = 0.00365", "spacing = -1", 1)).unwrap();
    let out = dir.join("out");
    let (ok, _o, err) = run(mpsph().arg("run").arg(&path).arg("--out").arg(&out));
    assert!(!ok);
    assert!(err.contains("bad.toml") && err.contains("spacing"), "{err}");
    assert!(!out.exists(), "an output folder was created for a rejected scene");
}

/// Existing output is kept unless --force is given.
#[test]
fn existing_output_needs_force() {
    let dir = scratch("force");
    let out = dir.join("out");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/closed_tank.toml");
    let args = |c: &mut std::process::Command| {
        c.arg("run")
            .arg(&scene)
            .args(["--max-steps", "2", "--quiet", "--out"])
            .arg(&out);
    };
    let mut c = mpsph();
    args(&mut c);
    let (ok, o, e) = run(&mut c);
    assert!(ok, "{o}\n{e}");
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let mut c = mpsph();
    args(&mut c);
    let (ok, _o, e) = run(&mut c);
    assert!(!ok, "a second run overwrote the first without --force");
    assert!(e.contains("--force"), "{e}");
    assert_eq!(
        std::fs::read(out.join("summary.json")).unwrap(),
        before,
        "the first run's summary changed"
    );
    let mut c = mpsph();
    args(&mut c);
    c.arg("--force");
    let (ok, o, e) = run(&mut c);
    assert!(ok, "{o}\n{e}");
}

/// A mistyped spacing (1e-5 m in the dam-break tank: 4e8 particles) is
/// refused from the scene alone, naming the count, the memory it would take
/// and what the machine has, before anything is allocated or written.
#[test]
fn a_scene_too_big_for_the_machine_is_refused_before_it_starts() {
    let dir = scratch("too_big");
    let out = dir.join("run");
    let (ok, _, err) = run(mpsph().args(["run", "--spacing", "0.00001", "--out"]).arg(&out));
    assert!(!ok, "a 4e8-particle run started");
    assert!(err.contains("MB available") && err.contains("--allow-large"), "{err}");
    // The count named: the column's a × 2a of fluid (a = 0.146 m) at 1e-5 m,
    // and the walls, a thin shell at this spacing (under 1 % more).
    let fluid = (0.146f64 / 1e-5).round() * (0.292f64 / 1e-5).round();
    let named: f64 = err
        .split(" particles")
        .next()
        .and_then(|head| head.rsplit(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no particle count named: {err}"));
    assert!(
        named >= fluid && named < 1.01 * fluid,
        "{named} particles named, {fluid} of them fluid: {err}"
    );
    assert!(!out.exists(), "the refused run wrote its output folder");
}

#[test]
fn densities_and_steps_no_machine_can_use_are_rejected_with_range() {
    for bad in ["1e308", "1e-300", "0.0"] {
        let e = rejected("density = 1000.0", &format!("density = {bad}"));
        assert!(e.contains("fluid.density") && e.contains("[1e-6, 1000000]"), "{e}");
    }
    // 0.9 s in steps of 1e-12 s: 9·10¹¹ steps.
    let e = rejected("[time]\n", "[time]\ndt = 1e-12\n");
    assert!(e.contains("time.dt") && e.contains("at most 10⁹ steps"), "{e}");
    // Shown in exponent form, not 300 digits.
    let e = rejected("density = 1000.0", "density = 1e300");
    assert!(e.contains("= 1e300:"), "{e}");
}

#[test]
fn a_scene_that_is_not_a_small_file_is_refused_before_it_is_read() {
    let e = Scene::load(std::path::Path::new("/dev/zero"))
        .expect_err("accepted")
        .to_string();
    assert!(e.contains("/dev/zero") && e.contains("more than 4 MiB"), "{e}");
}
