//! First-order consistent gradient and divergence: the renormalisation of
//! Randles & Libersky (1996) and Bonet & Lok (1999), applied to the pair
//! coefficients of any method.
//!
//! With `M_i = Σ_j G_ij (x_j − x_i)(x_j − x_i)ᵀ`, the plain gradient of a
//! linear field is `M_i ∇φ` (exact only where `M_i = I`, e.g. an interior
//! particle of the initial lattice); `∇φ ≈ M_i⁻¹ Σ_j G_ij (φ_j − φ_i)(x_j − x_i)`
//! is exact for every linear field on any particle set. Without it the MPS
//! and SPH first-order operators are inconsistent on disordered particles
//! (Souto-Iglesias et al. 2013), which a Lagrangian flow produces every step.

use super::pair_coefficients::{Factors, PairCoefficients};
use crate::geometry::{Dim, Vec3};
use crate::pair_list::{adding, par_for_each, PairView, Radial};
use nalgebra::{Matrix2, Matrix3};

/// `M_i⁻¹` for every particle; the identity where `M_i` is near singular
/// (a particle with too few neighbours in some direction, e.g. at a free
/// surface, keeps the plain operator). In 2D the z row and column are the identity.
pub fn correction_matrices<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    c: &C,
    dim: Dim,
    out: &mut [Matrix3<f64>],
) {
    moment_matrices(pairs, c, dim, out);
    invert_moments(out, dim);
}

/// `m += a x yᵀ` on the leading `D × D` block: in 2D the rest of `x yᵀ` is
/// zero (z = 0), so the block alone gives the same matrix for fewer operations.
#[inline]
fn add_outer<const D: usize>(m: &mut Matrix3<f64>, a: f64, x: &Vec3, y: &Vec3) {
    for col in 0..D {
        let ay = a * y[col];
        for row in 0..D {
            m[(row, col)] += ay * x[row];
        }
    }
}

/// `M_i = Σ_j G_ij (x_j − x_i)(x_j − x_i)ᵀ` (not inverted), overwriting `out`.
pub fn moment_matrices<C: PairCoefficients + ?Sized>(pairs: PairView<'_>, c: &C, dim: Dim, out: &mut [Matrix3<f64>]) {
    moments::<C, fn(usize) -> bool>(pairs, c, dim, None, out);
}

/// `M_i` as [`moment_matrices`] at the particles `i` where `at(i)`, with the
/// same bits, and zero elsewhere: only the pairs of those particles are
/// visited (a free surface's few particles, not every pair).
pub fn moment_matrices_at<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    c: &C,
    dim: Dim,
    at: impl Fn(usize) -> bool + Sync,
    out: &mut [Matrix3<f64>],
) {
    moments(pairs, c, dim, Some(&at), out);
}

fn moments<C: PairCoefficients + ?Sized, A: Fn(usize) -> bool + Sync>(
    pairs: PairView<'_>,
    c: &C,
    dim: Dim,
    at: Option<&A>,
    out: &mut [Matrix3<f64>],
) {
    fn sum<const D: usize, C: PairCoefficients + ?Sized, A: Fn(usize) -> bool + Sync>(
        pairs: PairView<'_>,
        c: &C,
        at: Option<&A>,
        out: &mut [Matrix3<f64>],
    ) {
        let s = Factors::of(c);
        let pair = (c, Radial::Grad);
        match at {
            None => pairs.for_each_weighted_pair(pair, out, adding(), |p, g, mi, mj| {
                add_outer::<D>(mi, g * s.get(p.j as usize), &p.dx, &p.dx);
                add_outer::<D>(mj, g * s.get(p.i as usize), &p.dx, &p.dx);
            }),
            Some(at) => {
                let keep = |i: u32, j: u32| at(i as usize) || at(j as usize);
                pairs.for_each_weighted_pair_where(pair, keep, out, adding(), |p, g, mi, mj| {
                    if at(p.i as usize) {
                        add_outer::<D>(mi, g * s.get(p.j as usize), &p.dx, &p.dx);
                    }
                    if at(p.j as usize) {
                        add_outer::<D>(mj, g * s.get(p.i as usize), &p.dx, &p.dx);
                    }
                });
            }
        }
    }
    par_for_each(out, |_, m| *m = Matrix3::zeros());
    match dim {
        Dim::Two => sum::<2, C, A>(pairs, c, at, out),
        Dim::Three => sum::<3, C, A>(pairs, c, at, out),
    }
}

/// Replaces each `M_i` by `M_i⁻¹` (the identity where it is near singular).
pub fn invert_moments(m: &mut [Matrix3<f64>], dim: Dim) {
    par_for_each(m, |_, m| *m = invert(m, dim));
}

