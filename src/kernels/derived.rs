//! The paper's conversions (Souto-Iglesias et al. 2013, §5 and §6.4):
//! three SPH kernels from an MPS weight (eqs. 24, 25, 34) and two MPS
//! weights from an SPH kernel (eqs. 28, 29).
//!
//! The derivatives `W̃_∇'`, `W̃_Δ'` (all the operators use) are closed forms
//! in `w`, evaluated from `w` on every call, so that the ISPH and MPS
//! operators agree to round-off (docs/MATH.md). The values `W̃_∇`, `W̃_Δ` are
//! integrals of `w`: they are tabulated once, at construction, and
//! interpolated by cubic Hermite with the exact derivatives.

use super::quadrature::integrate;
use super::{Kernel, Weight, BATCH};
use crate::geometry::Dim;

/// Smallest `q` of the tables; below it, see `GradKernel::value`, `LapKernel::value`.
pub const Q_MIN: f64 = 1e-6;
/// Step in `t = ln q` for `q < Q_FINE`. Hermite's error is
/// `≤ Δt⁴/384 max|f⁗|`; near 0 the worst table, `W̃_∇ ∝ e^(−t)`
/// (Koshizuka), has `|f⁗| = |f|`: relative error `≤ 0.004⁴/384 ≈ 7e-13`.
const DT_COARSE: f64 = 0.004;
/// Step in `t` for `q ≥ Q_FINE`, where `dt ≈ dq`: for polynomial weights
/// `|W̃⁗| ≲ 500 max|W̃|` (e.g. `W̃_Δ` of `(1 − q)³`), so the error is
/// `≤ 0.001⁴/384 · 500 ≈ 1.3e-12` of `max|W̃|`.
const DT_FINE: f64 = 0.001;
/// Where the fine step starts.
const Q_FINE: f64 = 0.25;

/// One uniform run of nodes in `t = ln q`, between two breakpoints of `w`.
#[derive(Clone, Debug)]
struct Segment {
    t0: f64,
    dt: f64,
    /// `f(t_i)`.
    f: Vec<f64>,
    /// `df/dt (t_i) = q W̃'(q)`, exact.
    df: Vec<f64>,
}

/// A value table of `W̃(q)` in `t = ln q` over `[Q_MIN, 1]`: nodes hold the
/// value (closed form or quadrature) and the exact `dW̃/dt`.
#[derive(Clone, Debug)]
pub struct Tabulated {
    segments: Vec<Segment>,
}

impl Tabulated {
    /// Tabulates `f` on `[ln Q_MIN, 0]`, with a node at each `ln b` of `breaks`.
    /// `dfdt(q) = q W̃'(q)`. `exact(q)`: the closed form, when there is one;
    /// otherwise `cell(t_a, t_b) = f(t_a) − f(t_b)` by quadrature, summed from `q = 1`.
    fn build(
        breaks: &[f64],
        dfdt: &dyn Fn(f64) -> f64,
        exact: Option<&dyn Fn(f64) -> f64>,
        cell: &dyn Fn(f64, f64) -> f64,
    ) -> Tabulated {
        let mut edges = vec![Q_MIN.ln(), Q_FINE.ln(), 0.0];
        let inner = breaks.iter().filter(|&&b| b > Q_MIN && b < 1.0 && b != Q_FINE);
        edges.extend(inner.map(|b| b.ln()));
        edges.sort_by(f64::total_cmp);
        let mut segments = Vec::with_capacity(edges.len() - 1);
        let mut upper = 0.0; // f at the top of the segment being built (f(q = 1) = 0)
        for e in edges.windows(2).rev() {
            let step = if e[0] >= Q_FINE.ln() { DT_FINE } else { DT_COARSE };
            let n = ((e[1] - e[0]) / step).ceil().max(1.0) as usize;
            let dt = (e[1] - e[0]) / n as f64;
            let ts: Vec<f64> = (0..=n).map(|i| e[0] + dt * i as f64).collect();
            let mut f = vec![0.0; n + 1];
            f[n] = upper;
            for i in (0..n).rev() {
                f[i] = match exact {
                    Some(g) => g(ts[i].exp()),
                    None => f[i + 1] + cell(ts[i], ts[i + 1]),
                };
            }
            if let Some(g) = exact {
                f[n] = g(ts[n].exp());
            }
            upper = f[0];
            let df = ts.iter().map(|t| dfdt(t.exp())).collect();
            segments.push(Segment { t0: e[0], dt, f, df });
        }
        segments.reverse();
        Tabulated { segments }
    }

