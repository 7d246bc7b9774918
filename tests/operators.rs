//! Operator accuracy on particle sets: MPS ≡ ISPH twin to the twin's tables (docs/MATH.md),
//! second-order convergence on a regular lattice, no convergence on a
//! jittered one (Souto-Iglesias et al. 2013), interpolation eq. 37.

use mpsph::geometry::{Dim, Domain, Vec3};
use mpsph::kernels::{weight_by_name, MpsConstants, Weight, WEIGHT_NAMES};
use mpsph::neighbours::{CellList, Pair};
use mpsph::operators::particle_sets::{periodic_unit_lattice, SplitMix64};
use mpsph::operators::*;
use std::f64::consts::PI;
use std::sync::Arc;

/// The wavenumber of `sine_field`.
const K: f64 = 2.0 * PI;

fn weight(name: &str) -> Arc<dyn Weight> {
    Arc::from(weight_by_name(name).unwrap())
}

fn all_pairs(domain: &Domain, x: &[Vec3], radius: f64) -> Vec<Pair> {
    let mut pairs = Vec::new();
    CellList::new(domain, radius).unwrap().pairs(x, &mut pairs).unwrap();
    pairs
}

fn mps_errors(name: &str, dim: Dim, n: usize, ratio: f64, jitter: f64, norm: Normalisation) -> OperatorErrors {
    let w = weight(name);
    let l0 = 1.0 / n as f64;
    let (domain, x) = periodic_unit_lattice(dim, n, jitter, 1234);
    let ops = MpsOperators::with_normalisation(w, dim, ratio * l0, ratio * l0, l0, norm);
    operator_errors(dim, &x, &all_pairs(&domain, &x, ratio * l0), &ops)
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// Largest relative differences (gradient, divergence, Laplacian) of two
/// operator sets on the particles `x` for a smooth field.
fn operator_gap(dim: Dim, x: &[Vec3], pairs: &[Pair], a: &dyn PairCoefficients, b: &dyn PairCoefficients) -> [f64; 3] {
    let phi: Vec<f64> = x.iter().map(|p| sine_field(dim, p).0).collect();
    let u: Vec<Vec3> = x.iter().map(|p| sine_field(dim, p).1).collect();
    let flat = |v: &[Vec3]| {
        v.iter()
            .flat_map(|g| g.iter().copied().collect::<Vec<_>>())
            .collect::<Vec<_>>()
    };
    let list = mpsph::pair_list::PairList::new(pairs.to_vec());
    let pairs = list.all();
    let (mut ga, mut gb) = (vec![Vec3::zeros(); x.len()], vec![Vec3::zeros(); x.len()]);
    gradient(pairs, &phi, a, &mut ga);
    gradient(pairs, &phi, b, &mut gb);
    let (mut da, mut db) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    divergence(pairs, &u, a, &mut da);
    divergence(pairs, &u, b, &mut db);
    let (mut la, mut lb) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    laplacian(pairs, &phi, a, &mut la);
    laplacian(pairs, &phi, b, &mut lb);
    [max_rel(&flat(&gb), &flat(&ga)), max_rel(&db, &da), max_rel(&lb, &la)]
}

/// The paper's identity by two computations that share no formula: MPS from
/// `w` in closed form, and ISPH from tables of `W_∇`, `W_Δ` built by
/// quadrature of eqs. 24–25, differentiated from the tables and normalised
/// from their own lattice sums. They agree to the tables' accuracy: 3e-9 of
/// each kernel's scale, and the operators' sums on a smooth field cancel by
/// up to a factor 1/(k l0) ≈ 6 more (2e-9 measured, 1e-8 allowed); a
/// deliberately coarse table (step 0.2 in ln q) is measurably off (> 1e-5),
/// so the check can fail.
#[test]
fn mps_equals_isph_twin_on_jittered_lattices() {
    for dim in [Dim::Two, Dim::Three] {
        let n = if dim == Dim::Two { 40 } else { 14 };
        let l0 = 1.0 / n as f64;
        let (domain, x) = periodic_unit_lattice(dim, n, 0.2, 99);
        let (rg, rl) = (2.1, 3.1);
        let pairs = all_pairs(&domain, &x, rl * l0);
        for name in WEIGHT_NAMES {
            let w = weight(name);
            for norm in [Normalisation::Integral, Normalisation::Lattice] {
                let m = MpsOperators::with_normalisation(w.clone(), dim, rg * l0, rl * l0, l0, norm);
                let twin = |step| SphOperators::twin(&*w, dim, (rg * l0, rl * l0), l0, norm, step);
                let [eg, ed, el] = operator_gap(dim, &x, &pairs, &m, &twin(mpsph::kernels::table::DEFAULT_STEP));
                println!("{name} {dim:?} {norm:?}: gradient {eg:.1e}, divergence {ed:.1e}, Laplacian {el:.1e}");
                assert!(
                    eg < 1e-8 && ed < 1e-8 && el < 1e-8,
                    "{name} {dim:?} {norm:?}: gradient {eg:e}, divergence {ed:e}, Laplacian {el:e}"
                );
                let coarse = operator_gap(dim, &x, &pairs, &m, &twin(0.2));
                assert!(
                    coarse.iter().all(|&e| e > 1e-5),
                    "{name} {dim:?} {norm:?}: a coarse table agrees too well: {coarse:?}"
                );
            }
        }
    }
}

/// The reverse direction (paper eqs. 28–29), again by two computations that
/// share no formula: MPS with the weights `w^∇ = −(q/d) W̃'`, `w^Δ = −(d/q) W̃'`
/// of a kernel known only by a table of its values (derivatives from the
/// table), against ISPH with the kernel in closed form; integral constants.
/// Same tolerances as the twin above.
#[test]
fn mps_with_a_tabulated_kernels_weights_equals_isph_with_the_kernel() {
    use mpsph::kernels::{kernel_by_name, table, FromKernel, Kernel, KernelWeight, TableKernel, KERNEL_NAMES};
    for dim in [Dim::Two, Dim::Three] {
        let n = if dim == Dim::Two { 40 } else { 14 };
        let l0 = 1.0 / n as f64;
        let (domain, x) = periodic_unit_lattice(dim, n, 0.2, 7);
        let h = 3.1 * l0;
        let pairs = all_pairs(&domain, &x, h);
        for name in KERNEL_NAMES {
            let k: Arc<dyn Kernel> = Arc::from(kernel_by_name(name, dim).unwrap());
            let isph = SphOperators::new(k.clone(), k.clone(), h, h, Volumes::Uniform(l0.powi(dim.d() as i32)));
            let mps = |step: f64| {
                let t = Arc::new(TableKernel::from_values(
                    name,
                    dim,
                    &|q| k.value(q),
                    k.breakpoints(),
                    step,
                ));
                let w = |kind| -> Arc<dyn Weight> { Arc::new(KernelWeight::new(t.clone(), kind)) };
                MpsOperators::with_weights(
                    w(FromKernel::Grad),
                    w(FromKernel::Lap),
                    dim,
                    (h, h),
                    l0,
                    Normalisation::Integral,
                )
            };
            let [eg, ed, el] = operator_gap(dim, &x, &pairs, &isph, &mps(table::DEFAULT_STEP));
            println!("{name} {dim:?}: gradient {eg:.1e}, divergence {ed:.1e}, Laplacian {el:.1e}");
            assert!(
                eg < 1e-8 && ed < 1e-8 && el < 1e-8,
                "{name} {dim:?}: gradient {eg:e}, divergence {ed:e}, Laplacian {el:e}"
            );
            let coarse = operator_gap(dim, &x, &pairs, &isph, &mps(0.2));
            assert!(
                coarse.iter().all(|&e| e > 1e-5),
                "{name} {dim:?}: a coarse table agrees too well: {coarse:?}"
            );
        }
    }
}

/// Observed order between spacings `l0` and `l0/2` (or `r_e` and `r_e/2`).
fn order(e_coarse: f64, e_fine: f64) -> f64 {
    observed_order(e_coarse, e_fine, 2.0, 1.0)
}

#[test]
fn regular_lattice_converges_at_second_order_with_lattice_constants() {
    // On a lattice Σ x xᵀ w/r² = (n0_lat/d) I and Σ x xᵀ w = (λ n0_lat/d) I exactly, so the
    // lattice-normalised operators are consistent; the leading error is the O(r_e²) Taylor term.
    for name in ["koshizuka", "cubic", "quadratic"] {
        for ratio in [2.1, 3.1, 4.1] {
            let (c, f) = (
                mps_errors(name, Dim::Two, 32, ratio, 0.0, Normalisation::Lattice),
                mps_errors(name, Dim::Two, 64, ratio, 0.0, Normalisation::Lattice),
            );
            let (og, ol, od) = (order(c.grad, f.grad), order(c.lap, f.lap), order(c.div, f.div));
            assert!(
                og > 1.8 && ol > 1.8 && od > 1.8,
                "{name} r_e = {ratio} l0: orders {og} {ol} {od}"
            );
        }
    }
}

#[test]
fn integral_constants_leave_a_constant_error_on_a_lattice() {
    // With integral constants the operators are the lattice ones times c = n0_lat/n0_int
    // (gradient) or λn0_lat/(λn0_int) (Laplacian), so |e_int − |c − 1|| ≤ c e_lat: no convergence.
    for name in ["koshizuka", "cubic"] {
        for ratio in [2.1, 3.1] {
            let l0 = 1.0 / 64.0;
            let w = weight(name);
            let re = ratio * l0;
            let c = mps_constants(&*w, Dim::Two, re, re, l0, Normalisation::Lattice);
            let int = MpsConstants::integral(&*w, Dim::Two, re, l0);
            let (cg, cl) = (c.n0_grad / int.n0, c.n0_lap * c.lambda / (int.n0 * int.lambda));
            let lat = mps_errors(name, Dim::Two, 64, ratio, 0.0, Normalisation::Lattice);
            let int = mps_errors(name, Dim::Two, 64, ratio, 0.0, Normalisation::Integral);
            assert!(
                (int.grad - (cg - 1.0).abs()).abs() <= cg * lat.grad * (1.0 + 1e-9),
                "{name} {ratio}"
            );
            assert!(
                (int.lap - (cl - 1.0).abs()).abs() <= cl * lat.lap * (1.0 + 1e-9),
                "{name} {ratio}"
            );
            if name == "koshizuka" {
                // A floor the error cannot go below at any l0: docs/MATH.md gives n0 6.54 (lattice)
                // against 13.85 (integral) at 2.1 l0, and λ n0 9.08 against 10.18.
                assert!((cg - 1.0).abs() - cg * lat.grad > 0.2, "{name} {ratio}: {cg}");
                assert!((cl - 1.0).abs() - cl * lat.lap > 0.02, "{name} {ratio}: {cl}");
            }
        }
    }
}

#[test]
fn jittered_lattice_does_not_converge() {
    // Souto-Iglesias et al. (2013): at fixed r_e/l0 and jitter, Σ_b x_b w_ab ≠ 0 and
    // Σ x xᵀ w ≠ (λ n0/d) I leave O(l0⁻¹) and O(1) errors in ∇², O(1) in ∇: the
    // Laplacian's observed order is −1 (the README's figure), the gradient's 0.
    // Over 32 → 64 → 128 (one jitter amplitude, fresh jitter per set): the
    // Laplacian's within ±0.2 of −1 (the O(1) term and the jitter's sampling
    // move it), the gradient's within ±0.35 of 0; the regular lattice gives +2.
    for name in ["koshizuka", "quadratic"] {
        for ratio in [2.1, 3.1, 4.1] {
            let e: Vec<_> = [32, 64, 128]
                .iter()
                .map(|&n| mps_errors(name, Dim::Two, n, ratio, 0.2, Normalisation::Lattice))
                .collect();
            let ol = order(e[0].lap, e[2].lap) / 2.0;
            let og = order(e[0].grad, e[2].grad) / 2.0;
            assert!(
                (ol + 1.0).abs() < 0.2,
                "{name} {ratio}: Laplacian order {ol}, expected −1"
            );
            assert!(og.abs() < 0.35, "{name} {ratio}: gradient order {og}, expected 0");
        }
    }
}

#[test]
fn interpolation_converges_at_second_order_and_refuses_a_singular_weight() {
    // ⟨f⟩ − f = f (Ŵ_Σ(k) − 1) for a Fourier mode, with 1 − Ŵ_Σ = |k|² r_e² A_2/(2d A_0) + O(r_e⁴).
    let w = weight("quadratic");
    let dim = Dim::Two;
    let mut rng = SplitMix64::new(5);
    let points: Vec<Vec3> = (0..2000)
        .map(|_| Vec3::new(rng.uniform(), rng.uniform(), 0.0))
        .collect();
    let mut errs = Vec::new();
    for re in [0.1, 0.05, 0.025] {
        let n = (4.0 / re) as usize;
        let l0 = 1.0 / n as f64;
        let (domain, x) = periodic_unit_lattice(dim, n, 0.0, 0);
        let f: Vec<f64> = x.iter().map(|p| sine_field(dim, p).0).collect();
        let mut cells = CellList::new(&domain, re).unwrap();
        cells.rebuild(&x).unwrap();
        let interp = Interpolator::from_weight(&*w, dim, re).unwrap();
        let mut out = vec![0.0; points.len()];
        interp.interpolate(&cells, |_| l0 * l0, &f, &points, &mut out).unwrap();
        let (mut e, mut s) = (0.0, 0.0);
        for (o, p) in out.iter().zip(&points) {
            let fe = sine_field(dim, p).0;
            e += (o - fe).powi(2);
            s += fe * fe;
        }
        errs.push(((e / s).sqrt(), re));
    }
    for k in 1..errs.len() {
        assert!(order(errs[k - 1].0, errs[k].0) > 1.8, "{errs:?}");
    }
    let (e, re) = errs[2];
    let predicted = 2.0 * K * K * re * re * w.a2(dim) / (2.0 * dim.df() * w.a0(dim));
    assert!((e / predicted - 1.0).abs() < 0.05, "{e} against {predicted}");
    assert_eq!(
        Interpolator::from_weight(&*weight("koshizuka"), dim, 0.1).err(),
        Some(OperatorError::SingularWeight { name: "koshizuka" })
    );
}