/// The inverse of `m` (its leading `d × d` block), or the identity when
/// `m` is far from the identity's conditioning (determinant below 1e-3 of
/// the lattice value, which is 1).
fn invert(m: &Matrix3<f64>, dim: Dim) -> Matrix3<f64> {
    match dim {
        Dim::Two => {
            let b = Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
            match b.try_inverse().filter(|_| b.determinant() > 1e-3) {
                Some(i) => Matrix3::new(i[(0, 0)], i[(0, 1)], 0.0, i[(1, 0)], i[(1, 1)], 0.0, 0.0, 0.0, 1.0),
                None => Matrix3::identity(),
            }
        }
        Dim::Three => m
            .try_inverse()
            .filter(|_| m.determinant() > 1e-3)
            .unwrap_or_else(Matrix3::identity),
    }
}

/// `M⁻¹` with the eigenvalues of `M` (symmetric, its leading `d × d` block)
/// raised to at least `floor`: the correction amplifies by at most `1/floor`,
/// whatever the neighbourhood (a particle with two neighbours in a line has a
/// singular `M`). In 2D the z row and column are the identity.
pub fn bounded_inverse(m: &Matrix3<f64>, dim: Dim, floor: f64) -> Matrix3<f64> {
    let d = dim.d();
    let b = 0.5 * (m + m.transpose());
    let (lambda, v) = symmetric_eigen(&b, d);
    let mut inv = Matrix3::zeros();
    for (k, l) in lambda.iter().enumerate().take(d) {
        let e = v.column(k);
        inv += (1.0 / l.max(floor)) * e * e.transpose();
    }
    if d == 2 {
        inv[(2, 2)] = 1.0;
    }
    inv
}