    /// Cubic Hermite interpolation for `Q_MIN ≤ q ≤ 1`.
    fn interpolate(&self, q: f64) -> f64 {
        let t = q.ln();
        let seg = self
            .segments
            .iter()
            .find(|s| t <= s.t0 + s.dt * (s.f.len() - 1) as f64)
            .unwrap_or(&self.segments[self.segments.len() - 1]);
        let n = seg.f.len() - 1;
        let x = ((t - seg.t0) / seg.dt).max(0.0);
        let i = (x.floor() as usize).min(n - 1);
        let s = x - i as f64;
        let (h00, h10) = ((1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s), s * (1.0 - s) * (1.0 - s));
        let (h01, h11) = (s * s * (3.0 - 2.0 * s), s * s * (s - 1.0));
        h00 * seg.f[i] + h10 * seg.dt * seg.df[i] + h01 * seg.f[i + 1] + h11 * seg.dt * seg.df[i + 1]
    }

    /// The table's nodes `(q_i, W̃(q_i))` (for tests and plots).
    pub fn nodes(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.segments.iter().flat_map(|s| {
            s.f.iter()
                .enumerate()
                .map(move |(i, &f)| ((s.t0 + s.dt * i as f64).exp(), f))
        })
    }
}

/// `w` below `Q_MIN`, matched in value and slope at `Q_MIN`: `a/q + b` for a
/// singular weight (exact for Koshizuka's), `a + b q` for a finite one (error
/// `O(w'' Q_MIN²)`). Returns `(a, b)`.
fn near_zero_model(w: &dyn Weight) -> (f64, f64) {
    let (w0, w1) = (w.w(Q_MIN), w.dw(Q_MIN));
    if w.singular_at_zero() {
        let a = -w1 * Q_MIN * Q_MIN;
        (a, w0 - a / Q_MIN)
    } else {
        (w0 - w1 * Q_MIN, w1)
    }
}

/// `W̃_Σ = w / A_0` (eq. 34): the density kernel.
pub struct SigmaKernel<'w> {
    weight: &'w dyn Weight,
    dim: Dim,
    a0: f64,
    name: String,
}

/// `W̃_∇(q) = (d/A_0) ∫_q^1 w(s)/s ds` (eq. 24, `C_1` from `W̃_∇(1) = 0`),
/// `W̃_∇' = −(d/A_0) w/q`. Singular at 0 whenever `w(0) ≠ 0` (like `−ln q`,
/// or `1/q` for Koshizuka), yet integrable.
pub struct GradKernel<'w> {
    weight: &'w dyn Weight,
    dim: Dim,
    /// `d / A_0`.
    c: f64,
    table: Tabulated,
    name: String,
}

/// `W̃_Δ(q) = (d/A_2) ∫_q^1 s w(s) ds` (eq. 25, `C_2` from `W̃_Δ(1) = 0`),
/// `W̃_Δ' = −(d/A_2) q w`. Finite at 0 for the weights here.
pub struct LapKernel<'w> {
    weight: &'w dyn Weight,
    dim: Dim,
    /// `d / A_2`.
    c: f64,
    table: Tabulated,
    name: String,
}

/// The three SPH kernels of an MPS weight (paper §6.4), in dimension `dim`.
pub struct DerivedKernels<'w> {
    pub sigma: SigmaKernel<'w>,
    pub grad: GradKernel<'w>,
    pub lap: LapKernel<'w>,
}

