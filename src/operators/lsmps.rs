//! Second-order least-squares gradient and divergence (LSMPS, Tamai &
//! Koshizuka 2014), in 2D, from the pair coefficients of any method.
//!
//! At each particle the Taylor polynomial of degree 2 is fitted to the
//! differences `φ_j − φ_i` with weights `ω_ij = G_ij r_ij²` (the method's own
//! weight: `(d/n0) w` in MPS): `M_i a = Σ_j ω_ij (φ_j − φ_i) p_ij`, with
//! `p = (x, y, x², xy, y²)/r_e^k` scaled by the support. The first two entries of
//! `a` are the gradient, exact for every quadratic field on any particle set
//! where `M_i` is invertible. Renormalisation (`correction`) is exact only
//! for linear fields, so on the strained sets a Lagrangian flow makes its
//! divergence error is O(strain × l0 × |∇²u|), which can rival the signal
//! the pressure equation needs.

use super::pair_coefficients::PairCoefficients;
use crate::geometry::Vec3;
use crate::pair_list::PairView;
use nalgebra::{SMatrix, SVector};

type V5 = SVector<f64, 5>;
/// The rows of `M_i⁻¹` that give the gradient and the Laplacian:
/// `(∂_x φ, ∂_y φ, ∇²φ)_i = R_i Σ_j ω_ij (φ_j − φ_i) p_ij`.
pub type GradientRows = SMatrix<f64, 3, 5>;

#[inline]
fn basis(dx: &Vec3, inv_re: f64) -> V5 {
    let (x, y) = (dx.x * inv_re, dx.y * inv_re);
    V5::new(x, y, x * x, x * y, y * y)
}

/// `R_i` for every particle (with the `1/r_e` of the scaled basis folded in).
/// Where `M_i` is singular or ill-conditioned (reciprocal condition below
/// 1e-8, e.g. at a free surface), `R_i` is `None` and the caller keeps a
/// first-order operator.
pub fn lsmps_rows<C: PairCoefficients + ?Sized>(pairs: PairView<'_>, c: &C, out: &mut [Option<GradientRows>]) {
    let re = c.grad_radius();
    let inv_re = 1.0 / re;
    let mut m = vec![SMatrix::<f64, 5, 5>::zeros(); out.len()];
    for p in pairs.iter() {
        let g = c.grad_radial(p.r());
        if g == 0.0 {
            continue;
        }
        let w2 = g * p.r() * p.r();
        let (i, j) = (p.i as usize, p.j as usize);
        let b = basis(&p.dx, inv_re);
        let bm = basis(&(-p.dx), inv_re);
        m[i] += (w2 * c.factor(j)) * b * b.transpose();
        m[j] += (w2 * c.factor(i)) * bm * bm.transpose();
    }
    for (o, mi) in out.iter_mut().zip(&m) {
        *o = mi
            .try_inverse()
            .filter(|inv| 1.0 / (mi.norm() * inv.norm()) > 1e-8)
            .map(|inv| {
                // φ ≈ a0 x̂ + a1 ŷ + a2 x̂² + a3 x̂ŷ + a4 ŷ², x̂ = x/r_e:
                // ∂_x φ = a0/r_e, ∂_y φ = a1/r_e, ∇²φ = 2 (a2 + a4)/r_e².
                let mut r = GradientRows::zeros();
                r.set_row(0, &(inv.row(0) * inv_re));
                r.set_row(1, &(inv.row(1) * inv_re));
                r.set_row(2, &((inv.row(2) + inv.row(4)) * (2.0 * inv_re * inv_re)));
                r
            });
    }
}

/// `∇φ` with LSMPS where `rows[i]` exists; `fallback[i]` (a first-order
/// gradient already computed) elsewhere.
pub fn lsmps_gradient<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    phi: &[f64],
    c: &C,
    rows: &[Option<GradientRows>],
    acc: &mut [V5],
    out: &mut [Vec3],
) {
    accumulate(pairs, |k| phi[k], c, acc);
    for ((o, r), a) in out.iter_mut().zip(rows).zip(acc.iter()) {
        if let Some(r) = r {
            let g = r * a;
            *o = Vec3::new(g[0], g[1], 0.0);
        }
    }
}

/// `∇²φ` with LSMPS where `rows[i]` exists (else `out[i]` is kept).
pub fn lsmps_laplacian<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    phi: &[f64],
    c: &C,
    rows: &[Option<GradientRows>],
    acc: &mut [V5],
    out: &mut [f64],
) {
    accumulate(pairs, |k| phi[k], c, acc);
    for ((o, r), a) in out.iter_mut().zip(rows).zip(acc.iter()) {
        if let Some(r) = r {
            *o = (r * a)[2];
        }
    }
}

