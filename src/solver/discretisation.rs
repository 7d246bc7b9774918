//! The operators a scene picks: MPS with a weight `w`, ISPH with a kernel,
//! or the ISPH twin of an MPS weight (paper §5, §6.4). Each gives the pair
//! coefficients of `∇`, `∇·`, `∇²` (from `operators`) and a density ratio
//! `n_i / n0` (MPS, eq. 33) or `ρ_i / ρ0` (SPH, eq. 35).

use crate::geometry::{Dim, Vec3};
use crate::kernels::lattice::{MpsConstants, SelfTerm};
use crate::kernels::{mps_weights, sph, table, FromKernel, Kernel, KernelWeight, TableKernel, Weight, BATCH};
use crate::neighbours::Pair;
use crate::operators::{self, MpsOperators, PairCoefficients, SphOperators, Volumes};
use crate::pair_list::{par_for_each, PairView};
use crate::scene::{LaplacianForm, Method, Normalisation};
use anyhow::Result;
use std::sync::Arc;

/// How the density ratio is summed.
enum DensitySum {
    /// `n_i = Σ_{j} w(r_ij / r_e)` (+ `w(0)` for a finite weight), over `n0`.
    Weight {
        weight: Arc<dyn Weight>,
        re: f64,
        self_w: f64,
        n0: f64,
    },
    /// `ρ_i / ρ0 = Σ_j W(r_ij; h) / Σ_lattice W` (with the self term `W(0)`).
    Kernel {
        kernel: Arc<dyn Kernel>,
        h: f64,
        self_w: f64,
        sum0: f64,
    },
}

/// The discretisation of one run.
pub struct Discretisation {
    /// Pair coefficients of gradient/divergence and Laplacian.
    pub ops: Box<dyn PairCoefficients + Send + Sync>,
    density: DensitySum,
    /// Radius of the density sum.
    pub density_radius: f64,
    /// The density sum's shape as a weight of `q = r/r_e` (the MPS number-density
    /// weight, or the SPH kernel `W̃`), for criteria with radii of their own.
    pub shape: Arc<dyn Weight>,
    /// The search radius covering every operator.
    pub radius: f64,
    /// Human-readable description for the summary.
    pub description: String,
    /// Lattice-vs-integral ratios `(n0, λ)` of the Laplacian (reported, not hidden).
    pub normalisation_ratio: Option<(f64, f64)>,
}

impl Discretisation {
    /// The operators of `method` on a lattice of spacing `l0`. The density
    /// ratio compares with the `n0` the lattice reaches (whatever the
    /// operators' normalisation): a particle with a full neighbourhood has ratio 1.
    pub fn new(method: &Method, dim: Dim, l0: f64) -> Result<Discretisation> {
        Self::operators(method, dim, l0)
    }

