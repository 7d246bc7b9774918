//! Body-force channel flow against the Morris et al. (1997) series
//! (`reference::poiseuille`): centre-line velocity and profile error.

use super::{CaseMetrics, Sample, Tally};
use crate::particles::{Kind, Particles};
use crate::reference::poiseuille::Poiseuille;

pub struct Metrics {
    exact: Poiseuille,
    l0: f64,
}

impl Metrics {
    pub fn new(f: f64, nu: f64, l: f64, l0: f64) -> Metrics {
        Metrics {
            exact: Poiseuille { f, nu, l },
            l0,
        }
    }
    /// `[n, Σu_x]` over the fluid particles within l0 of the centre line.
    /// `[n, Σ u_x]` over the first `owned` particles of `s`.
    fn centreline_sums(&self, s: &Particles, owned: usize) -> [f64; 2] {
        let c = 0.5 * self.exact.l;
        let (mut n, mut sum) = (0.0, 0.0);
        for i in (0..owned).filter(|&i| s.kind[i] == Kind::Fluid && (s.x[i].y - c).abs() < self.l0) {
            n += 1.0;
            sum += s.u[i].x;
        }
        [n, sum]
    }
    /// Mean x-velocity of the fluid particles within l0 of the centre line.
    fn centreline(&self, s: &Particles) -> f64 {
        mean(&self.centreline_sums(s, s.len()))
    }
    /// max |u − u_exact(y, t)| / u0 over the fluid.
    fn profile_error(&self, t: f64, s: &Particles) -> f64 {
        (0..s.len())
            .filter(|&i| s.kind[i] == Kind::Fluid)
            .map(|i| (s.u[i].x - self.exact.velocity(s.x[i].y, t)).abs())
            .fold(0.0, f64::max)
            / self.exact.u0()
    }
}

/// `Σ / n` of `[n, Σ]` (0 for no particle).
fn mean(&[n, sum]: &[f64; 2]) -> f64 {
    sum / n.max(1.0)
}

impl CaseMetrics for Metrics {
    fn tally(&self, _t: f64, s: &Particles, owned: usize) -> Option<Tally> {
        Some(Tally {
            sums: self.centreline_sums(s, owned).to_vec(),
            maxima: Vec::new(),
        })
    }
    fn sample(&mut self, _t: f64, _on: Sample<'_>) {}
    fn summary(&self, t: f64, s: &Particles) -> serde_json::Value {
        let uc = self.centreline(s);
        let exact = self.exact.centreline(t);
        serde_json::json!({
            "centreline_velocity_error": (uc - exact).abs() / exact,
            "centreline_velocity": uc,
            "centreline_velocity_exact": exact,
            "steady_centreline_velocity": self.exact.u0(),
            "profile_linf_error": self.profile_error(t, s),
        })
    }
    fn columns(&self) -> Vec<String> {
        ["centreline_u", "centreline_u_exact"].map(String::from).to_vec()
    }
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64> {
        let sums = self.totals(t, on).sums;
        let centre = <[f64; 2]>::try_from(&sums[..]).map_or(f64::NAN, |s| mean(&s));
        vec![centre, self.exact.centreline(t)]
    }
}