impl<'w> DerivedKernels<'w> {
    /// Builds `W̃_Σ`, `W̃_∇`, `W̃_Δ` of `weight` and tabulates the values of
    /// the last two (closed form at the nodes when `weight` has one, else
    /// adaptive quadrature cell by cell).
    pub fn new(weight: &'w dyn Weight, dim: Dim) -> DerivedKernels<'w> {
        let d = dim.df();
        let (a0, a2) = (weight.a0(dim), weight.a2(dim));
        let (cg, cl) = (d / a0, d / a2);
        let bp = weight.breakpoints();
        let w = |q: f64| weight.w(q);

        let grad_exact = |q: f64| cg * weight.grad_integral(q).unwrap_or(f64::NAN);
        let has_g = weight.grad_integral(0.5).is_some();
        // ∫_{q_a}^{q_b} w(s)/s ds = ∫_{t_a}^{t_b} w(e^t) dt.
        let grad_cell = |ta: f64, tb: f64| cg * integrate(&|t: f64| w(t.exp()), ta, tb);
        let grad_table = Tabulated::build(
            bp,
            &|q| -cg * w(q),
            has_g.then_some(&grad_exact as &dyn Fn(f64) -> f64),
            &grad_cell,
        );

        let lap_exact = |q: f64| cl * weight.lap_integral(q).unwrap_or(f64::NAN);
        let has_l = weight.lap_integral(0.5).is_some();
        // ∫_{q_a}^{q_b} s w(s) ds = ∫_{t_a}^{t_b} e^(2t) w(e^t) dt.
        let lap_cell = |ta: f64, tb: f64| cl * integrate(&|t: f64| (2.0 * t).exp() * w(t.exp()), ta, tb);
        let lap_table = Tabulated::build(
            bp,
            &|q| -cl * q * q * w(q),
            has_l.then_some(&lap_exact as &dyn Fn(f64) -> f64),
            &lap_cell,
        );

        let n = weight.name();
        DerivedKernels {
            sigma: SigmaKernel {
                weight,
                dim,
                a0,
                name: format!("W_sigma({n})"),
            },
            grad: GradKernel {
                weight,
                dim,
                c: cg,
                table: grad_table,
                name: format!("W_grad({n})"),
            },
            lap: LapKernel {
                weight,
                dim,
                c: cl,
                table: lap_table,
                name: format!("W_lap({n})"),
            },
        }
    }
}

impl Kernel for SigmaKernel<'_> {
    fn name(&self) -> &str {
        &self.name
    }
    /// `W̃_Σ = w/A_0` (eq. 34).
    fn value(&self, q: f64) -> f64 {
        self.weight.w(q) / self.a0
    }
    fn derivative(&self, q: f64) -> f64 {
        self.weight.dw(q) / self.a0
    }
    fn dim(&self) -> Dim {
        self.dim
    }
    fn breakpoints(&self) -> &[f64] {
        self.weight.breakpoints()
    }
}

impl GradKernel<'_> {
    /// The value table (for tests and plots).
    pub fn table(&self) -> &Tabulated {
        &self.table
    }
}

impl Kernel for GradKernel<'_> {
    fn name(&self) -> &str {
        &self.name
    }
    /// Hermite table on `[Q_MIN, 1)`. Below `Q_MIN`: the closed form when the
    /// weight has one, else `W̃_∇(Q_MIN) + (d/A_0) ∫_q^Q_MIN w̄(s)/s ds` with
    /// the model `w̄` of `near_zero_model`; `+∞` at 0 unless `w(0) = 0`
    /// (then `W̃_∇(Q_MIN)`).
    fn value(&self, q: f64) -> f64 {
        if q >= 1.0 {
            0.0
        } else if q >= Q_MIN {
            self.table.interpolate(q)
        } else if let Some(g) = self.weight.grad_integral(q).filter(|_| q > 0.0) {
            self.c * g
        } else if q == 0.0 {
            if self.weight.singular_at_zero() || self.weight.w(0.0) != 0.0 {
                f64::INFINITY
            } else {
                self.table.interpolate(Q_MIN) // w(0) = 0: error O(w(Q_MIN))
            }
        } else {
            let (a, b) = near_zero_model(self.weight);
            let tail = if self.weight.singular_at_zero() {
                a * (1.0 / q - 1.0 / Q_MIN) + b * (Q_MIN / q).ln()
            } else {
                a * (Q_MIN / q).ln() + b * (Q_MIN - q)
            };
            self.table.interpolate(Q_MIN) + self.c * tail
        }
    }
    /// `W̃_∇' = −(d/A_0) w(q)/q` (from eq. 24), exact.
    fn derivative(&self, q: f64) -> f64 {
        -self.c * self.weight.w(q) / q
    }
    fn derivative_over_q(&self, q: f64) -> f64 {
        -self.c * self.weight.w(q) / (q * q)
    }
    fn second_derivative(&self, q: f64) -> f64 {
        -self.c * (self.weight.dw(q) - self.weight.w(q) / q) / q
    }
    fn dim(&self) -> Dim {
        self.dim
    }
    fn breakpoints(&self) -> &[f64] {
        self.weight.breakpoints()
    }
}