    fn operators(method: &Method, dim: Dim, l0: f64) -> Result<Discretisation> {
        match method {
            Method::Mps(m) => {
                let ws = mps_weights(&m.weight, dim)?;
                let (re_n, re_g, re_l) = (m.re_number_density * l0, m.re_gradient * l0, m.re_laplacian * l0);
                let norm = operator_normalisation(m.normalisation);
                // The density ratio compares with what the lattice reaches, under either normalisation.
                let wn = ws.density.as_ref();
                let cn = MpsConstants::lattice(wn, dim, re_n, l0);
                let lat = MpsConstants::lattice(ws.lap.as_ref(), dim, re_l, l0);
                let int = MpsConstants::integral(ws.lap.as_ref(), dim, re_l, l0);
                let self_w = if SelfTerm::paper(wn) == SelfTerm::Include {
                    wn.w(0.0)
                } else {
                    0.0
                };
                let density = DensitySum::Weight {
                    weight: ws.density.clone(),
                    re: re_n,
                    self_w,
                    n0: cn.n0,
                };
                let ops = MpsOperators::with_weights(ws.grad.clone(), ws.lap.clone(), dim, (re_g, re_l), l0, norm);
                let ops: Box<dyn PairCoefficients + Send + Sync> = Box::new(match m.laplacian {
                    LaplacianForm::Mps => ops,
                    LaplacianForm::Hl => ops.with_higher_order_laplacian(l0),
                });
                Ok(Discretisation {
                    ops,
                    density,
                    density_radius: re_n,
                    shape: ws.density.clone(),
                    radius: re_n.max(re_g).max(re_l),
                    description: format!(
                        "mps: w = {}, r_e = {}/{}/{} l0 (density/gradient/Laplacian), {:?} n0 and λ{}",
                        m.weight,
                        m.re_number_density,
                        m.re_gradient,
                        m.re_laplacian,
                        m.normalisation,
                        if m.laplacian == LaplacianForm::Hl {
                            ", HL Laplacian"
                        } else {
                            ""
                        }
                    ),
                    normalisation_ratio: Some((lat.n0 / int.n0, lat.lambda / int.lambda)),
                })
            }
            Method::IsphTwin(m) => {
                // A plain ISPH run whose kernels are tables of W_Σ, W_∇, W_Δ of w
                // (eqs. 34, 24, 25, by quadrature): nothing below reads w.
                let ws = mps_weights(&m.weight, dim)?;
                anyhow::ensure!(
                    ws.kernel.is_none(),
                    "isph-twin: `{}` is an SPH kernel; its ISPH twin is the kernel itself (--method isph)",
                    m.weight
                );
                anyhow::ensure!(
                    m.laplacian == LaplacianForm::Mps,
                    "isph-twin: the HL Laplacian is an MPS form; it has no ISPH twin here"
                );
                let (re_n, re_g, re_l) = (m.re_number_density * l0, m.re_gradient * l0, m.re_laplacian * l0);
                let norm = operator_normalisation(m.normalisation);
                let [sigma, grad, lap] = TableKernel::derived(ws.density.as_ref(), dim, table::DEFAULT_STEP);
                let ops = SphOperators::normalised(Arc::new(grad), Arc::new(lap), re_g, re_l, l0, norm);
                let (density, shape) = DensitySum::of_kernel(Arc::new(sigma), dim, re_n, l0);
                Ok(Discretisation {
                    ops: Box::new(ops),
                    density,
                    density_radius: re_n,
                    shape,
                    radius: re_n.max(re_g).max(re_l),
                    description: format!(
                        "isph-twin: tables of W_Σ, W_∇, W_Δ of w = {}, h = {}/{}/{} l0 (density/gradient/Laplacian), {:?} normalisation",
                        m.weight, m.re_number_density, m.re_gradient, m.re_laplacian, m.normalisation
                    ),
                    normalisation_ratio: None,
                })
            }
            Method::Isph(m) => {
                let kernel: Arc<dyn Kernel> = Arc::from(sph::kernel_by_name(&m.kernel, dim)?);
                let h = m.h * l0;
                let vol = Volumes::Uniform(l0.powi(dim.d() as i32));
                let ops = SphOperators::new(kernel.clone(), kernel.clone(), h, h, vol);
                let (density, shape) = DensitySum::of_kernel(kernel, dim, h, l0);
                Ok(Discretisation {
                    ops: Box::new(ops),
                    density,
                    density_radius: h,
                    shape,
                    radius: h,
                    description: format!("isph: kernel {}, h = {} l0, V = l0^d", m.kernel, m.h),
                    normalisation_ratio: None,
                })
            }
        }
    }

    /// `n_i / n0` (or `ρ_i / ρ0`).
    pub fn density_ratio(&self, pairs: PairView<'_>, ratio: &mut [f64]) {
        self.density.ratio(pairs, ratio);
    }

    /// The density ratio's terms, for a pass that sums it beside another.
    pub fn density_term(&self) -> DensityTerm<'_> {
        self.density.term()
    }

    /// The time derivative of the density ratio for velocities `u`, `(1/n0) Dn/Dt`.
    pub fn density_rate(&self, pairs: PairView<'_>, u: &[Vec3], out: &mut [f64]) {
        self.density.rate(pairs, u, out);
    }
}

impl DensitySum {
    /// `ρ_i/ρ0` by the kernel's sum at support `h` on a lattice of spacing `l0`
    /// (the self term `W(0)` where it is finite), and the kernel as the
    /// density shape of the free-surface criteria.
    fn of_kernel(kernel: Arc<dyn Kernel>, dim: Dim, h: f64, l0: f64) -> (DensitySum, Arc<dyn Weight>) {
        let w0 = kernel.value(0.0);
        let self_w = if w0.is_finite() {
            w0 / h.powi(dim.d() as i32)
        } else {
            0.0
        };
        let sum0 = lattice_kernel_sum(kernel.as_ref(), dim, h, l0) + self_w;
        let shape: Arc<dyn Weight> = Arc::new(KernelWeight::new(kernel.clone(), FromKernel::Value));
        let density = DensitySum::Kernel {
            kernel,
            h,
            self_w,
            sum0,
        };
        (density, shape)
    }

