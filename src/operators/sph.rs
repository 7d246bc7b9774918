//! ISPH operators (Cummins & Rudman 1999): the kernel gradient and Brookshaw's
//! (1985) Laplacian, with particle volumes `V_j = m_j/ρ_j`.

use super::mps::Normalisation;
use super::pair_coefficients::PairCoefficients;
use crate::geometry::Dim;
use crate::kernels::lattice::lattice_second_moment;
use crate::kernels::{Kernel, TableKernel, Weight, BATCH};
use crate::neighbours::Pair;
use std::sync::Arc;

/// Particle volumes `V_j`: one for all (a lattice, `l0^d`) or one each.
#[derive(Clone, Debug, PartialEq)]
pub enum Volumes {
    Uniform(f64),
    PerParticle(Vec<f64>),
}

impl Volumes {
    #[inline]
    pub fn get(&self, j: usize) -> f64 {
        match self {
            Volumes::Uniform(v) => *v,
            Volumes::PerParticle(v) => v[j],
        }
    }
}

/// `G_ij = −V_j W̃_G'(q)/(h^(d+1) r)`, so `V_j ∇_i W_ij = G_ij (x_j − x_i)` (docs/MATH.md);
/// `L_ij = −2 V_j W̃_L'(q)/(h^(d+1) r)` (Brookshaw 1985). `q = r/h`, one `h` per operator.
#[derive(Clone, Debug)]
pub struct SphOperators<KG: Kernel + ?Sized, KL: Kernel + ?Sized> {
    grad_kernel: Arc<KG>,
    lap_kernel: Arc<KL>,
    h_grad: f64,
    h_lap: f64,
    /// `−c_G / h_grad^(d+2)`: with `W̃'(q)/q` this is `−c_G W̃'/(h^(d+1) r)`.
    grad_factor: f64,
    /// `−2 c_L / h_lap^(d+2)`.
    lap_factor: f64,
    volumes: Volumes,
    /// `1/h_grad`, `1/h_lap`.
    inv_h: [f64; 2],
}

impl<KG: Kernel + ?Sized, KL: Kernel + ?Sized> SphOperators<KG, KL> {
    /// Operators with kernel `grad_kernel` of support `h_grad` for `∇`, `∇·` and
    /// `lap_kernel` of support `h_lap` for `∇²`.
    pub fn new(grad_kernel: Arc<KG>, lap_kernel: Arc<KL>, h_grad: f64, h_lap: f64, volumes: Volumes) -> Self {
        Self::with_scales(grad_kernel, lap_kernel, h_grad, h_lap, volumes, 1.0, 1.0)
    }

    /// As `new`, with `G` multiplied by `c_G` and `L` by `c_L` (an MPS twin under
    /// the lattice normalisation, docs/MATH.md).
    pub fn with_scales(
        grad_kernel: Arc<KG>,
        lap_kernel: Arc<KL>,
        h_grad: f64,
        h_lap: f64,
        volumes: Volumes,
        c_grad: f64,
        c_lap: f64,
    ) -> Self {
        let d = grad_kernel.dim().d() as i32;
        SphOperators {
            grad_factor: -c_grad / h_grad.powi(d + 2),
            lap_factor: -2.0 * c_lap / h_lap.powi(d + 2),
            grad_kernel,
            lap_kernel,
            h_grad,
            h_lap,
            volumes,
            inv_h: [1.0 / h_grad, 1.0 / h_lap],
        }
    }

    pub fn dim(&self) -> Dim {
        self.grad_kernel.dim()
    }
    pub fn volumes(&self) -> &Volumes {
        &self.volumes
    }
    /// Sets the volumes, e.g. to `m_j/ρ_j` after a density summation.
    pub fn set_volumes(&mut self, volumes: Volumes) {
        self.volumes = volumes;
    }
    /// The volumes in place, to refill a `PerParticle` buffer every step without allocating.
    pub fn volumes_mut(&mut self) -> &mut Volumes {
        &mut self.volumes
    }
}

impl<KG: Kernel + ?Sized, KL: Kernel + ?Sized> SphOperators<KG, KL> {
    /// ISPH operators on a lattice of spacing `l0` (`V = l0^d`), normalised the
    /// two ways MPS is (docs/MATH.md): `Integral` leaves the kernels as they are;
    /// `Lattice` scales `G` so that the lattice gradient of a linear field is
    /// exact and `L` so that the lattice Laplacian of `|x|²` is `2d` (what MPS's
    /// lattice `n0` and `λ n0` do), with the lattice sums taken of these kernels.
    pub fn normalised(
        grad_kernel: Arc<KG>,
        lap_kernel: Arc<KL>,
        h_grad: f64,
        h_lap: f64,
        l0: f64,
        normalisation: Normalisation,
    ) -> Self {
        let dim = grad_kernel.dim();
        let v = l0.powi(dim.d() as i32);
        let plain = Self::new(grad_kernel, lap_kernel, h_grad, h_lap, Volumes::Uniform(v));
        match normalisation {
            Normalisation::Integral => plain,
            Normalisation::Lattice => {
                // Σ_b G_ab (x_b − x_a)(x_b − x_a)ᵀ = (V/d) Σ_b r² g(r) I, and Σ_b L_ab r² = V Σ_b r² l(r).
                let sg = lattice_second_moment(dim, h_grad, l0, |q| plain.grad_radial(q * h_grad));
                let sl = lattice_second_moment(dim, h_lap, l0, |q| plain.lap_radial(q * h_lap));
                let d = dim.df();
                let (c_grad, c_lap) = (d / (v * sg), 2.0 * d / (v * sl));
                let SphOperators {
                    grad_kernel,
                    lap_kernel,
                    ..
                } = plain;
                Self::with_scales(
                    grad_kernel,
                    lap_kernel,
                    h_grad,
                    h_lap,
                    Volumes::Uniform(v),
                    c_grad,
                    c_lap,
                )
            }
        }
    }
}

