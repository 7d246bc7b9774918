//! MPS weights, SPH kernels, and the conversions between them
//! (Souto-Iglesias et al. 2013, addendum; conventions of docs/MATH.md).
//!
//! Everything here is a function of `q = r / r_e` (MPS) or `q = r / h`
//! (SPH) with support `q < 1`: the paper identifies `r_e` with `h`.
//! Nothing here knows about particles.

use crate::geometry::Dim;

pub mod derived;
pub mod lattice;
pub mod quadrature;
pub mod sph;
pub mod table;
pub mod weights;

pub use derived::{w_grad, w_lap, DerivedKernels, FromKernel, KernelWeight};
pub use lattice::{lattice_neighbours, MpsConstants, SelfTerm};
pub use sph::{kernel_by_name, CubicSpline, QuinticSpline, WendlandC2, WendlandC4, KERNEL_NAMES};
pub use table::TableKernel;
pub use weights::{weight_by_name, CubicWeight, Kondo, Koshizuka, QuadraticWeight, WEIGHT_NAMES};

/// The MPS weights a scene's `method.weight` names: one weight for the number
/// density, the gradient and the Laplacian (Koshizuka & Oka's scheme), or the
/// paper's weights of an SPH kernel (eqs. 28–29): `w^Σ = W̃` for the number
/// density, `w^∇ = −(q/d) W̃'` and `w^Δ = −(d/q) W̃'`.
#[derive(Clone)]
pub struct MpsWeights {
    pub density: std::sync::Arc<dyn Weight>,
    pub grad: std::sync::Arc<dyn Weight>,
    pub lap: std::sync::Arc<dyn Weight>,
    /// The kernel the weights come from, if they do.
    pub kernel: Option<std::sync::Arc<dyn Kernel>>,
}

/// The names `mps_weights` accepts: the MPS weights, then the kernels.
pub fn mps_weight_names() -> Vec<&'static str> {
    WEIGHT_NAMES.iter().chain(KERNEL_NAMES.iter()).copied().collect()
}

/// The MPS weights named `name` in dimension `dim`: an MPS weight, or the
/// weights of the SPH kernel of that name.
pub fn mps_weights(name: &str, dim: Dim) -> Result<MpsWeights, UnknownName> {
    use std::sync::Arc;
    if let Ok(w) = weight_by_name(name) {
        let w: Arc<dyn Weight> = Arc::from(w);
        return Ok(MpsWeights {
            density: w.clone(),
            grad: w.clone(),
            lap: w,
            kernel: None,
        });
    }
    match kernel_by_name(name, dim) {
        Ok(k) => {
            let k: Arc<dyn Kernel> = Arc::from(k);
            let of = |kind| -> Arc<dyn Weight> { Arc::new(KernelWeight::new(k.clone(), kind)) };
            Ok(MpsWeights {
                density: of(FromKernel::Value),
                grad: of(FromKernel::Grad),
                lap: of(FromKernel::Lap),
                kernel: Some(k.clone()),
            })
        }
        Err(_) => Err(UnknownName {
            kind: "weight",
            name: name.to_string(),
            valid: mps_weight_names(),
        }),
    }
}

/// A weight or kernel name that is not one of ours.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} `{name}`; valid names: {}", valid.join(", "))]
pub struct UnknownName {
    /// "weight" or "kernel".
    pub kind: &'static str,
    pub name: String,
    pub valid: Vec<&'static str>,
}

/// Pairs a batch call of a kernel, weight or operator evaluates at most at
/// once (its scratch lives on the stack).
pub const BATCH: usize = 128;

