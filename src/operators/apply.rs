//! Explicit application of pair-coefficient operators. Each function loops
//! over the pairs once and scatters to both particles, the strips of the
//! pair list in parallel ([`PairList::for_each_pair`]: the same bits whatever
//! the thread count); `out` is overwritten.

use super::pair_coefficients::{Factors, PairCoefficients};
use crate::geometry::Vec3;
use crate::neighbours::Pair;
use crate::pair_list::{adding, par_for_each, PairView, Radial};

/// Adds `k(r_ij) s_j t_ij` to `out[i]` and `k(r_ij) s_i t_ji` to `out[j]` for every
/// pair, where `k` is `g` or `l` and the pair term is symmetric (`t_ji = t_ij`, as
/// `(φ_j − φ_i)(x_j − x_i)`) or antisymmetric (`t_ji = −t_ij`, as `φ_j − φ_i`).
#[inline]
fn scatter<C, T, const SYMMETRIC: bool>(
    list: PairView<'_>,
    c: &C,
    which: Radial,
    term: impl Fn(&Pair) -> T + Sync,
    out: &mut [T],
) where
    C: PairCoefficients + ?Sized,
    T: Copy + Default + Send + Sync + std::ops::AddAssign + std::ops::SubAssign + std::ops::Mul<f64, Output = T>,
{
    par_for_each(out, |_, o| *o = T::default());
    let s = Factors::of(c);
    list.for_each_weighted_pair((c, which), out, adding(), |p, k, oi, oj| {
        add_pair_term::<C, T, SYMMETRIC>(p, term(p) * k, &s, oi, oj);
    });
}