impl LapKernel<'_> {
    /// The value table (for tests and plots).
    pub fn table(&self) -> &Tabulated {
        &self.table
    }
}

impl Kernel for LapKernel<'_> {
    fn name(&self) -> &str {
        &self.name
    }
    /// Hermite table on `[Q_MIN, 1)`. Below `Q_MIN`: the closed form when the
    /// weight has one, else `W̃_Δ(Q_MIN) + (d/A_2) ∫_q^Q_MIN s w̄(s) ds`
    /// (`near_zero_model`).
    fn value(&self, q: f64) -> f64 {
        if q >= 1.0 {
            0.0
        } else if q >= Q_MIN {
            self.table.interpolate(q)
        } else if let Some(l) = self.weight.lap_integral(q).filter(|_| q > 0.0) {
            self.c * l
        } else {
            let (a, b) = near_zero_model(self.weight);
            let tail = if self.weight.singular_at_zero() {
                a * (Q_MIN - q) + b * 0.5 * (Q_MIN * Q_MIN - q * q)
            } else {
                a * 0.5 * (Q_MIN * Q_MIN - q * q) + b * (Q_MIN.powi(3) - q.powi(3)) / 3.0
            };
            self.table.interpolate(Q_MIN) + self.c * tail
        }
    }
    /// `W̃_Δ' = −(d/A_2) q w(q)` (from eq. 25), exact.
    fn derivative(&self, q: f64) -> f64 {
        -self.c * q * self.weight.w(q)
    }
    fn derivative_over_q(&self, q: f64) -> f64 {
        -self.c * self.weight.w(q)
    }
    fn second_derivative(&self, q: f64) -> f64 {
        -self.c * (self.weight.w(q) + q * self.weight.dw(q))
    }
    fn dim(&self) -> Dim {
        self.dim
    }
    fn breakpoints(&self) -> &[f64] {
        self.weight.breakpoints()
    }
}

/// Which MPS weight of a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FromKernel {
    /// `w^∇ = −(q/d) W̃'` (eq. 28).
    Grad,
    /// `w^Δ = −(d/q) W̃'` (eq. 29).
    Lap,
    /// `w^Σ = W̃`, the number-density weight whose `W_Σ` (eq. 34) is the kernel itself.
    Value,
}

/// An MPS weight built from an SPH kernel (eqs. 28–29, or the kernel itself
/// for the number density), with its moments computed once by quadrature.
/// For a normalised kernel, integration by parts gives `A_0(w^∇) = 1` and
/// `A_2(w^Δ) = d²` in the kernel's dimension. `K` is a borrowed or a shared
/// kernel (`&dyn Kernel`, `Arc<dyn Kernel>`).
pub struct KernelWeight<K> {
    kernel: K,
    kind: FromKernel,
    /// `[A_0(2D), A_0(3D), A_2(2D), A_2(3D)]`.
    moments: [f64; 4],
    /// The kernel's breakpoints, copied (the weight is not smooth there either).
    breaks: Vec<f64>,
    /// `d`, the kernel's dimension (asked once, not at every `w`).
    d: f64,
}

/// `w^∇(q) = −(q/d) W̃'(q)` (eq. 28), `d` the kernel's dimension.
pub fn w_grad(kernel: &dyn Kernel) -> KernelWeight<&dyn Kernel> {
    KernelWeight::new(kernel, FromKernel::Grad)
}

/// `w^Δ(q) = −(d/q) W̃'(q)` (eq. 29), `d` the kernel's dimension.
pub fn w_lap(kernel: &dyn Kernel) -> KernelWeight<&dyn Kernel> {
    KernelWeight::new(kernel, FromKernel::Lap)
}