impl SphOperators<TableKernel, TableKernel> {
    /// The ISPH twin of MPS with weight `w` (paper §5, §6.4): `W_∇` for `∇`,
    /// `W_Δ` for `∇²`, tabulated from their integral definitions (eqs. 24–25)
    /// with step `step` in `ln q`, every derivative from the tables, and
    /// normalised as `normalisation` says from the tables' own lattice sums.
    /// It shares no formula with `MpsOperators`: agreement with MPS to the
    /// tables' accuracy (3e-9 at the default step) checks the paper's identity.
    pub fn twin(
        weight: &dyn Weight,
        dim: Dim,
        (re_grad, re_lap): (f64, f64),
        l0: f64,
        normalisation: Normalisation,
        step: f64,
    ) -> Self {
        let [_, grad, lap] = TableKernel::derived(weight, dim, step);
        Self::normalised(Arc::new(grad), Arc::new(lap), re_grad, re_lap, l0, normalisation)
    }
}

impl<KG: Kernel + ?Sized, KL: Kernel + ?Sized> PairCoefficients for SphOperators<KG, KL> {
    #[inline]
    fn grad_radial(&self, r: f64) -> f64 {
        if r < self.h_grad {
            self.grad_factor * self.grad_kernel.derivative_over_q(r * self.inv_h[0])
        } else {
            0.0
        }
    }
    #[inline]
    fn lap_radial(&self, r: f64) -> f64 {
        if r < self.h_lap {
            self.lap_factor * self.lap_kernel.derivative_over_q(r * self.inv_h[1])
        } else {
            0.0
        }
    }
    #[inline]
    fn factor(&self, j: usize) -> f64 {
        self.volumes.get(j)
    }
    fn constant_factor(&self) -> Option<f64> {
        match self.volumes {
            Volumes::Uniform(v) => Some(v),
            Volumes::PerParticle(_) => None,
        }
    }
    fn grad_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        radial_batch(&*self.grad_kernel, self.h_grad, self.inv_h[0], self.grad_factor, r, out);
    }
    fn lap_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        radial_batch(&*self.lap_kernel, self.h_lap, self.inv_h[1], self.lap_factor, r, out);
    }
    fn grad_radius(&self) -> f64 {
        self.h_grad
    }
    fn lap_radius(&self) -> f64 {
        self.h_lap
    }
}

/// `factor · W̃'(r/h)/(r/h)` for `r < h`, else 0, of each of `r`: the kernel
/// in one call a batch, `r ≥ h` asked at q = 0 and answered 0, each value
/// that of `grad_radial` or `lap_radial` to the bit.
fn radial_batch<K: Kernel + ?Sized>(kernel: &K, h: f64, inv_h: f64, factor: f64, r: &[f64], out: &mut [f64]) {
    for (r, out) in r.chunks(BATCH).zip(out.chunks_mut(BATCH)) {
        let mut q = [0.0; BATCH];
        for (q, &r) in q.iter_mut().zip(r) {
            if r < h {
                *q = r * inv_h;
            }
        }
        kernel.derivative_over_q_batch(&q[..r.len()], out);
        for (o, &r) in out.iter_mut().zip(r) {
            *o = if r < h { factor * *o } else { 0.0 };
        }
    }
}

/// SPH density `ρ_i = Σ_j m_j W(x_i − x_j; h)`, the self term `m_i W̃(0)/h^d`
/// included when finite (a kernel from a singular weight leaves it out, paper §6.2).
pub fn sph_density<K: Kernel + ?Sized>(pairs: &[Pair], kernel: &K, h: f64, mass: &[f64], out: &mut [f64]) {
    let inv_hd = 1.0 / h.powi(kernel.dim().d() as i32);
    let w0 = kernel.value(0.0);
    let self_term = if w0.is_finite() { w0 * inv_hd } else { 0.0 };
    for (o, m) in out.iter_mut().zip(mass) {
        *o = m * self_term;
    }
    for p in pairs.iter().filter(|p| p.r() < h) {
        let w = kernel.value(p.r() / h) * inv_hd;
        out[p.i as usize] += mass[p.j as usize] * w;
        out[p.j as usize] += mass[p.i as usize] * w;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::sph::WendlandC2;
    use crate::neighbours::CellList;
    use crate::operators::particle_sets::periodic_unit_lattice;

    #[test]
    fn density_of_a_lattice_is_its_mass_per_volume() {
        // Σ_b l0^d W(x_a − x_b) is a quadrature of ∫W = 1 (eq. 20): error → 0 as h/l0 grows.
        for dim in [Dim::Two, Dim::Three] {
            let n = if dim == Dim::Two { 40 } else { 16 };
            let l0 = 1.0 / n as f64;
            let (domain, x) = periodic_unit_lattice(dim, n, 0.0, 0);
            let h = 4.0 * l0;
            let mut pairs = Vec::new();
            CellList::new(&domain, h).unwrap().pairs(&x, &mut pairs).unwrap();
            let m = vec![2.0 * l0.powi(dim.d() as i32); x.len()];
            let mut rho = vec![0.0; x.len()];
            sph_density(&pairs, &WendlandC2::new(dim), h, &m, &mut rho);
            assert!(rho.iter().all(|r| (r - 2.0).abs() < 2e-2), "{dim:?}: {}", rho[0]);
            assert!(rho.iter().all(|r| (r - rho[0]).abs() < 1e-12));
        }
    }
}