/// `t s_j` added to `out_i`, and `t s_i` to `out_j` (`−t s_i` for an
/// antisymmetric term): a pair's share of every operator here.
#[inline]
fn add_pair_term<C, T, const SYMMETRIC: bool>(p: &Pair, t: T, s: &Factors<'_, C>, oi: &mut T, oj: &mut T)
where
    C: PairCoefficients + ?Sized,
    T: Copy + std::ops::AddAssign + std::ops::SubAssign + std::ops::Mul<f64, Output = T>,
{
    *oi += t * s.get(p.j as usize);
    if SYMMETRIC {
        *oj += t * s.get(p.i as usize);
    } else {
        *oj -= t * s.get(p.i as usize);
    }
}

/// `⟨∇φ⟩_i = Σ_j G_ij (φ_j − φ_i)(x_j − x_i)` (Koshizuka & Oka 1996; docs/MATH.md).
pub fn gradient<C: PairCoefficients + ?Sized>(list: PairView<'_>, phi: &[f64], c: &C, out: &mut [Vec3]) {
    sum_gradient_terms(list, c, out, |p, g, s, oi, oj| add_gradient_terms(p, g, phi, s, oi, oj));
}

/// `out` zeroed, then `terms(pair, g(r), factors, out_i, out_j)` for every
/// pair where `g ≠ 0`: the loop of the first-order operators whose pair
/// terms also serve a loop that sums them beside something else.
fn sum_gradient_terms<C, T>(
    list: PairView<'_>,
    c: &C,
    out: &mut [T],
    terms: impl Fn(&Pair, f64, &Factors<'_, C>, &mut T, &mut T) + Sync,
) where
    C: PairCoefficients + ?Sized,
    T: Copy + Default + Send + Sync + std::ops::AddAssign,
{
    par_for_each(out, |_, o| *o = T::default());
    let s = Factors::of(c);
    list.for_each_weighted_pair((c, Radial::Grad), out, adding(), |p, g, oi, oj| terms(p, g, &s, oi, oj));
}

/// Pair `p`'s terms of [`gradient`] at `g = g(r)`, added to `i`'s sum and
/// `j`'s: for a loop that sums the gradient beside something else, with the
/// same bits.
#[inline]
pub fn add_gradient_terms<C: PairCoefficients + ?Sized>(
    p: &Pair,
    g: f64,
    phi: &[f64],
    s: &Factors<'_, C>,
    oi: &mut Vec3,
    oj: &mut Vec3,
) {
    let (i, j) = (p.i as usize, p.j as usize);
    add_pair_term::<C, Vec3, true>(p, p.dx * (phi[j] - phi[i]) * g, s, oi, oj);
}

/// `⟨∇·u⟩_i = Σ_j G_ij (u_j − u_i)·(x_j − x_i)`.
pub fn divergence<C: PairCoefficients + ?Sized>(list: PairView<'_>, u: &[Vec3], c: &C, out: &mut [f64]) {
    sum_gradient_terms(list, c, out, |p, g, s, oi, oj| add_divergence_terms(p, g, u, s, oi, oj));
}

/// Pair `p`'s terms of [`divergence`] at `g = g(r)`, added to `i`'s sum and
/// `j`'s: for a loop that sums the divergence beside something else (the
/// PPE's fill), with the same bits.
#[inline]
pub fn add_divergence_terms<C: PairCoefficients + ?Sized>(
    p: &Pair,
    g: f64,
    u: &[Vec3],
    s: &Factors<'_, C>,
    oi: &mut f64,
    oj: &mut f64,
) {
    let (i, j) = (p.i as usize, p.j as usize);
    add_pair_term::<C, f64, true>(p, (u[j] - u[i]).dot(&p.dx) * g, s, oi, oj);
}

/// `⟨∇²φ⟩_i = Σ_j L_ij (φ_j − φ_i)` (MPS: Koshizuka & Oka 1996; ISPH: Brookshaw 1985).
pub fn laplacian<C: PairCoefficients + ?Sized>(list: PairView<'_>, phi: &[f64], c: &C, out: &mut [f64]) {
    let term = |p: &Pair| phi[p.j as usize] - phi[p.i as usize];
    scatter::<C, f64, false>(list, c, Radial::Lap, term, out);
}

/// The Laplacian of every velocity component in one pass: component `k`
/// has the bits of [`laplacian`] of `u[·][k]`.
pub fn vector_laplacian<C: PairCoefficients + ?Sized>(list: PairView<'_>, u: &[Vec3], c: &C, out: &mut [Vec3]) {
    let term = |p: &Pair| u[p.j as usize] - u[p.i as usize];
    scatter::<C, Vec3, false>(list, c, Radial::Lap, term, out);
}

/// `(δr_i · ∇) u` at each particle in one pass over the pairs: `out[i][k] =
/// δr_i · ⟨∇u_k⟩_i` with the plain gradient, each pair's term contracted
/// with `δr_i` (and `δr_j`) as it comes, so that no gradient tensor is kept
/// (72 bytes a particle, and as much again in a spill); components `≥ dim`
/// are zero.
pub fn directional_derivative<C: PairCoefficients + ?Sized>(
    list: PairView<'_>,
    u: &[Vec3],
    dr: &[Vec3],
    dim: usize,
    c: &C,
    out: &mut [Vec3],
) {
    par_for_each(out, |_, o| *o = Vec3::zeros());
    let s = Factors::of(c);
    list.for_each_weighted_pair((c, Radial::Grad), out, adding(), |p, g, oi, oj| {
        let (i, j) = (p.i as usize, p.j as usize);
        let du = u[j] - u[i];
        // G_ij (x_j − x_i)(u_j − u_i)ᵀ is the same for i and j (both differences flip).
        *oi += (g * s.get(j) * p.dx.dot(&dr[i])) * du;
        *oj += (g * s.get(i) * p.dx.dot(&dr[j])) * du;
    });
    if dim < 3 {
        par_for_each(out, |_, o| {
            for k in dim..3 {
                o[k] = 0.0;
            }
        });
    }
}

/// Koshizuka & Oka's (1996) gradient with `φ_j − φ̂_i`, where `φ̂_i` is the
/// minimum of `φ` over `i` and its neighbours within the gradient radius:
/// every pair then pushes apart (repulsive pressure), the price being a
/// first-order error. It is the plain gradient plus `(φ_i − φ̂_i) Σ_j G_ij (x_j − x_i)`
/// ([`add_pmin_term`]). `phi_min` is scratch of the particle count.
pub fn gradient_pmin<C: PairCoefficients + ?Sized>(
    list: PairView<'_>,
    phi: &[f64],
    c: &C,
    phi_min: &mut [f64],
    out: &mut [Vec3],
) {
    gradient(list, phi, c, out);
    local_minimum(list, phi, c.grad_radius(), phi_min);
    add_pmin_term(list, phi, c, phi_min, out);
}

/// `φ̂_i`: the minimum of `φ` over `i` and its neighbours within `radius`.
pub fn local_minimum(list: PairView<'_>, phi: &[f64], radius: f64, phi_min: &mut [f64]) {
    phi_min.copy_from_slice(phi);
    list.for_each_pair(
        phi_min,
        f64::INFINITY,
        |o, s| *o = o.min(s),
        |p, mi, mj| {
            if p.r() < radius {
                *mi = mi.min(phi[p.j as usize]);
                *mj = mj.min(phi[p.i as usize]);
            }
        },
    );
}

/// Adds `(φ_i − φ̂_i) Σ_j G_ij (x_j − x_i)` to `out`: Koshizuka's repulsive
/// part of the `P_min` gradient, `φ̂` from [`local_minimum`].
pub fn add_pmin_term<C: PairCoefficients + ?Sized>(
    list: PairView<'_>,
    phi: &[f64],
    c: &C,
    phi_min: &[f64],
    out: &mut [Vec3],
) {
    let s = Factors::of(c);
    list.for_each_weighted_pair((c, Radial::Grad), out, adding(), |p, g, oi, oj| {
        let (i, j) = (p.i as usize, p.j as usize);
        *oi += (g * s.get(j) * (phi[i] - phi_min[i])) * p.dx;
        *oj -= (g * s.get(i) * (phi[j] - phi_min[j])) * p.dx;
    });
}

/// CMPS, Khayyer & Gotoh (2008): `⟨∇φ⟩_i = Σ_j G_ij [(φ_i − φ̂_i) + (φ_j − φ̂_j)](x_j − x_i)`,
/// `φ̂` from [`local_minimum`]. The pair term is symmetric in `i, j`, so the
/// pair forces are equal and opposite (momentum conserved), and it is never
/// negative: every pair repels.
pub fn cmps_gradient<C: PairCoefficients + ?Sized>(
    list: PairView<'_>,
    phi: &[f64],
    c: &C,
    phi_min: &[f64],
    out: &mut [Vec3],
) {
    // The scalar is the same seen from j, the separation reversed: antisymmetric.
    let term = |p: &Pair| {
        let (i, j) = (p.i as usize, p.j as usize);
        p.dx * ((phi[i] - phi_min[i]) + (phi[j] - phi_min[j]))
    };
    scatter::<C, Vec3, false>(list, c, Radial::Grad, term, out);
}

/// Monaghan's (1992) symmetric gradient
/// `⟨∇φ⟩_i = ρ_i Σ_j m_j (φ_i/ρ_i² + φ_j/ρ_j²) ∇_i W_ij`, for SPH coefficients,
/// whose `g(r) = −W̃'(q)/(h^(d+1) r)` makes `∇_i W_ij = g(r)(x_j − x_i)`.
/// It is exact for no field but conserves momentum pairwise.
pub fn symmetric_gradient<C: PairCoefficients + ?Sized>(
    list: PairView<'_>,
    phi: &[f64],
    mass: &[f64],
    rho: &[f64],
    c: &C,
    out: &mut [Vec3],
) {
    par_for_each(out, |_, o| *o = Vec3::zeros());
    list.for_each_weighted_pair((c, Radial::Grad), out, adding(), |p, g, oi, oj| {
        let (i, j) = (p.i as usize, p.j as usize);
        let s = g * (phi[i] / (rho[i] * rho[i]) + phi[j] / (rho[j] * rho[j])) * p.dx;
        *oi += (rho[i] * mass[j]) * s;
        *oj -= (rho[j] * mass[i]) * s;
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Dim, Domain};
    use crate::kernels::Koshizuka;
    use crate::neighbours::CellList;
    use crate::operators::{laplacian_entries, MpsOperators, Normalisation};
    use crate::pair_list::PairList;
    use std::sync::Arc;

    /// A 2D square lattice of spacing `l0` in a non-periodic box, lattice MPS constants
    /// from the centre particle, and the pairs at `re`.
    fn lattice(n: usize, ratio: f64) -> (Vec<Vec3>, PairList, MpsOperators<Koshizuka>, usize) {
        let l0 = 0.1;
        let x: Vec<Vec3> = (0..n * n)
            .map(|k| Vec3::new((k % n) as f64 * l0, (k / n) as f64 * l0, 0.0))
            .collect();
        let hi = Vec3::new(n as f64 * l0, n as f64 * l0, 0.0);
        let domain = Domain::new(Dim::Two, Vec3::zeros(), hi, [false; 3]);
        let re = ratio * l0;
        let mut pairs = Vec::new();
        CellList::new(&domain, re).unwrap().pairs(&x, &mut pairs).unwrap();
        let centre = n / 2 * (n + 1);
        let ops = MpsOperators::with_normalisation(Arc::new(Koshizuka), Dim::Two, re, re, l0, Normalisation::Lattice);
        (x, PairList::new(pairs), ops, centre)
    }

    #[test]
    fn lattice_mps_is_exact_for_linear_gradient_and_quadratic_laplacian() {
        // Lattice symmetry: Σ x xᵀ w/r² = (n0/d) I and Σ x xᵀ w = (λ n0/d) I around the centre.
        let (x, pairs, ops, c) = lattice(11, 3.1);
        let a = Vec3::new(0.7, -1.3, 0.0);
        let phi: Vec<f64> = x.iter().map(|p| a.dot(p) + 2.0).collect();
        let mut g = vec![Vec3::zeros(); x.len()];
        gradient(pairs.all(), &phi, &ops, &mut g);
        assert!((g[c] - a).norm() < 1e-12 * a.norm(), "{:?}", g[c]);
        let u: Vec<Vec3> = x.iter().map(|p| Vec3::new(3.0 * p.x, -0.5 * p.y + p.x, 0.0)).collect();
        let mut dv = vec![0.0; x.len()];
        divergence(pairs.all(), &u, &ops, &mut dv);
        assert!((dv[c] - 2.5).abs() < 1e-12 * 2.5);
        let psi: Vec<f64> = x.iter().map(|p| p.norm_squared() + p.x).collect();
        let mut l = vec![0.0; x.len()];
        laplacian(pairs.all(), &psi, &ops, &mut l);
        assert!((l[c] - 4.0).abs() < 1e-12 * 4.0, "{}", l[c]);
    }

    /// `(δr_i · ∇) u` in one pass is `δr_i · ⟨∇u_k⟩_i` of the plain gradient,
    /// contracted per pair instead of after the sum: the same to the
    /// round-off of a sum of k terms, k ε Σ|terms| (a smooth field on a
    /// lattice with particle-dependent shifts).
    #[test]
    fn the_directional_derivative_is_the_shift_dotted_with_the_gradient() {
        let (x, pairs, ops, _) = lattice(9, 2.1);
        let u: Vec<Vec3> = x
            .iter()
            .map(|p| Vec3::new((2.0 * p.x).sin() + p.y, p.x * p.y - 0.3 * p.y, 0.0))
            .collect();
        let dr: Vec<Vec3> = (0..x.len())
            .map(|i| {
                Vec3::new(
                    0.01 * ((i * 7 % 5) as f64 - 2.0),
                    0.013 * ((i * 3 % 4) as f64 - 1.5),
                    0.0,
                )
            })
            .collect();
        let mut got = vec![Vec3::zeros(); x.len()];
        directional_derivative(pairs.all(), &u, &dr, 2, &ops, &mut got);
        let mut grad = [vec![Vec3::zeros(); x.len()], vec![Vec3::zeros(); x.len()]];
        for (k, g) in grad.iter_mut().enumerate() {
            let uk: Vec<f64> = u.iter().map(|v| v[k]).collect();
            gradient(pairs.all(), &uk, &ops, g);
        }
        // Σ_j |G_ij (u_j − u_i)_k| |x_j − x_i| |δr_i| bounds every term's size.
        let mut size = vec![0.0f64; x.len()];
        let mut terms = vec![0.0f64; x.len()];
        for p in pairs.all() {
            let (i, j) = (p.i as usize, p.j as usize);
            let g = ops.grad_radial(p.r()).abs();
            let du = (u[j] - u[i]).abs().max();
            size[i] += g * du * p.r() * dr[i].norm() * ops.factor(j);
            size[j] += g * du * p.r() * dr[j].norm() * ops.factor(i);
            terms[i] += 1.0;
            terms[j] += 1.0;
        }
        for i in 0..x.len() {
            for k in 0..2 {
                let want = grad[k][i].dot(&dr[i]);
                let bound = 4.0 * terms[i] * f64::EPSILON * size[i];
                assert!(
                    (got[i][k] - want).abs() <= bound,
                    "{i} {k}: {} vs {want} (bound {bound:e})",
                    got[i][k]
                );
            }
            assert_eq!(got[i].z, 0.0);
        }
    }

    #[test]
    fn laplacian_entries_reproduce_the_laplacian() {
        let (x, pairs, ops, _) = lattice(9, 2.1);
        let phi: Vec<f64> = x.iter().map(|p| (p.x * 3.0).sin() + p.y * p.y).collect();
        let mut want = vec![0.0; x.len()];
        laplacian(pairs.all(), &phi, &ops, &mut want);
        // Row i of the matrix: L_ij off the diagonal, −Σ_j L_ij on it.
        let mut got = vec![0.0; x.len()];
        for (p, lij, lji) in laplacian_entries(&pairs.all().iter().collect::<Vec<_>>(), &ops) {
            let (i, j) = (p.i as usize, p.j as usize);
            got[i] += lij * phi[j] - lij * phi[i];
            got[j] += lji * phi[i] - lji * phi[j];
        }
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(got.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-12 * scale));
    }

    #[test]
    fn pmin_gradient_is_shift_invariant_and_never_attractive() {
        let (x, pairs, ops, c) = lattice(9, 2.1);
        let phi: Vec<f64> = x.iter().map(|p| (p.x * 2.0).cos() * 5.0 + p.y).collect();
        let mut scratch = vec![0.0; x.len()];
        let mut g = vec![Vec3::zeros(); x.len()];
        gradient_pmin(pairs.all(), &phi, &ops, &mut scratch, &mut g);
        let shifted: Vec<f64> = phi.iter().map(|v| v + 100.0).collect();
        let mut h = vec![Vec3::zeros(); x.len()];
        gradient_pmin(pairs.all(), &shifted, &ops, &mut scratch, &mut h);
        assert!(g
            .iter()
            .zip(&h)
            .all(|(a, b)| (a - b).norm() <= 1e-9 * a.norm().max(1.0)));
        // A linear field at the lattice centre: the P_min gradient is the plain one plus
        // (φ_i − φ̂_i)(d/n0) Σ_j w x_j/r², and that sum vanishes by symmetry.
        let a = Vec3::new(1.0, 0.5, 0.0);
        let lin: Vec<f64> = x.iter().map(|p| a.dot(p)).collect();
        gradient_pmin(pairs.all(), &lin, &ops, &mut scratch, &mut g);
        assert!((g[c] - a).norm() < 1e-12, "{:?}", g[c]);
        // φ_j − φ̂_i ≥ 0 on every pair: each term pushes i away from j.
        for p in pairs.all() {
            let (i, j) = (p.i as usize, p.j as usize);
            assert!(lin[j] >= scratch[i] && lin[i] >= scratch[j]);
        }
    }

    #[test]
    fn higher_order_laplacian_is_exact_for_quadratics_on_the_lattice() {
        // Khayyer & Gotoh's (2010) weight 3 r_e/r³ (2D, Koshizuka's w), lattice-normalised.
        let (x, pairs, _, c) = lattice(13, 3.1);
        let ops =
            MpsOperators::with_normalisation(Arc::new(Koshizuka), Dim::Two, 0.31, 0.31, 0.1, Normalisation::Lattice)
                .with_higher_order_laplacian(0.1);
        let psi: Vec<f64> = x.iter().map(|p| p.norm_squared() + 3.0 * p.x - p.y).collect();
        let mut l = vec![0.0; x.len()];
        laplacian(pairs.all(), &psi, &ops, &mut l);
        assert!((l[c] - 4.0).abs() < 1e-12 * 4.0, "{}", l[c]);
        // Its pair weight is 3 r_e/r³ up to the constant: the ratio at two radii is (r2/r1)³.
        let (a, b) = (ops.lap_radial(0.1), ops.lap_radial(0.2));
        assert!((a / b - 8.0).abs() < 1e-9, "{}", a / b);
    }

    #[test]
    fn cmps_gradient_conserves_momentum_and_repels() {
        let (x, pairs, ops, _) = lattice(9, 2.1);
        let phi: Vec<f64> = x.iter().map(|p| (p.x * 2.0).cos() * 5.0 + p.y).collect();
        let mut pmin = vec![0.0; x.len()];
        local_minimum(pairs.all(), &phi, ops.grad_radius(), &mut pmin);
        let mut g = vec![Vec3::zeros(); x.len()];
        cmps_gradient(pairs.all(), &phi, &ops, &pmin, &mut g);
        // Equal and opposite pair forces: they sum to zero.
        let total: Vec3 = g.iter().sum();
        let scale: f64 = g.iter().map(|v| v.norm()).sum();
        assert!(total.norm() < 1e-13 * scale, "{total:?}");
        // Each pair term is (φ_i − φ̂_i) + (φ_j − φ̂_j) ≥ 0.
        assert!(pairs
            .all()
            .iter()
            .all(|p| phi[p.i as usize] >= pmin[p.i as usize] && phi[p.j as usize] >= pmin[p.j as usize]));
    }

    #[test]
    fn symmetric_gradient_conserves_momentum_and_is_exact_for_constants_on_lattice() {
        let (x, pairs, ops, c) = lattice(9, 3.1);
        let mass: Vec<f64> = (0..x.len()).map(|k| 1.0 + 0.1 * (k % 3) as f64).collect();
        let rho: Vec<f64> = (0..x.len()).map(|k| 1.0 + 0.05 * (k % 5) as f64).collect();
        let phi: Vec<f64> = x.iter().map(|p| p.x * p.x - p.y).collect();
        let mut g = vec![Vec3::zeros(); x.len()];
        symmetric_gradient(pairs.all(), &phi, &mass, &rho, &ops, &mut g);
        // Σ_i (m_i/ρ_i) ⟨∇φ⟩_i = 0: pairwise antisymmetric forces.
        let total: Vec3 = (0..x.len()).map(|i| mass[i] / rho[i] * g[i]).sum();
        let scale: f64 = (0..x.len()).map(|i| mass[i] / rho[i] * g[i].norm()).sum();
        assert!(total.norm() < 1e-13 * scale);
        // Uniform m, ρ, φ = 1 at an interior lattice particle: Σ ∇W = 0 by symmetry.
        let ones = vec![1.0; x.len()];
        symmetric_gradient(pairs.all(), &ones, &ones, &ones, &ops, &mut g);
        assert!(g[c].norm() < 1e-12);
    }
}