    /// `(1/n0) Dn_i/Dt = (1/n0) Σ_j w'(r_ij) (x_j − x_i)·(u_j − u_i)/r_ij`: the
    /// rate of the density ratio, from the weight's gradient (Khayyer & Gotoh 2009).
    fn rate(&self, pairs: PairView<'_>, u: &[Vec3], out: &mut [f64]) {
        out.fill(0.0);
        let (radius, scale, dw): (f64, f64, &dyn Fn(f64) -> f64) = match self {
            DensitySum::Weight { weight, re, n0, .. } => (*re, 1.0 / (re * n0), &|q| weight.dw(q)),
            DensitySum::Kernel { kernel, h, sum0, .. } => {
                let hd1 = h.powi(kernel.dim().d() as i32 + 1);
                (*h, 1.0 / (hd1 * sum0), &|q| kernel.derivative(q))
            }
        };
        for p in pairs.iter().filter(|p| p.r() < radius && p.r() > 0.0) {
            let (i, j) = (p.i as usize, p.j as usize);
            let v = scale * dw(p.r() / radius) * (u[j] - u[i]).dot(&p.dx) / p.r();
            out[i] += v;
            out[j] += v;
        }
    }

    /// The sum's terms: radius, self term, the divisor, and the shape at
    /// each pair of a batch, in one call of the weight or kernel (pairs
    /// beyond the radius asked inside its domain, unused).
    fn term(&self) -> DensityTerm<'_> {
        match self {
            DensitySum::Weight { weight, re, self_w, n0 } => DensityTerm {
                radius: *re,
                self_w: *self_w,
                scale: *n0,
                shape: Box::new(move |r, out| {
                    let mut q = [1.0; BATCH];
                    for (q, &r) in q.iter_mut().zip(r) {
                        if r < *re {
                            *q = r / re;
                        }
                    }
                    weight.w_batch(&q[..r.len()], out);
                }),
            },
            DensitySum::Kernel {
                kernel,
                h,
                self_w,
                sum0,
            } => {
                let hd = h.powi(kernel.dim().d() as i32);
                DensityTerm {
                    radius: *h,
                    self_w: *self_w,
                    scale: *sum0,
                    shape: Box::new(move |r, out| {
                        let mut q = [0.0; BATCH];
                        for (q, &r) in q.iter_mut().zip(r) {
                            if r < *h {
                                *q = r / h;
                            }
                        }
                        kernel.value_batch(&q[..r.len()], out);
                        for o in out.iter_mut() {
                            *o /= hd;
                        }
                    }),
                }
            }
        }
    }

    fn ratio(&self, pairs: PairView<'_>, ratio: &mut [f64]) {
        let term = self.term();
        // Each particle's sum in `ratio` itself, then divided.
        par_for_each(ratio, |_, r| *r = term.self_w);
        pairs.for_each_pair_with(
            ratio,
            0.0,
            |o, s| *o += s,
            &term.shape,
            |p, w, ri, rj| term.add(p, w, ri, rj),
        );
        par_for_each(ratio, |_, r| *r /= term.scale);
    }
}

/// The density ratio's sum as terms of a pass over the pairs, for a pass
/// that sums it beside another (`SurfaceDetector::detect_with_density`):
/// `ratio_i = (self_w + Σ_j shape(r_ij)) / scale` over the pairs within
/// `radius`, summed as `Discretisation::density_ratio` sums it, to the bit.
pub struct DensityTerm<'a> {
    pub radius: f64,
    pub self_w: f64,
    pub scale: f64,
    /// The shape at each pair of a batch (a pass's `pre`).
    pub shape: BatchShape<'a>,
}

/// A function of a batch of pairs' distances, a number for each.
pub type BatchShape<'a> = Box<dyn Fn(&[f64], &mut [f64]) + Sync + 'a>;