/// Eigenvalues and orthonormal eigenvectors (columns) of the leading `d × d`
/// block of the symmetric `a`, by cyclic Jacobi rotations: accurate to
/// round-off however close the eigenvalues (nalgebra 0.33's `SymmetricEigen`
/// returned wrong eigenvectors for a moment matrix with two eigenvalues
/// 2e-8 apart, which made a free-surface particle's correction depend on
/// the last bits of its neighbours' positions).
fn symmetric_eigen(a: &Matrix3<f64>, d: usize) -> ([f64; 3], Matrix3<f64>) {
    let mut a = *a;
    let mut v = Matrix3::identity();
    let scale = (0..d)
        .map(|k| a[(k, k)].abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    for _ in 0..50 {
        let off: f64 = (0..d)
            .flat_map(|p| (p + 1..d).map(move |q| (p, q)))
            .map(|(p, q)| a[(p, q)].powi(2))
            .sum();
        if off.sqrt() <= 1e-15 * scale {
            break;
        }
        for p in 0..d {
            for q in p + 1..d {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // A ← Jᵀ A J, V ← V J, J the rotation in the (p, q) plane.
                for k in 0..d {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..d {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..3 {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    ([a[(0, 0)], a[(1, 1)], a[(2, 2)]], v)
}

/// `⟨∇φ⟩_i = M_i⁻¹ Σ_j G_ij (φ_j − φ_i)(x_j − x_i)`.
pub fn corrected_gradient<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    phi: &[f64],
    c: &C,
    corr: &[Matrix3<f64>],
    out: &mut [Vec3],
) {
    super::gradient(pairs, phi, c, out);
    for (g, m) in out.iter_mut().zip(corr) {
        *g = m * *g;
    }
}

/// `⟨∇·u⟩_i = tr(M_i⁻¹ Σ_j G_ij (x_j − x_i)(u_j − u_i)ᵀ)`.
pub fn corrected_divergence<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    u: &[Vec3],
    (c, dim): (&C, Dim),
    corr: &[Matrix3<f64>],
    tensor: &mut [Matrix3<f64>],
    out: &mut [f64],
) {
    fn sum<const D: usize, C: PairCoefficients + ?Sized>(
        pairs: PairView<'_>,
        u: &[Vec3],
        c: &C,
        t: &mut [Matrix3<f64>],
    ) {
        let s = Factors::of(c);
        pairs.for_each_weighted_pair((c, Radial::Grad), t, adding(), |p, g, ti, tj| {
            let (i, j) = (p.i as usize, p.j as usize);
            let du = u[j] - u[i];
            add_outer::<D>(ti, g * s.get(j), &p.dx, &du);
            add_outer::<D>(tj, g * s.get(i), &p.dx, &du);
        });
    }
    par_for_each(tensor, |_, m| *m = Matrix3::zeros());
    match dim {
        Dim::Two => sum::<2, C>(pairs, u, c, tensor),
        Dim::Three => sum::<3, C>(pairs, u, c, tensor),
    }
    let tensor = &*tensor;
    par_for_each(out, |i, o| *o = (corr[i] * tensor[i]).trace());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::particle_sets::jittered_mps_fixture;
    use crate::pair_list::PairList;

    /// On a jittered set the corrected operators are exact for linear fields
    /// (to round-off), where the plain ones are not.
    #[test]
    fn linear_fields_are_exact_on_a_jittered_set() {
        let dim = Dim::Two;
        let (x, pairs, ops, l0) = jittered_mps_fixture(32, 0.3, 7, 3.1);
        let pairs = PairList::new(pairs);
        // A linear field in the minimum-image sense: use φ_j − φ_i = a·dx via a
        // field that is linear inside the box, and check particles away from the seam.
        let a = Vec3::new(0.7, -1.3, 0.0);
        let phi: Vec<f64> = x.iter().map(|p| a.dot(p)).collect();
        let u: Vec<Vec3> = x
            .iter()
            .map(|p| Vec3::new(2.0 * p.x + p.y, -p.x + 0.5 * p.y, 0.0))
            .collect();
        let mut corr = vec![Matrix3::zeros(); x.len()];
        correction_matrices(pairs.all(), &ops, dim, &mut corr);
        let mut g = vec![Vec3::zeros(); x.len()];
        let mut plain = vec![Vec3::zeros(); x.len()];
        corrected_gradient(pairs.all(), &phi, &ops, &corr, &mut g);
        crate::operators::gradient(pairs.all(), &phi, &ops, &mut plain);
        let mut t = vec![Matrix3::zeros(); x.len()];
        let mut div = vec![0.0; x.len()];
        corrected_divergence(pairs.all(), &u, (&ops, dim), &corr, &mut t, &mut div);
        let interior = |p: &Vec3| (0..2).all(|k| p[k] > 4.0 * l0 && p[k] < 1.0 - 4.0 * l0);
        let (mut worst, mut worst_plain, mut worst_div) = (0.0f64, 0.0f64, 0.0f64);
        for i in (0..x.len()).filter(|&i| interior(&x[i])) {
            worst = worst.max((g[i] - a).norm() / a.norm());
            worst_plain = worst_plain.max((plain[i] - a).norm() / a.norm());
            worst_div = worst_div.max((div[i] - 2.5).abs() / 2.5);
        }
        assert!(worst < 1e-12, "corrected gradient error {worst}");
        assert!(worst_div < 1e-12, "corrected divergence error {worst_div}");
        assert!(
            worst_plain > 1e-3,
            "the plain gradient was exact too ({worst_plain}): the test shows nothing"
        );
    }

    /// `moment_matrices_at` gives the chosen particles the bits of
    /// `moment_matrices` and every other particle zero.
    #[test]
    fn the_moments_at_a_few_particles_are_the_moments_of_all_there() {
        let (x, pairs, ops, _) = jittered_mps_fixture(32, 0.3, 7, 3.1);
        let pairs = PairList::new(pairs);
        let mut all = vec![Matrix3::zeros(); x.len()];
        moment_matrices(pairs.all(), &ops, Dim::Two, &mut all);
        let at = |i: usize| i % 11 == 4;
        let mut some = vec![Matrix3::identity(); x.len()];
        moment_matrices_at(pairs.all(), &ops, Dim::Two, at, &mut some);
        let bits = |m: &Matrix3<f64>| m.map(f64::to_bits);
        for i in 0..x.len() {
            if at(i) {
                assert_ne!(all[i], Matrix3::zeros(), "particle {i} has no pairs");
                assert_eq!(bits(&some[i]), bits(&all[i]), "particle {i}");
            } else {
                assert_eq!(some[i], Matrix3::zeros(), "particle {i}");
            }
        }
    }
}

#[cfg(test)]
mod bounded_inverse_tests {
    use super::*;

    /// A free-surface particle's moment matrix (3D tank at rest, jittered by
    /// 1e-6 l0): two eigenvalues 2e-8 apart, all above the floor, so the
    /// bounded inverse is the inverse (nalgebra 0.33's `SymmetricEigen` got
    /// this one wrong by 5 %).
    #[test]
    fn bounded_inverse_is_the_inverse_when_every_eigenvalue_is_above_the_floor() {
        let m = Matrix3::new(
            0.7417376941693741,
            5.977118582017334e-9,
            2.8057007366814602e-8,
            5.977118582017334e-9,
            0.7417377072010017,
            1.44006073179317e-8,
            2.805700735987571e-8,
            1.44006073179317e-8,
            0.5004687169561828,
        );
        let err = (bounded_inverse(&m, Dim::Three, 0.25) * m - Matrix3::identity()).norm();
        assert!(err < 1e-14, "M̃⁻¹ M − I = {err:e}");
        // Below the floor the eigenvalue is raised: diag(1, 0.1) → diag(1, 1/0.25).
        let m = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0);
        let inv = bounded_inverse(&m, Dim::Two, 0.25);
        assert!((inv - Matrix3::new(1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 1.0)).norm() < 1e-15);
    }
}
