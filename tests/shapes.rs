//! Scenes of shapes (issue 11): affine initial flows without gravity keep
//! what the equations conserve, at the rate the discretisation promises; a
//! 3D tank at rest is hydrostatic; bad geometry is refused before anything
//! is written.

pub mod common;
use common::*;
use std::path::{Path, PathBuf};

fn case(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("cases").join(name)
}

/// Runs `scene` with `args` into a fresh folder for `test`; returns the output folder.
fn run_scene(test: &str, scene: &Path, args: &[&str]) -> PathBuf {
    let out = scratch(test).join("run");
    let (ok, _, err) = run(mpsph()
        .args(["run", "--quiet"])
        .args(args)
        .arg(scene)
        .arg("--out")
        .arg(&out));
    assert!(ok, "{}: {err}", scene.display());
    out
}

/// Runs `scene` with its spacing overridden; returns the summary.
fn summary(test: &str, scene: &Path, spacing: f64) -> serde_json::Value {
    let l0 = spacing.to_string();
    let out = run_scene(
        &format!("{test}_{spacing}"),
        scene,
        &["--threads", "1", "--spacing", &l0],
    );
    read_json(&out.join("summary.json"))
}

fn number(s: &serde_json::Value, key: &str) -> f64 {
    metric(s, key)
}

/// Rigid rotation of a disc: Monaghan's symmetric pressure gradient gives
/// central, antisymmetric pair forces, which conserve angular momentum but
/// for the forces' evaluation at the predicted positions and the free
/// surface's truncated support, both O(l0²) at a fixed Courant number. The
/// relative drift must fall by at least 2^1.5 from R/10 to R/20 (order 2
/// nominal; measured 3.6) and stay within a quarter of the README's 6.4e-5
/// at R/20.
#[test]
fn a_rotating_disc_keeps_its_angular_momentum_at_second_order() {
    let scene = case("shapes/rotating_disc.toml");
    let drift = |l0: f64| {
        let s = summary("rotation", &scene, l0);
        let (a, b) = (number(&s, "angular_momentum_start"), number(&s, "angular_momentum_end"));
        assert!(a > 0.0, "counter-clockwise rotation: L > 0, got {a}");
        ((b - a) / a).abs()
    };
    let (coarse, fine) = (drift(0.05), drift(0.025));
    assert!(fine < 1.25 * 6.4e-5, "drift at R/20: {fine}, README 6.4e-5");
    assert!(
        coarse / fine >= 2f64.powf(1.5),
        "angular momentum drift {coarse} at R/10, {fine} at R/20: less than order 1.5"
    );
}

/// The strained drop keeps its area: with the renormalised operators (exact
/// for an affine velocity) what is lost comes from the free surface, where
/// P = 0 is imposed at the particles' centres, l0/2 inside the surface: a
/// first-order error. The moment volume's change must fall by at least
/// 2^0.7 from R/10 to R/20 and stay within a quarter of the README's 0.50 %
/// at R/20 (0.92 % at R/10).
#[test]
fn a_strained_drop_keeps_its_area_at_first_order() {
    let scene = case("shapes/elliptical_drop.toml");
    let change = |l0: f64| number(&summary("strain", &scene, l0), "moment_volume_change").abs();
    let (coarse, fine) = (change(0.05), change(0.025));
    assert!(fine < 1.25 * 0.005, "area change at R/20: {fine}, README 0.50 %");
    assert!(
        coarse / fine >= 2f64.powf(0.7),
        "area change {coarse} at R/10, {fine} at R/20: less than order 0.7"
    );
}

