//! MPS operators (Koshizuka & Oka 1996) with separate radii for the
//! gradient and the Laplacian (Koshizuka's defaults `2.1 l0`, `3.1 l0`).

use super::pair_coefficients::PairCoefficients;
use crate::geometry::Dim;
use crate::kernels::{MpsConstants, SelfTerm, Weight, BATCH};
use crate::neighbours::Pair;
use std::sync::Arc;

/// Where `n0` and `λ` come from (docs/MATH.md, MPS operators).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Normalisation {
    /// `n0 = A_0 r_e^d / l0^d`, `λ = r_e² A_2 / A_0`.
    Integral,
    /// Sums over a full neighbourhood of an interior particle of the initial lattice.
    Lattice,
}

/// A weight seen as `&dyn Weight`, for both concrete weights and `dyn Weight`
/// (a generic `W: ?Sized` cannot be coerced by itself).
pub trait AsDynWeight {
    fn as_dyn(&self) -> &dyn Weight;
}
impl<T: Weight> AsDynWeight for T {
    fn as_dyn(&self) -> &dyn Weight {
        self
    }
}
impl AsDynWeight for dyn Weight {
    fn as_dyn(&self) -> &dyn Weight {
        self
    }
}

/// The constants of MPS operators with two radii.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OperatorConstants {
    /// `n0` of the gradient and divergence, at `re_grad`.
    pub n0_grad: f64,
    /// `n0` of the Laplacian, at `re_lap`.
    pub n0_lap: f64,
    /// `λ` of the Laplacian, at `re_lap`.
    pub lambda: f64,
}

/// The constants of MPS operators with radii `re_grad`, `re_lap` on a
/// lattice of spacing `l0` (docs/MATH.md). Under `Lattice` the gradient's `n0` leaves
/// the particle itself out, whatever the weight: the gradient sum has no self
/// term, and only then is `Σ_{b≠a} x xᵀ w/r² = (n0/d) I` exact on the lattice (with
/// `w(0)` counted a finite weight's gradient would be short by `w(0)/n0`). The
/// Laplacian's `λ n0 = Σ r² w` does not depend on the self term.
pub fn mps_constants(
    weight: &dyn Weight,
    dim: Dim,
    re_grad: f64,
    re_lap: f64,
    l0: f64,
    normalisation: Normalisation,
) -> OperatorConstants {
    mps_constants_of(weight, weight, dim, (re_grad, re_lap), l0, normalisation)
}

/// [`mps_constants`] with one weight for the gradient and another for the
/// Laplacian (the MPS weights `w^∇`, `w^Δ` of a kernel, eqs. 28–29).
pub fn mps_constants_of(
    grad_weight: &dyn Weight,
    lap_weight: &dyn Weight,
    dim: Dim,
    (re_grad, re_lap): (f64, f64),
    l0: f64,
    normalisation: Normalisation,
) -> OperatorConstants {
    match normalisation {
        Normalisation::Integral => {
            let lap = MpsConstants::integral(lap_weight, dim, re_lap, l0);
            OperatorConstants {
                n0_grad: MpsConstants::integral(grad_weight, dim, re_grad, l0).n0,
                n0_lap: lap.n0,
                lambda: lap.lambda,
            }
        }
        Normalisation::Lattice => {
            let grad = MpsConstants::lattice_with(grad_weight, dim, re_grad, l0, SelfTerm::Exclude);
            let lap = MpsConstants::lattice(lap_weight, dim, re_lap, l0);
            OperatorConstants {
                n0_grad: grad.n0,
                n0_lap: lap.n0,
                lambda: lap.lambda,
            }
        }
    }
}

/// `G_ij = (d/n0) w(r/r_e)/r²`, `L_ij = 2d/(λ n0) w(r/r_e)` (Koshizuka & Oka 1996),
/// with one weight for both or, for the MPS weights of a kernel, `w^∇` in `G`
/// and `w^Δ` in `L` (paper eqs. 28–29).
#[derive(Clone, Debug)]
pub struct MpsOperators<W: Weight + ?Sized> {
    weight: Arc<W>,
    lap_weight: Arc<W>,
    dim: Dim,
    /// `r_e` of the gradient and divergence.
    re_grad: f64,
    /// `r_e` of the Laplacian.
    re_lap: f64,
    /// `n0` at `re_grad`.
    n0_grad: f64,
    /// `n0` at `re_lap`.
    n0_lap: f64,
    /// `λ` at `re_lap`.
    lambda: f64,
    /// `d / n0_grad`.
    grad_factor: f64,
    /// `2d / (λ n0_lap)`.
    lap_factor: f64,
    /// `1/re_grad`, `1/re_lap`: a multiply instead of a divide per pair.
    inv_re: [f64; 2],
    /// HL (Khayyer & Gotoh 2010): `L_ij = c K(q)`, `K = w'' + (d − 3) w'/q`, with this `c`.
    hl: Option<f64>,
}