impl DensityTerm<'_> {
    /// One pair's terms, `w` its shape.
    #[inline]
    pub fn add(&self, p: &Pair, w: f64, ri: &mut f64, rj: &mut f64) {
        if p.r() < self.radius {
            *ri += w;
            *rj += w;
        }
    }
}

/// The operators' name for a scene's normalisation.
fn operator_normalisation(n: Normalisation) -> operators::Normalisation {
    match n {
        Normalisation::Lattice => operators::Normalisation::Lattice,
        Normalisation::Integral => operators::Normalisation::Integral,
    }
}

/// `Σ_b W(r_ab; h)` over the lattice around an interior particle, `b ≠ a`.
fn lattice_kernel_sum(kernel: &dyn Kernel, dim: Dim, h: f64, l0: f64) -> f64 {
    let n = (h / l0).ceil() as i64;
    let hd = h.powi(dim.d() as i32);
    let kz = if dim == Dim::Three { n } else { 0 };
    let mut s = 0.0;
    for i in -n..=n {
        for j in -n..=n {
            for k in -kz..=kz {
                if (i, j, k) == (0, 0, 0) {
                    continue;
                }
                let r = l0 * ((i * i + j * j + k * k) as f64).sqrt();
                if r < h {
                    s += kernel.value(r / h) / hd;
                }
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Domain;
    use crate::neighbours::CellList;
    use crate::pair_list::PairList;
    use crate::scene::{IsphMethod, MpsMethod};

    /// A jittered block.
    fn block() -> Vec<Vec3> {
        (0..400)
            .map(|k| {
                let p = Vec3::new((k % 20) as f64 * 0.1, (k / 20) as f64 * 0.1, 0.0);
                let j = Vec3::new(
                    ((k * 7919) % 13) as f64 / 13.0 - 0.5,
                    ((k * 104729) % 17) as f64 / 17.0 - 0.5,
                    0.0,
                );
                p + 0.03 * j
            })
            .collect()
    }

    fn pairs_of(x: &[Vec3], r: f64) -> Vec<Pair> {
        let d = Domain::new(
            Dim::Two,
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(3.0, 3.0, 0.0),
            [false; 3],
        );
        let mut pairs = Vec::new();
        CellList::new(&d, r).unwrap().pairs(x, &mut pairs).unwrap();
        pairs
    }

    #[test]
    fn the_density_rate_is_the_time_derivative_of_the_density_ratio() {
        // HS (Khayyer & Gotoh 2009): (1/n0) Dn/Dt from the weight's gradient equals
        // the derivative of n/n0 along x + ε u, for an MPS weight and an SPH kernel.
        let u = |p: &Vec3| Vec3::new((3.0 * p.y).sin(), -0.5 * p.x * p.x, 0.0);
        for method in [
            Method::Mps(MpsMethod {
                weight: "kondo".into(),
                ..MpsMethod::default()
            }),
            Method::Isph(IsphMethod::default()),
        ] {
            let disc = Discretisation::new(&method, Dim::Two, 0.1).unwrap();
            let r = disc.radius;
            let x = block();
            let pairs = pairs_of(&x, r);
            let vel: Vec<Vec3> = x.iter().map(u).collect();
            let mut rate = vec![0.0; x.len()];
            let list = PairList::new(pairs.clone());
            disc.density_rate(list.all(), &vel, &mut rate);
            let eps = 1e-6;
            let ratio_at = |e: f64| {
                let moved: Vec<Vec3> = x.iter().zip(&vel).map(|(p, v)| p + e * v).collect();
                let mut out = vec![0.0; x.len()];
                disc.density_ratio(PairList::new(pairs_of(&moved, r)).all(), &mut out);
                out
            };
            let (plus, minus) = (ratio_at(eps), ratio_at(-eps));
            let centre = 9 * 20 + 9;
            let fd = (plus[centre] - minus[centre]) / (2.0 * eps);
            assert!(
                (rate[centre] - fd).abs() < 1e-6 * fd.abs().max(1.0),
                "{method:?}: {} vs {fd}",
                rate[centre]
            );
            // Compression raises n: a converging flow has a positive rate.
            let squeeze: Vec<Vec3> = x.iter().map(|p| -(p - Vec3::new(1.0, 1.0, 0.0))).collect();
            disc.density_rate(list.all(), &squeeze, &mut rate);
            assert!(rate[centre] > 0.0);
        }
    }
}
