//! The PPE's rows merged by the last matrix's recorded order give the matrix
//! a fresh sort gives (issue 10): the same solution, to the bit, over 40
//! steps of the dam break (free surface: rows come and go), Taylor–Green
//! (periodic: neighbours change, rows stay) and the hydrostatic tank (at
//! rest: nearly every row keeps its order). PETSc allows one session per process,
//! so this binary has a single test.

use mpsph::particles::Particles;
use mpsph::petsc::Session;
use mpsph::scene::{self, Scene};
use mpsph::solver::Projection;
use std::path::Path;

fn scene(file: &str, spacing: f64) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases").join(file);
    let mut s = Scene::load(&path).expect("scene");
    s.spacing = spacing;
    s.validate(&path.display().to_string()).expect("valid scene");
    s
}

fn bits(p: &Particles) -> Vec<u64> {
    let x = p.x.iter().flat_map(|x| x.iter().copied().collect::<Vec<_>>());
    let u = p.u.iter().flat_map(|u| u.iter().copied().collect::<Vec<_>>());
    x.chain(u).chain(p.p.iter().copied()).map(f64::to_bits).collect()
}

/// Each step's state (bits) and, per step, the rows merged by the recorded order.
fn run(session: &Session, s: &Scene, reuse: bool, steps: usize) -> (Vec<Vec<u64>>, Vec<(usize, usize)>) {
    let setup = scene::build(s);
    let mut state = setup.particles.clone();
    let mut p = Projection::new(session, s, &setup).expect("solver");
    p.ppe.reuse_row_order = reuse;
    let (mut states, mut rows) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let dt = p.time_step(&state);
        let r = p.step(&mut state, dt).expect("step");
        rows.push((r.ppe.rows_in_recorded_order, r.ppe.unknowns));
        states.push(bits(&state));
    }
    (states, rows)
}

#[test]
fn rows_merged_by_the_recorded_order_give_the_freshly_sorted_matrix() {
    let session = Session::init(&[]).expect("PETSc");
    for (file, spacing) in [
        ("dam_break.toml", 0.0073),
        ("taylor_green.toml", 0.02),
        ("hydrostatic.toml", 0.005),
    ] {
        let s = scene(file, spacing);
        let steps = 40;
        let (fresh, none) = run(&session, &s, false, steps);
        assert!(none.iter().all(|r| r.0 == 0), "{file}: rows reused with the order off");
        let (kept, rows) = run(&session, &s, true, steps);
        for (k, (a, b)) in fresh.iter().zip(&kept).enumerate() {
            assert!(
                a == b,
                "{file}: step {}: the state differs with the recorded order",
                k + 1
            );
        }
        // The first matrix has no record; after it both paths must have run.
        assert_eq!(rows[0].0, 0, "{file}: rows reused at the first step");
        let reused: usize = rows.iter().map(|r| r.0).sum();
        let total: usize = rows.iter().map(|r| r.1).sum();
        assert!(reused > 0, "{file}: no row was merged by the recorded order");
        match file {
            // At rest a row is sorted again only where a particle sits within
            // round-off of a cell face (its pairs may come in another order).
            "hydrostatic.toml" => assert!(10 * reused >= 9 * (total - rows[0].1), "{file}: {rows:?}"),
            // A flow: neighbours change, so some rows must be sorted again.
            _ => assert!(reused + rows[0].1 < total, "{file}: every row reused: {rows:?}"),
        }
    }
}