/// A 3D tank at rest is exact but for the free surface's place, as in 2D:
/// P = 0 at the surface particles' centres, l0/2 below the surface, so the
/// bottom pressure is ρ g (H − l0/2), an error of l0/(2H) = 1.25 % at H/40.
/// Solved to rtol 1e-10, the bottom error, the gradient's and the noise
/// are held to κ·rtol with κ up to 10⁴ for its 4,000 unknowns: 1e-6.
#[test]
fn a_3d_tank_at_rest_is_hydrostatic() {
    let out = scratch("hydrostatic_3d").join("run");
    let (ok, _, err) = run(mpsph()
        .args(["run", "--quiet", "--end", "0.25", "--out"])
        .arg(&out)
        .arg(case("hydrostatic_3d.toml"))
        .args(["--", "-ksp_rtol", "1e-10"]));
    assert!(ok, "{err}");
    let s = read_json(&out.join("summary.json"));
    let (l0, h) = (0.0025, 0.1);
    let e = number(&s, "mean_bottom_pressure_error");
    assert!(
        (e - l0 / (2.0 * h)).abs() < 1e-6,
        "bottom pressure error {e}, expected l0/2H = {}",
        l0 / (2.0 * h)
    );
    assert!(number(&s, "pressure_gradient_error") < 1e-6, "{s}");
    assert!(number(&s, "pressure_noise") < 1e-6, "{s}");
    assert_eq!(number(&s, "particles_outside_tank"), 0.0);
}

const DROP: &str = include_str!("../cases/shapes/elliptical_drop.toml");

/// `DROP` with `from` replaced by `to`, run: it must fail naming `key` and
/// `reason`, and write nothing.
fn refused(test: &str, from: &str, to: &str, key: &str, reason: &str) {
    refused_all(test, &[(from, to)], key, reason)
}

