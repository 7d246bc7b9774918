//! Neighbour search and one MPS Laplacian and gradient on 2D jittered lattices of 1e5 and 1e6 particles,
//! `r_e = 2.1` and `3.1 l0`: a table of ns per particle, on the threads rayon
//! has (`RAYON_NUM_THREADS=1 cargo bench --bench operators` for one core).
//! The last column is the floor the pair loops are measured against: the
//! same Laplacian written by hand as one serial loop over the same pairs,
//! in the list's order (README, "The pair loops against a hand-written loop").

use mpsph::geometry::Dim;
use mpsph::kernels::{weight_by_name, Koshizuka, Weight};
use mpsph::neighbours::CellList;
use mpsph::operators::particle_sets::periodic_unit_lattice;
use mpsph::operators::{gradient, laplacian, MpsOperators};
use mpsph::pair_list::PairList;
use std::sync::Arc;
use std::time::Instant;

/// Best wall time of `reps` runs of `f`, in seconds.
fn best_of(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Koshizuka's Laplacian `Σ_j w(r_ij)(φ_j − φ_i)` (Koshizuka & Oka 1996,
/// eq. 13, without the factor `2d/(λ n0)`) on the unit periodic box, as one
/// plain serial loop: positions, minimum image, `w`, and the two updates.
fn hand_written_laplacian(pairs: &[(u32, u32)], x: &[mpsph::geometry::Vec3], phi: &[f64], re: f64, out: &mut [f64]) {
    out.fill(0.0);
    // The nearest image in the unit box, by comparisons (`f64::round` is a
    // call into libm on the x86-64 baseline, 4 ns a pair here).
    let image = |d: f64| {
        if d > 0.5 {
            d - 1.0
        } else if d < -0.5 {
            d + 1.0
        } else {
            d
        }
    };
    for &(i, j) in pairs {
        let (i, j) = (i as usize, j as usize);
        let (dx, dy) = (image(x[j].x - x[i].x), image(x[j].y - x[i].y));
        let r = (dx * dx + dy * dy).sqrt();
        // w(r) = r_e/r − 1 (Koshizuka & Oka 1996, eq. 4).
        let w = if r < re { re / r - 1.0 } else { 0.0 };
        let t = w * (phi[j] - phi[i]);
        out[i] += t;
        out[j] -= t;
    }
}

fn main() {
    mpsph::threads::init(None, 1).expect("threads");
    println!("threads: {}", rayon::current_num_threads());
    println!("| N | r_e/l0 | pairs/particle | neighbours ns/particle | (of which binning) | MPS Laplacian ns/particle | (dyn Weight) | MPS gradient ns/particle | hand-written Laplacian, serial, ns/particle | (ns/pair) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for n_side in [316usize, 1000] {
        let (domain, x) = periodic_unit_lattice(Dim::Two, n_side, 0.1, 7);
        let n = x.len();
        let l0 = 1.0 / n_side as f64;
        let reps = if n > 200_000 { 5 } else { 20 };
        for ratio in [2.1, 3.1] {
            let re = ratio * l0;
            let mut cells = CellList::new(&domain, re).unwrap();
            let mut pairs = PairList::default();
            let t_nb = best_of(reps, || cells.pair_list(&x, &mut pairs).unwrap());
            let t_bin = best_of(reps, || cells.rebuild(&x).unwrap());
            // Lattice-like constants are enough for timing.
            let ops = MpsOperators::new(Arc::new(Koshizuka), Dim::Two, re, re, 6.54, 6.54, 1.39 * l0 * l0);
            let phi: Vec<f64> = x.iter().map(|p| (p.x * 6.0).sin() * p.y).collect();
            let mut lap = vec![0.0; n];
            let t_lap = best_of(reps, || laplacian(pairs.all(), &phi, &ops, &mut lap));
            let mut grad = vec![Default::default(); n];
            let t_grad = best_of(reps, || gradient(pairs.all(), &phi, &ops, &mut grad));
            // The weight chosen by name at run time: one virtual call per pair.
            let dyn_w: Arc<dyn Weight> = Arc::from(weight_by_name("koshizuka").unwrap());
            let ops_dyn = MpsOperators::new(dyn_w, Dim::Two, re, re, 6.54, 6.54, 1.39 * l0 * l0);
            let t_lap_dyn = best_of(reps, || laplacian(pairs.all(), &phi, &ops_dyn, &mut lap));
            let index: Vec<(u32, u32)> = pairs.all().iter().map(|p| (p.i, p.j)).collect();
            let mut floor = vec![0.0; n];
            let t_floor = best_of(reps, || hand_written_laplacian(&index, &x, &phi, re, &mut floor));
            let per = |t: f64| t * 1e9 / n as f64;
            println!(
                "| {n} | {ratio} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
                pairs.len() as f64 / n as f64,
                per(t_nb),
                per(t_bin),
                per(t_lap),
                per(t_lap_dyn),
                per(t_grad),
                per(t_floor),
                t_floor * 1e9 / index.len() as f64
            );
            std::hint::black_box((&lap, &grad, &floor));
        }
    }
}