/// An MPS weight `w(q)`, zero for `q ≥ 1` (Koshizuka & Oka 1996).
pub trait Weight: Send + Sync {
    /// The name a scene file uses.
    fn name(&self) -> &'static str;
    /// `w(q)` for `0 < q`; zero for `q ≥ 1`.
    fn w(&self, q: f64) -> f64;
    /// True when `w(q) → ∞` as `q → 0` (the particle then leaves itself out of every sum).
    fn singular_at_zero(&self) -> bool;
    /// `A_0 = S_d ∫_0^1 w(q) q^(d−1) dq` (docs/MATH.md, Notation).
    fn a0(&self, dim: Dim) -> f64;
    /// `A_2 = S_d ∫_0^1 w(q) q^(d+1) dq` (docs/MATH.md, Notation).
    fn a2(&self, dim: Dim) -> f64;
    /// [`Weight::w`] of each of `q` into `out` (as long), in one call (see
    /// [`Kernel::derivative_over_q_batch`]).
    fn w_batch(&self, q: &[f64], out: &mut [f64]) {
        for (o, &q) in out.iter_mut().zip(q) {
            *o = self.w(q);
        }
    }
    /// `w'(q)`. Every weight in this crate overrides this with its exact
    /// derivative; the default is a fourth-order central difference (error
    /// `O(1e-3^4 w^(5))`), a fallback for weights defined elsewhere.
    fn dw(&self, q: f64) -> f64 {
        let h = 1e-3 * q.max(1e-3);
        (8.0 * (self.w(q + h) - self.w(q - h)) - (self.w(q + 2.0 * h) - self.w(q - 2.0 * h))) / (12.0 * h)
    }
    /// `w''(q)`: a fourth-order central difference of [`Weight::dw`] (error
    /// `O(1e-3^4)` relative where `w` is smooth), for the HL Laplacian.
    fn d2w(&self, q: f64) -> f64 {
        let h = 1e-3 * q.max(1e-3);
        (8.0 * (self.dw(q + h) - self.dw(q - h)) - (self.dw(q + 2.0 * h) - self.dw(q - 2.0 * h))) / (12.0 * h)
    }
    /// Sorted points of `(0, 1)` where `w` is not smooth (quadrature splits there).
    fn breakpoints(&self) -> &[f64] {
        &[]
    }
    /// `∫_q^1 w(s)/s ds` in closed form, when known (eq. 24 with `W̃_∇(1) = 0`).
    fn grad_integral(&self, _q: f64) -> Option<f64> {
        None
    }
    /// `∫_q^1 s w(s) ds` in closed form, when known (eq. 25 with `W̃_Δ(1) = 0`).
    fn lap_integral(&self, _q: f64) -> Option<f64> {
        None
    }
}

/// An SPH kernel shape `W̃(q)` with support `q < 1`, normalised in `dim`:
/// `∫ W̃(|x|) dx = 1` (paper eq. 20); `W(x; h) = h^(−d) W̃(|x|/h)` (eq. 21).
pub trait Kernel: Send + Sync {
    fn name(&self) -> &str;
    /// `W̃(q)`.
    fn value(&self, q: f64) -> f64;
    /// `W̃'(q)`.
    fn derivative(&self, q: f64) -> f64;
    /// The dimension this shape is normalised in.
    fn dim(&self) -> Dim;
    /// `W̃'(q) / q`, finite at `q = 0` for smooth kernels (`= W̃''(0)` there);
    /// kernels override it with a form that does not divide by `q`.
    fn derivative_over_q(&self, q: f64) -> f64 {
        self.derivative(q) / q
    }
    /// [`Kernel::value`] of each of `q` into `out` (as long), in one call.
    fn value_batch(&self, q: &[f64], out: &mut [f64]) {
        for (o, &q) in out.iter_mut().zip(q) {
            *o = self.value(q);
        }
    }
    /// [`Kernel::derivative_over_q`] of each of `q` into `out` (as long). One
    /// call for a batch of pairs: the loop is compiled for each kernel, with
    /// its function inlined, where a call per pair through `dyn Kernel` is not.
    fn derivative_over_q_batch(&self, q: &[f64], out: &mut [f64]) {
        for (o, &q) in out.iter_mut().zip(q) {
            *o = self.derivative_over_q(q);
        }
    }
    /// `W̃''(q)`. The default is a fourth-order central difference of
    /// `derivative`; the kernels of this crate override it exactly.
    fn second_derivative(&self, q: f64) -> f64 {
        let h = 1e-3 * q.max(1e-3);
        let d = |x: f64| self.derivative(x);
        (8.0 * (d(q + h) - d(q - h)) - (d(q + 2.0 * h) - d(q - 2.0 * h))) / (12.0 * h)
    }
    /// Sorted points of `(0, 1)` where `W̃` is not smooth.
    fn breakpoints(&self) -> &[f64] {
        &[]
    }
}