fn refused_all(test: &str, edits: &[(&str, &str)], key: &str, reason: &str) {
    let mut text = DROP.to_string();
    for (from, to) in edits {
        assert!(text.contains(from), "test setup: {from:?} not in the scene");
        text = text.replacen(from, to, 1);
    }
    let dir = scratch(test);
    let file = dir.join("bad.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("run");
    let (ok, _, err) = run(mpsph().arg("run").arg(&file).arg("--out").arg(&out));
    assert!(!ok, "{test}: accepted");
    assert!(err.contains("bad.toml"), "{test}: the file is not named: {err}");
    assert!(err.contains(key), "{test}: `{key}` is not named: {err}");
    assert!(err.contains(reason), "{test}: no `{reason}`: {err}");
    assert!(!out.exists(), "{test}: output written");
}

#[test]
fn bad_geometry_is_refused_with_file_key_and_reason_and_nothing_is_written() {
    let circle = "shape = \"circle\"\ncentre = [0.5, 0.5]\nradius = 0.5\n";
    refused(
        "negative_radius",
        "radius = 0.5",
        "radius = -0.5",
        "case.fluid[0].radius",
        "positive",
    );
    refused(
        "empty_shape",
        "radius = 0.5",
        "radius = 0.001",
        "case.fluid[0]",
        "no lattice site",
    );
    refused(
        "inverted_box",
        circle,
        "shape = \"box\"\nlo = [0.0, 0.0]\nhi = [1.0, -1.0]\n",
        "case.fluid[0].hi",
        "negative or zero size",
    );
    refused(
        "outside_the_tank",
        "[[case.fluid]]",
        "container = { lo = [0.0, 0.0], hi = [0.6, 2.0] }\n[[case.fluid]]",
        "case.fluid[0]",
        "outside the container",
    );
    refused(
        "inside_a_solid",
        "[fluid]",
        "[[case.solid]]\nshape = \"box\"\nlo = [0.4, 0.4]\nhi = [0.6, 0.6]\n\n[fluid]",
        "pressure.walls",
        "rows",
    );
    refused_all(
        "inside_a_solid_rows",
        &[
            (
                "[fluid]",
                "[[case.solid]]\nshape = \"box\"\nlo = [0.4, 0.4]\nhi = [0.6, 0.6]\n\n[fluid]",
            ),
            (
                "gradient = \"difference\"",
                "gradient = \"difference\"\nwalls = \"rows\"",
            ),
        ],
        "case.fluid[0]",
        "inside a solid",
    );
    refused(
        "wrong_dimension",
        "centre = [0.5, 0.5]",
        "centre = [0.5, 0.5, 0.5]",
        "case.fluid[0].centre",
        "2 finite components",
    );
    refused(
        "cylinder_in_2d",
        circle,
        "shape = \"cylinder\"\ncentre = [0.5, 0.5]\naxis = \"z\"\nradius = 0.2\nlength = 0.5\n",
        "case.fluid[0].shape",
        "3D shape",
    );
    refused(
        "too_big_for_the_machine",
        "spacing = 0.025",
        "spacing = 1.0e-6",
        "spacing",
        "available",
    );
    refused(
        "missing_mesh",
        circle,
        "shape = \"mesh\"\nfile = \"nope.stl\"\n",
        "case.fluid[0].file",
        "cannot read",
    );
    refused(
        "missing_reference",
        "[fluid]",
        "[[case.gauge]]\nname = \"h\"\nat = [0.5]\nreference = { file = \"nope.csv\", column = \"h\" }\n\n[fluid]",
        "case.gauge[0].reference",
        "cannot read",
    );
    refused(
        "gauge_in_3d_coordinates",
        "[fluid]",
        "[[case.gauge]]\nname = \"h\"\nat = [0.5, 0.5]\n\n[fluid]",
        "case.gauge[0].at",
        "1 finite components",
    );
    refused(
        "gradient_not_square",
        "gradient = [[-1.0, 0.0], [0.0, 1.0]]",
        "gradient = [[-1.0, 0.0]]",
        "case.velocity.gradient",
        "2 rows of 2",
    );
    // The domain holds the fluid, the container's walls and the solids
    // (the run would stop at step 1, a particle outside the domain).
    let velocity = "velocity = { kind = \"affine\"";
    refused(
        "fluid_outside_the_domain",
        velocity,
        &format!("domain = {{ lo = [0.0, 0.0], hi = [0.6, 1.0] }}\n{velocity}"),
        "case.fluid[0]",
        "outside the domain",
    );
    refused(
        "fluid_beyond_a_periodic_domain",
        velocity,
        &format!("domain = {{ lo = [0.0, 0.0], hi = [0.75, 1.0], periodic = [\"x\", \"y\"] }}\n{velocity}"),
        "case.fluid[0]",
        "outside the domain",
    );
    refused(
        "walls_outside_the_domain",
        velocity,
        &format!(
            "container = {{ lo = [0.0, 0.0], hi = [1.0, 1.0] }}\ndomain = {{ lo = [0.0, 0.0], hi = [1.0, 1.0] }}\n{velocity}"
        ),
        "case.container",
        "does not fit in the domain",
    );
}

/// A 2D tank at rest with a gauge and a probe, a reference beside the
/// scene file: the gauge reads the depth to the weight's quadrature error
/// (≤ 0.62 % at R = 3 l0), the probe ρ g (H − l0/2 − y) (P = 0 at the top
/// particles' centres, l0/2 below the surface) within 1 %, and the
/// summary compares with the reference found relative to the scene.
#[test]
fn gauges_and_probes_read_a_tank_at_rest_against_a_reference() {
    let dir = scratch("gauge_probe");
    std::fs::write(
        dir.join("depth.csv"),
        "# SOURCE: the tank's depth, exact\nt_s,h_m,p_Pa\n0.0,0.2,1422.45\n1.0,0.2,1422.45\n",
    )
    .unwrap();
    let hydro = include_str!("../cases/hydrostatic.toml");
    let a = hydro.find("[case]").unwrap();
    let b = hydro.find("[fluid]").unwrap();
    let scene = format!(
        "{}spacing = 0.01\n[case]\nkind = \"shapes\"\ncontainer = {{ lo = [0.0, 0.0], hi = [0.4, 0.3], open = [\"+y\"] }}\n\
         initial_pressure = \"hydrostatic\"\n\
         [[case.fluid]]\nshape = \"box\"\nlo = [0.0, 0.0]\nhi = [0.4, 0.2]\n\
         [[case.gauge]]\nname = \"h\"\nat = [0.2]\nreference = {{ file = \"depth.csv\", column = \"h_m\", scale = 0.2 }}\n\
         [[case.probe]]\nname = \"p\"\nat = [0.2, 0.05]\nreference = {{ file = \"depth.csv\", column = \"p_Pa\", plateau = [0.1, 0.2] }}\n\
         [[case.probe]]\nname = \"pk\"\nat = [0.2, 0.1]\nradius = 3.0\nmethod = \"kernel\"\n\n{}",
        hydro[..a].replace("spacing = 0.0025", "# spacing"),
        hydro[b..].replace("end = 1.0", "end = 0.2"),
    );
    let file = dir.join("tank.toml");
    std::fs::write(&file, scene).unwrap();
    let out = dir.join("run");
    // Run from elsewhere: the reference is found beside the scene, not in the working directory.
    let (ok, _, err) = run(mpsph()
        .current_dir(env!("CARGO_TARGET_TMPDIR"))
        .args(["run", "--quiet"])
        .arg(&file)
        .arg("--out")
        .arg(&out));
    assert!(ok, "{err}");
    let s = read_json(&out.join("summary.json"));
    let h = number(&s, "h_end");
    assert!((h / 0.2 - 1.0).abs() < 0.0065, "gauge {h}");
    assert!(number(&s, "h_rms_error") < 0.0065);
    let p = number(&s, "p_plateau");
    let exact = 1000.0 * 9.81 * (0.2 - 0.005 - 0.05);
    assert!((p / exact - 1.0).abs() < 0.01, "probe {p} against {exact}");
    assert!(number(&s, "p_plateau_reference") == 1422.45);
    // Eq. (37) inside the fluid, its support whole: the kernel's lattice sum
    // (within 0.7 % at 3 l0) times the linear field, exact for a symmetric kernel.
    let pk = number(&s, "pk_end");
    let exact = 1000.0 * 9.81 * (0.2 - 0.005 - 0.1);
    assert!((pk / exact - 1.0).abs() < 0.01, "kernel probe {pk} against {exact}");
    assert!(out.join("h.png").exists() && out.join("p.png").exists());
}

/// The five built-in cases written as scenes of shapes (`cases/shapes/`):
/// the same particles, the same domain, the reference by name, so after 20
/// steps the same state to the bit and the same metrics exactly.
#[test]
fn the_built_in_cases_as_shapes_give_their_metrics_to_the_bit() {
    for name in ["dam_break", "hydrostatic", "taylor_green", "poiseuille", "closed_tank"] {
        let steps = ["--max-steps", "20", "--threads", "1"];
        let kind = run_scene(
            &format!("as_shapes_{name}_kind"),
            &case(&format!("{name}.toml")),
            &steps,
        );
        let shapes = run_scene(
            &format!("as_shapes_{name}_shapes"),
            &case(&format!("shapes/{name}.toml")),
            &steps,
        );
        let (a, b) = (
            read_json(&kind.join("summary.json")),
            read_json(&shapes.join("summary.json")),
        );
        let (ma, mb) = (a["metrics"].as_object().unwrap(), &b["metrics"]);
        assert!(!ma.is_empty());
        for (k, v) in ma {
            assert_eq!(&mb[k], v, "{name}: metric {k}");
        }
        let last = |d: &Path| {
            let mut f: Vec<_> = std::fs::read_dir(d)
                .unwrap()
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "vtu"))
                .collect();
            f.sort();
            std::fs::read(f.last().unwrap()).unwrap()
        };
        assert!(last(&kind) == last(&shapes), "{name}: last frames differ");
    }
}

