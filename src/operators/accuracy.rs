//! Accuracy of operators against a manufactured field: the measurements of
//! the Souto-Iglesias et al. (2013) consistency study, shared by
//! `mpsph consistency` and the tests.

use super::apply::{divergence, gradient, laplacian};
use super::pair_coefficients::PairCoefficients;
use crate::geometry::{Dim, Vec3};
use crate::neighbours::Pair;
use std::f64::consts::PI;

/// `k = 2π`: one period across the unit box.
const K: f64 = 2.0 * PI;

/// `φ = sin(kx) sin(ky) [cos(kz) in 3D]` with its gradient and Laplacian
/// `−d k² φ`; periodic on the unit box.
pub fn sine_field(dim: Dim, x: &Vec3) -> (f64, Vec3, f64) {
    let (sx, cx, sy, cy) = ((K * x.x).sin(), (K * x.x).cos(), (K * x.y).sin(), (K * x.y).cos());
    let (cz, sz) = if dim == Dim::Three {
        ((K * x.z).cos(), (K * x.z).sin())
    } else {
        (1.0, 0.0)
    };
    let phi = sx * sy * cz;
    let grad = Vec3::new(K * cx * sy * cz, K * sx * cy * cz, -K * sx * sy * sz);
    (phi, grad, -dim.df() * K * K * phi)
}

/// Relative RMS errors `‖⟨op⟩ − op‖₂ / ‖op‖₂` over all particles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OperatorErrors {
    /// `⟨∇φ⟩` of `sine_field`.
    pub grad: f64,
    /// `⟨∇·u⟩` of `u = ∇φ` (exact values, so `∇·u = ∇²φ`).
    pub div: f64,
    /// `⟨∇²φ⟩`.
    pub lap: f64,
}

/// The errors of `c` on the particles `x` with their `pairs`.
pub fn operator_errors<C: PairCoefficients + ?Sized>(dim: Dim, x: &[Vec3], pairs: &[Pair], c: &C) -> OperatorErrors {
    let exact: Vec<(f64, Vec3, f64)> = x.iter().map(|p| sine_field(dim, p)).collect();
    let phi: Vec<f64> = exact.iter().map(|e| e.0).collect();
    let u: Vec<Vec3> = exact.iter().map(|e| e.1).collect();
    let mut g = vec![Vec3::zeros(); x.len()];
    let mut dv = vec![0.0; x.len()];
    let mut l = vec![0.0; x.len()];
    let pairs = crate::pair_list::PairList::new(pairs.to_vec());
    gradient(pairs.all(), &phi, c, &mut g);
    divergence(pairs.all(), &u, c, &mut dv);
    laplacian(pairs.all(), &phi, c, &mut l);
    let mut s = [0.0; 5];
    for (a, &(_, ge, le)) in exact.iter().enumerate() {
        s[0] += (g[a] - ge).norm_squared();
        s[1] += ge.norm_squared();
        s[2] += (dv[a] - le).powi(2);
        s[3] += (l[a] - le).powi(2);
        s[4] += le * le;
    }
    OperatorErrors {
        grad: (s[0] / s[1]).sqrt(),
        div: (s[2] / s[4]).sqrt(),
        lap: (s[3] / s[4]).sqrt(),
    }
}

/// Observed order of convergence between errors at spacings `h_coarse > h_fine`.
pub fn observed_order(e_coarse: f64, e_fine: f64, h_coarse: f64, h_fine: f64) -> f64 {
    (e_coarse / e_fine).ln() / (h_coarse / h_fine).ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_field_derivatives_match_finite_differences() {
        let h = 1e-5;
        for dim in [Dim::Two, Dim::Three] {
            let x = Vec3::new(0.13, 0.71, if dim == Dim::Three { 0.37 } else { 0.0 });
            let (_, g, l) = sine_field(dim, &x);
            let mut lap = 0.0;
            for k in 0..dim.d() {
                let mut e = Vec3::zeros();
                e[k] = h;
                let (fp, fm, f0) = (
                    sine_field(dim, &(x + e)).0,
                    sine_field(dim, &(x - e)).0,
                    sine_field(dim, &x).0,
                );
                // Central differences: errors O(h² φ''') and O(h² φ'''') plus rounding ε/h, ε/h².
                assert!(((fp - fm) / (2.0 * h) - g[k]).abs() < 1e-6);
                lap += (fp - 2.0 * f0 + fm) / (h * h);
            }
            assert!((lap - l).abs() < 1e-3 * l.abs().max(1.0));
        }
    }

    #[test]
    fn order_of_halving() {
        assert!((observed_order(4.0, 1.0, 0.2, 0.1) - 2.0).abs() < 1e-15);
    }
}
