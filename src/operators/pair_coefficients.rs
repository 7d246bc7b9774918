//! Operators as pair coefficients. Every method here is a pair of radial
//! functions `g(r)`, `l(r)` and a per-particle factor `s_j`, giving
//!
//! - `G_ij = g(r_ij) s_j`: `⟨∇φ⟩_i = Σ_j G_ij (φ_j − φ_i)(x_j − x_i)`,
//!   `⟨∇·u⟩_i = Σ_j G_ij (u_j − u_i)·(x_j − x_i)`;
//! - `L_ij = l(r_ij) s_j`: `⟨∇²φ⟩_i = Σ_j L_ij (φ_j − φ_i)`.
//!
//! MPS has `s_j = 1` (Koshizuka & Oka 1996), ISPH `s_j = V_j` (docs/MATH.md).
//! The same numbers serve the explicit loops of `apply` and the assembly
//! of the pressure Poisson matrix.

use crate::neighbours::Pair;

/// The coefficients of one discretisation of `∇`, `∇·` and `∇²`.
pub trait PairCoefficients: Sync {
    /// `g(r)`, zero for `r ≥ grad_radius`.
    fn grad_radial(&self, r: f64) -> f64;
    /// `l(r)`, zero for `r ≥ lap_radius`.
    fn lap_radial(&self, r: f64) -> f64;
    /// `s_j`: 1 in MPS, the particle volume `V_j = m_j/ρ_j` in ISPH.
    fn factor(&self, j: usize) -> f64;
    /// `s`, when `factor` is the same for every particle (MPS: 1; uniform
    /// ISPH volumes): a loop then multiplies by it, not asking per pair.
    fn constant_factor(&self) -> Option<f64> {
        None
    }
    /// `g(r)` of each of `r` into `out` (as long), in one call: the loops of
    /// the pair operators call through `dyn PairCoefficients`, and a call
    /// per pair (with the weight's and kernel's behind it) is not inlined.
    /// Each value is `grad_radial`'s, to the bit.
    fn grad_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        for (o, &r) in out.iter_mut().zip(r) {
            *o = self.grad_radial(r);
        }
    }
    /// `l(r)` of each of `r` into `out`, as [`PairCoefficients::grad_radial_batch`].
    fn lap_radial_batch(&self, r: &[f64], out: &mut [f64]) {
        for (o, &r) in out.iter_mut().zip(r) {
            *o = self.lap_radial(r);
        }
    }
    /// Support of `g`.
    fn grad_radius(&self) -> f64;
    /// Support of `l`.
    fn lap_radius(&self) -> f64;
    /// The radius the neighbour search must use: the larger support.
    fn radius(&self) -> f64 {
        self.grad_radius().max(self.lap_radius())
    }
    /// `G_ij`.
    fn grad(&self, r: f64, j: usize) -> f64 {
        self.grad_radial(r) * self.factor(j)
    }
    /// `L_ij`.
    fn lap(&self, r: f64, j: usize) -> f64 {
        self.lap_radial(r) * self.factor(j)
    }
}

/// `s_j` of `c`, asked of `c` once when it is one number for every
/// particle ([`PairCoefficients::constant_factor`]), else per particle.
pub struct Factors<'a, C: ?Sized> {
    c: &'a C,
    constant: Option<f64>,
}

impl<'a, C: PairCoefficients + ?Sized> Factors<'a, C> {
    pub fn of(c: &'a C) -> Factors<'a, C> {
        Factors {
            c,
            constant: c.constant_factor(),
        }
    }

    /// `s_j`, the value `c.factor(j)` gives.
    #[inline]
    pub fn get(&self, j: usize) -> f64 {
        match self.constant {
            Some(s) => s,
            None => self.c.factor(j),
        }
    }
}

/// `(L_ij, L_ji)` of each pair, the off-diagonal entries of rows `i` and `j`
/// of the Laplacian matrix (the diagonal of row `i` is `−Σ_j L_ij`).
pub fn laplacian_entries<'a, C: PairCoefficients + ?Sized>(
    pairs: &'a [Pair],
    c: &'a C,
) -> impl Iterator<Item = (&'a Pair, f64, f64)> + 'a {
    pairs.iter().map(move |p| {
        let l = c.lap_radial(p.r());
        (p, l * c.factor(p.j as usize), l * c.factor(p.i as usize))
    })
}