impl<W: Weight + ?Sized> MpsOperators<W> {
    /// From explicit constants: `n0_grad` at `re_grad`, `n0_lap` and `lambda` at `re_lap`.
    pub fn new(
        weight: Arc<W>,
        dim: Dim,
        re_grad: f64,
        re_lap: f64,
        n0_grad: f64,
        n0_lap: f64,
        lambda: f64,
    ) -> MpsOperators<W> {
        let d = dim.df();
        MpsOperators {
            lap_weight: weight.clone(),
            weight,
            dim,
            re_grad,
            re_lap,
            n0_grad,
            n0_lap,
            lambda,
            grad_factor: d / n0_grad,
            lap_factor: 2.0 * d / (lambda * n0_lap),
            inv_re: [1.0 / re_grad, 1.0 / re_lap],
            hl: None,
        }
    }

    /// The same operators with Khayyer & Gotoh's (2010) higher-order Laplacian:
    /// the pair weight `K(q) = w''(q) + (d − 3) w'(q)/q` (the divergence of the
    /// weight's gradient; `3/q³` in 2D for Koshizuka's weight), normalised on the
    /// lattice of spacing `l0`, `c = 2d / Σ r² K`, so that it is exact for
    /// quadratic fields there (the constant the paper's `1/n0` only approximates).
    pub fn with_higher_order_laplacian(mut self, l0: f64) -> MpsOperators<W>
    where
        W: AsDynWeight,
    {
        let d = self.dim.df();
        let w = self.lap_weight.as_dyn();
        let k = |q: f64| w.d2w(q) + (d - 3.0) * w.dw(q) / q;
        let m = crate::kernels::lattice::lattice_second_moment(self.dim, self.re_lap, l0, k);
        self.hl = Some(2.0 * d / m);
        self
    }

    /// Constants from `normalisation` for a lattice of spacing `l0` (see [`mps_constants`]).
    pub fn with_normalisation(
        weight: Arc<W>,
        dim: Dim,
        re_grad: f64,
        re_lap: f64,
        l0: f64,
        normalisation: Normalisation,
    ) -> MpsOperators<W>
    where
        W: AsDynWeight,
    {
        let c = mps_constants(weight.as_dyn(), dim, re_grad, re_lap, l0, normalisation);
        MpsOperators::new(weight, dim, re_grad, re_lap, c.n0_grad, c.n0_lap, c.lambda)
    }

    /// Operators with `grad_weight` in `G` and `lap_weight` in `L`, constants
    /// from `normalisation` on a lattice of spacing `l0`.
    pub fn with_weights(
        grad_weight: Arc<W>,
        lap_weight: Arc<W>,
        dim: Dim,
        (re_grad, re_lap): (f64, f64),
        l0: f64,
        normalisation: Normalisation,
    ) -> MpsOperators<W>
    where
        W: AsDynWeight,
    {
        let c = mps_constants_of(
            grad_weight.as_dyn(),
            lap_weight.as_dyn(),
            dim,
            (re_grad, re_lap),
            l0,
            normalisation,
        );
        let mut ops = MpsOperators::new(grad_weight, dim, re_grad, re_lap, c.n0_grad, c.n0_lap, c.lambda);
        ops.lap_weight = lap_weight;
        ops
    }

    pub fn weight(&self) -> &W {
        &self.weight
    }
    pub fn dim(&self) -> Dim {
        self.dim
    }
    pub fn constants(&self) -> OperatorConstants {
        OperatorConstants {
            n0_grad: self.n0_grad,
            n0_lap: self.n0_lap,
            lambda: self.lambda,
        }
    }