/// `Σ_j ω_ij (φ_j − φ_i) p_ij` for every particle, `φ` read through `phi(k)`.
fn accumulate<C: PairCoefficients + ?Sized>(pairs: PairView<'_>, phi: impl Fn(usize) -> f64, c: &C, acc: &mut [V5]) {
    let inv_re = 1.0 / c.grad_radius();
    acc.fill(V5::zeros());
    for p in pairs.iter() {
        let g = c.grad_radial(p.r());
        if g == 0.0 {
            continue;
        }
        let w2 = g * p.r() * p.r();
        let (i, j) = (p.i as usize, p.j as usize);
        let d = phi(j) - phi(i);
        acc[i] += (w2 * c.factor(j) * d) * basis(&p.dx, inv_re);
        acc[j] -= (w2 * c.factor(i) * d) * basis(&(-p.dx), inv_re);
    }
}

/// `∇·u = ∂u/∂x + ∂v/∂y` with LSMPS where `rows[i]` exists (else `out[i]` is kept).
pub fn lsmps_divergence<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    u: &[Vec3],
    c: &C,
    rows: &[Option<GradientRows>],
    acc: &mut [(V5, V5)],
    out: &mut [f64],
) {
    let (mut ax, mut ay) = (vec![V5::zeros(); acc.len()], vec![V5::zeros(); acc.len()]);
    accumulate(pairs, |m| u[m].x, c, &mut ax);
    accumulate(pairs, |m| u[m].y, c, &mut ay);
    for ((t, x), y) in acc.iter_mut().zip(ax).zip(ay) {
        *t = (x, y);
    }
    for ((o, r), a) in out.iter_mut().zip(rows).zip(acc.iter()) {
        if let Some(r) = r {
            *o = (r * a.0)[0] + (r * a.1)[1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::particle_sets::jittered_mps_fixture;

    /// Exact (to round-off) for quadratic fields on a jittered set, where
    /// the renormalised first-order operators are not.
    #[test]
    fn quadratic_fields_are_exact_on_a_jittered_set() {
        let (x, pairs, ops, l0) = jittered_mps_fixture(32, 0.3, 11, 3.1);
        let phi: Vec<f64> = x
            .iter()
            .map(|p| 1.0 + 0.5 * p.x - p.y + 2.0 * p.x * p.x - 3.0 * p.x * p.y + p.y * p.y)
            .collect();
        let grad = |p: &Vec3| Vec3::new(0.5 + 4.0 * p.x - 3.0 * p.y, -1.0 - 3.0 * p.x + 2.0 * p.y, 0.0);
        let u: Vec<Vec3> = x
            .iter()
            .map(|p| Vec3::new(p.x * p.x + p.y, p.x * p.y - p.y * p.y, 0.0))
            .collect();
        let div = |p: &Vec3| 2.0 * p.x + p.x - 2.0 * p.y;
        let mut rows = vec![None; x.len()];
        let list = crate::pair_list::PairList::new(pairs);
        let pairs = list.all();
        lsmps_rows(pairs, &ops, &mut rows);
        let mut acc = vec![V5::zeros(); x.len()];
        let mut g = vec![Vec3::zeros(); x.len()];
        lsmps_gradient(pairs, &phi, &ops, &rows, &mut acc, &mut g);
        let mut lap = vec![0.0; x.len()];
        lsmps_laplacian(pairs, &phi, &ops, &rows, &mut acc, &mut lap);
        let mut acc2 = vec![(V5::zeros(), V5::zeros()); x.len()];
        let mut d = vec![0.0; x.len()];
        lsmps_divergence(pairs, &u, &ops, &rows, &mut acc2, &mut d);
        let interior = |p: &Vec3| (0..2).all(|k| p[k] > 4.0 * l0 && p[k] < 1.0 - 4.0 * l0);
        let (mut eg, mut ed, mut el, mut k) = (0.0f64, 0.0f64, 0.0f64, 0);
        for i in (0..x.len()).filter(|&i| interior(&x[i])) {
            assert!(rows[i].is_some(), "interior particle {i} without a fit");
            eg = eg.max((g[i] - grad(&x[i])).norm());
            ed = ed.max((d[i] - div(&x[i])).abs());
            el = el.max((lap[i] - 6.0).abs()); // ∇²(2x² − 3xy + y²) = 6
            k += 1;
        }
        assert!(k > 100);
        assert!(eg < 1e-9, "LSMPS gradient error {eg}");
        assert!(ed < 1e-9, "LSMPS divergence error {ed}");
        assert!(el < 1e-7, "LSMPS Laplacian error {el}");
    }
}
