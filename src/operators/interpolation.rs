//! Interpolation at arbitrary points (Souto-Iglesias et al. 2013 addendum, eq. 37):
//! `⟨f⟩(x) = Σ_b V_b f_b W(x_b − x; h)` with `V_b = m/ρ_b`; with the kernel
//! `W_Σ = w/(A_0 r_e^d)` of an MPS weight (eq. 34) it is second order in `r_e`.

use super::OperatorError;
use crate::geometry::{Dim, Vec3};
use crate::kernels::derived::SigmaKernel;
use crate::kernels::{DerivedKernels, Kernel, Weight};
use crate::neighbours::CellList;
use std::sync::Arc;

/// Eq. 37 with a kernel finite at 0.
#[derive(Clone)]
pub struct Interpolator<K: Kernel + ?Sized> {
    kernel: Arc<K>,
    h: f64,
    inv_h: f64,
    /// `h^(−d)` (eq. 21).
    inv_hd: f64,
}

impl<K: Kernel + ?Sized> Interpolator<K> {
    /// Eq. 37 with `kernel` of support `h`; refuses a kernel infinite at 0, which
    /// would make `⟨f⟩` infinite wherever a particle sits.
    pub fn new(kernel: Arc<K>, h: f64) -> Result<Interpolator<K>, OperatorError> {
        if !kernel.value(0.0).is_finite() {
            return Err(OperatorError::SingularKernel {
                name: kernel.name().to_string(),
            });
        }
        let inv_hd = h.powi(-(kernel.dim().d() as i32));
        Ok(Interpolator {
            kernel,
            h,
            inv_h: 1.0 / h,
            inv_hd,
        })
    }

    /// `⟨f⟩` at each of `points` into `out`, from particles binned in `cells`
    /// (rebuilt on them, radius at least `h`) with volumes `volume(b)`.
    pub fn interpolate(
        &self,
        cells: &CellList,
        volume: impl Fn(usize) -> f64,
        f: &[f64],
        points: &[Vec3],
        out: &mut [f64],
    ) -> Result<(), OperatorError> {
        if cells.radius() < self.h {
            return Err(OperatorError::SearchRadiusTooSmall {
                radius: cells.radius(),
                needed: self.h,
            });
        }
        for (o, x) in out.iter_mut().zip(points) {
            let mut sum = 0.0;
            cells.for_each_near(x, |b, _, r| {
                if r < self.h {
                    sum += volume(b) * f[b] * self.kernel.value(r * self.inv_h);
                }
            });
            *o = sum * self.inv_hd;
        }
        Ok(())
    }
}

impl<'w> Interpolator<SigmaKernel<'w>> {
    /// Eq. 37 as the paper writes it: `W_Σ` of the MPS weight `weight` with
    /// `h = r_e`. Refuses a weight singular at 0 (paper §6.2).
    pub fn from_weight(weight: &'w dyn Weight, dim: Dim, re: f64) -> Result<Self, OperatorError> {
        if weight.singular_at_zero() {
            return Err(OperatorError::SingularWeight { name: weight.name() });
        }
        Interpolator::new(Arc::new(DerivedKernels::new(weight, dim).sigma), re)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{Koshizuka, WendlandC2};
    use crate::operators::particle_sets::periodic_unit_lattice;

    #[test]
    fn an_sph_kernel_reproduces_constants_and_a_singular_one_is_refused() {
        let dim = Dim::Two;
        let (domain, x) = periodic_unit_lattice(dim, 50, 0.0, 0);
        let l0 = 0.02;
        let h = 4.0 * l0;
        let mut cells = CellList::new(&domain, h).unwrap();
        cells.rebuild(&x).unwrap();
        let interp = Interpolator::new(Arc::new(WendlandC2::new(dim)), h).unwrap();
        let points = [Vec3::new(0.31, 0.77, 0.0), Vec3::new(0.999, 0.001, 0.0)];
        let mut out = [0.0; 2];
        interp
            .interpolate(&cells, |_| l0 * l0, &vec![3.0; x.len()], &points, &mut out)
            .unwrap();
        // A lattice quadrature of 3 ∫W = 3 at h = 4 l0: the C2 kernel's
        // sum misses its integral by a few parts in 1e3 (under 5e-3), as the
        // points move off the lattice.
        assert!(out.iter().all(|v| (v / 3.0 - 1.0).abs() < 5e-3), "{out:?}");
        let small = CellList::new(&domain, 2.0 * l0).unwrap();
        assert!(matches!(
            interp.interpolate(&small, |_| 1.0, &[], &[], &mut []),
            Err(OperatorError::SearchRadiusTooSmall { .. })
        ));
        let sigma = Arc::new(DerivedKernels::new(&Koshizuka, dim).sigma);
        assert!(matches!(
            Interpolator::new(sigma, h),
            Err(OperatorError::SingularKernel { .. })
        ));
    }
}