    /// Number density `n_i = Σ_{j∈J_i} w(r_ij/r_e)` (paper eq. 33) at radius `re`;
    /// `J_i` holds `i` itself (`w(0)`) only for a finite weight, the rule of
    /// `MpsConstants::lattice`, so `n_i/n0` compares like with like.
    pub fn number_density(&self, pairs: &[Pair], re: f64, out: &mut [f64]) {
        let own = if self.weight.singular_at_zero() {
            0.0
        } else {
            self.weight.w(0.0)
        };
        out.fill(own);
        for p in pairs {
            let w = self.weight.w(p.r() / re);
            out[p.i as usize] += w;
            out[p.j as usize] += w;
        }
    }
}

impl<W: Weight + ?Sized> PairCoefficients for MpsOperators<W> {
    #[inline]
    fn grad_radial(&self, r: f64) -> f64 {
        if r < self.re_grad {
            self.grad_factor * self.weight.w(r * self.inv_re[0]) / (r * r)
        } else {
            0.0
        }
    }
    #[inline]
    fn lap_radial(&self, r: f64) -> f64 {
        if r >= self.re_lap {
            return 0.0;
        }
        let q = r * self.inv_re[1];
        match self.hl {
            None => self.lap_factor * self.lap_weight.w(q),
            Some(c) => c * (self.lap_weight.d2w(q) + (self.dim.df() - 3.0) * self.lap_weight.dw(q) / q),
        }
    }
    #[inline]
    fn factor(&self, _j: usize) -> f64 {
        1.0
    }
    fn constant_factor(&self) -> Option<f64> {
        Some(1.0)
    }
    fn grad_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        // The weight in one call a batch; `r ≥ r_e` asked at q = 1 (w = 0)
        // and answered 0, as `grad_radial` does.
        for (r, out) in r.chunks(BATCH).zip(out.chunks_mut(BATCH)) {
            let mut q = [1.0; BATCH];
            for (q, &r) in q.iter_mut().zip(r) {
                if r < self.re_grad {
                    *q = r * self.inv_re[0];
                }
            }
            self.weight.w_batch(&q[..r.len()], out);
            for (o, &r) in out.iter_mut().zip(r) {
                *o = if r < self.re_grad {
                    self.grad_factor * *o / (r * r)
                } else {
                    0.0
                };
            }
        }
    }
    fn lap_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        if self.hl.is_some() {
            for (o, &r) in out.iter_mut().zip(r) {
                *o = self.lap_radial(r);
            }
            return;
        }
        for (r, out) in r.chunks(BATCH).zip(out.chunks_mut(BATCH)) {
            let mut q = [1.0; BATCH];
            for (q, &r) in q.iter_mut().zip(r) {
                // As `lap_radial`: a NaN distance is asked, and answers NaN.
                if r >= self.re_lap {
                    continue;
                }
                *q = r * self.inv_re[1];
            }
            self.lap_weight.w_batch(&q[..r.len()], out);
            for (o, &r) in out.iter_mut().zip(r) {
                *o = if r >= self.re_lap { 0.0 } else { self.lap_factor * *o };
            }
        }
    }
    fn grad_radius(&self) -> f64 {
        self.re_grad
    }
    fn lap_radius(&self) -> f64 {
        self.re_lap
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{weight_by_name, WEIGHT_NAMES};
    use crate::neighbours::CellList;
    use crate::operators::particle_sets::periodic_unit_lattice;

    #[test]
    fn number_density_of_the_lattice_is_the_lattice_n0() {
        for dim in [Dim::Two, Dim::Three] {
            let n = if dim == Dim::Two { 20 } else { 12 };
            let l0 = 1.0 / n as f64;
            let (domain, x) = periodic_unit_lattice(dim, n, 0.0, 0);
            for name in WEIGHT_NAMES {
                let w: Arc<dyn Weight> = Arc::from(weight_by_name(name).unwrap());
                for ratio in [2.1, 3.1] {
                    let re = ratio * l0;
                    let mut pairs = Vec::new();
                    CellList::new(&domain, re).unwrap().pairs(&x, &mut pairs).unwrap();
                    let ops = MpsOperators::with_normalisation(w.clone(), dim, re, re, l0, Normalisation::Lattice);
                    let mut nd = vec![0.0; x.len()];
                    ops.number_density(&pairs, re, &mut nd);
                    let n0 = MpsConstants::lattice(&*w, dim, re, l0).n0;
                    assert!(
                        nd.iter().all(|v| (v - n0).abs() < 1e-12 * n0),
                        "{name} {dim:?} {ratio}: {} {n0}",
                        nd[0]
                    );
                    assert_eq!(ops.constants().n0_lap, n0);
                }
            }
        }
    }
}