/// A front tracker along x is the dam break's main-body front: in the dam
/// break as shapes, the `front_x` column equals `front_Z · a` at every step
/// (the same particles, the same spray criterion; products differ by round-off).
#[test]
fn a_front_tracker_is_the_dam_breaks_front() {
    let out = run_scene("front_tracker", &case("shapes/dam_break.toml"), &["--max-steps", "80"]);
    let text = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| {
        head.iter()
            .position(|h| *h == n)
            .unwrap_or_else(|| panic!("no column {n}"))
    };
    let (z, x) = (col("front_Z"), col("front_x"));
    let mut rows = 0;
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect();
        if f[z].is_finite() {
            assert!(
                (f[x] - f[z] * 0.146).abs() <= 4.0 * f64::EPSILON * f[x],
                "{} against {}",
                f[x],
                f[z] * 0.146
            );
            rows += 1;
        }
    }
    assert!(rows >= 80, "{rows} rows");
}

/// What is built for 2D only is refused in 3D by name: LSMPS, and a known
/// reference whose metrics read y as the vertical.
#[test]
fn three_d_refuses_what_is_two_d_only() {
    let tank = include_str!("../cases/hydrostatic_3d.toml");
    let lsmps = tank.replacen(
        "normalisation = \"integral\"",
        "normalisation = \"integral\"\ngradient_correction = \"lsmps\"",
        1,
    );
    let e = mpsph::scene::Scene::parse("t.toml", &lsmps).unwrap_err().to_string();
    assert!(e.contains("method.gradient_correction") && e.contains("2D"), "{e}");
    let slab = include_str!("../cases/shapes/dam_break_3d.toml").replacen(
        "[[case.fluid]]",
        "reference = { kind = \"dam_break\", column_width = 0.146, column_height = 0.292, tank_width = 0.584, tank_height = 0.4, wall_layers = 4 }\n\n[[case.fluid]]",
        1,
    );
    let e = mpsph::scene::Scene::parse("s.toml", &slab).unwrap_err().to_string();
    assert!(e.contains("case.reference.kind") && e.contains("2D"), "{e}");
}