impl<K, T> KernelWeight<K>
where
    K: std::ops::Deref<Target = T>,
    T: Kernel + ?Sized,
{
    pub fn new(kernel: K, kind: FromKernel) -> KernelWeight<K> {
        let breaks = kernel.breakpoints().to_vec();
        let d = kernel.dim().df();
        let mut kw = KernelWeight {
            kernel,
            kind,
            moments: [0.0; 4],
            breaks,
            d,
        };
        let bp = kw.breaks.clone();
        let moment = |dim: Dim, n: i32| {
            let f = |q: f64| kw.w_inside(q) * q.powi(n);
            dim.sphere_measure() * super::quadrature::integrate_pieces(&f, 0.0, 1.0, &bp)
        };
        let m = [
            moment(Dim::Two, 1),
            moment(Dim::Three, 2),
            moment(Dim::Two, 3),
            moment(Dim::Three, 4),
        ];
        kw.moments = m;
        kw
    }
    fn d(&self) -> f64 {
        self.d
    }
    fn w_inside(&self, q: f64) -> f64 {
        match self.kind {
            FromKernel::Grad => -(q * q / self.d()) * self.kernel.derivative_over_q(q),
            FromKernel::Lap => -self.d() * self.kernel.derivative_over_q(q),
            FromKernel::Value => self.kernel.value(q),
        }
    }
}

impl<K, T> Weight for KernelWeight<K>
where
    K: std::ops::Deref<Target = T> + Send + Sync,
    T: Kernel + ?Sized,
{
    fn name(&self) -> &'static str {
        match self.kind {
            FromKernel::Grad => "w_grad",
            FromKernel::Lap => "w_lap",
            FromKernel::Value => "w_sigma",
        }
    }
    fn w(&self, q: f64) -> f64 {
        if q >= 1.0 {
            return 0.0;
        }
        self.w_inside(q)
    }
    fn w_batch(&self, q: &[f64], out: &mut [f64]) {
        // The kernel in one call a batch; `q ≥ 1` asked at 0 (inside every
        // kernel's domain, a table's too) and answered 0, as `w` does. Each
        // value is `w`'s, to the bit.
        let d = self.d;
        for (q, out) in q.chunks(BATCH).zip(out.chunks_mut(BATCH)) {
            let mut at = [0.0; BATCH];
            for (a, &q) in at.iter_mut().zip(q) {
                *a = if q >= 1.0 { 0.0 } else { q };
            }
            let at = &at[..q.len()];
            match self.kind {
                FromKernel::Value => self.kernel.value_batch(at, out),
                _ => self.kernel.derivative_over_q_batch(at, out),
            }
            for (o, &q) in out.iter_mut().zip(q) {
                *o = if q >= 1.0 {
                    0.0
                } else {
                    match self.kind {
                        FromKernel::Grad => -(q * q / d) * *o,
                        FromKernel::Lap => -d * *o,
                        FromKernel::Value => *o,
                    }
                };
            }
        }
    }
    fn dw(&self, q: f64) -> f64 {
        if q >= 1.0 {
            return 0.0;
        }
        let (k1, k2) = (self.kernel.derivative(q), self.kernel.second_derivative(q));
        match self.kind {
            FromKernel::Grad => -(k1 + q * k2) / self.d(),
            // Loses accuracy as q → 0 (cancellation of W̃'' and W̃'/q).
            FromKernel::Lap => -self.d() * (k2 - self.kernel.derivative_over_q(q)) / q.max(f64::MIN_POSITIVE),
            FromKernel::Value => k1,
        }
    }
    fn singular_at_zero(&self) -> bool {
        false
    }
    fn a0(&self, dim: Dim) -> f64 {
        self.moments[if dim == Dim::Two { 0 } else { 1 }]
    }
    fn a2(&self, dim: Dim) -> f64 {
        self.moments[if dim == Dim::Two { 2 } else { 3 }]
    }
    fn breakpoints(&self) -> &[f64] {
        &self.breaks
    }
}

#[cfg(test)]
#[path = "derived_tests.rs"]
mod tests;