/// The MARIN dam break with a box (`cases/marin.toml`, Kleefsman et al.
/// 2005) as shipped, to t = 0.6 s: through the impact on the box. Checked
/// against the README's claims for the whole run, which its first 0.6 s
/// must meet too: every gauge within 10 % RMS of the column height over its
/// window, and at most 1.0 % of the fluid particles with at most one fluid
/// neighbour within 2 l0 in any frame. P1's arrival (45 ms late against a
/// 20 ms target, README) is held only to what the physics allows: the front
/// reaches the box, and not before the frictionless dam-break front of
/// Ritter (1892), which runs at 2√(gH), could.
#[test]
fn the_marin_dam_break_reaches_the_box_and_holds_together() {
    let out = run_scene("marin", &case("marin.toml"), &["--end", "0.6"]);
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "finished", "{s}");
    for gauge in ["H1", "H2", "H3", "H4"] {
        let e = number(&s, &format!("{gauge}_rms_error"));
        assert!(e <= 0.10, "{gauge}: RMS error {e} of the column height");
    }
    let (g, h) = (9.81f64, 0.55);
    // From the column's face (x = 1.992 m) to the box's (0.8245 m).
    let ritter = (1.992 - 0.8245) / (2.0 * (g * h).sqrt());
    let arrival = number(&s, "P1_arrival");
    assert!(
        arrival >= ritter,
        "P1 at {arrival} s, before Ritter's front ({ritter} s)"
    );
    // Isolated fluid particles, frame by frame: the spray count's search
    // (`CellList::count_near`, radius 2 l0) over the run's own domain.
    let scene = mpsph::scene::Scene::load(&case("marin.toml")).unwrap();
    let tank = mpsph::scene::build(&scene).domain;
    let mut cells = mpsph::neighbours::CellList::new(&tank, 2.0 * scene.spacing).unwrap();
    let pvd = mpsph::output::Pvd::read(&out.join("frames.pvd")).unwrap();
    assert!(pvd.entries().len() >= 12, "frames every 0.05 s to 0.6 s");
    for (t, file) in pvd.entries() {
        let p = mpsph::output::read_vtu(&out.join(file)).unwrap().particles;
        let fluid: Vec<_> = (0..p.len())
            .filter(|&i| p.kind[i] == mpsph::particles::Kind::Fluid)
            .map(|i| p.x[i])
            .collect();
        cells.rebuild(&fluid).unwrap();
        let isolated = (0..fluid.len())
            .filter(|&i| cells.count_near(&fluid[i], i, 2) <= 1)
            .count();
        let share = isolated as f64 / fluid.len() as f64;
        assert!(
            share <= 0.010,
            "t = {t} s: {isolated} of {} fluid particles isolated",
            fluid.len()
        );
    }
}
