//! Body-force channel flow against the Morris et al. (1997) series
//! (`reference::poiseuille`): centre-line velocity and profile error.

use super::CaseMetrics;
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
    /// Mean x-velocity of the fluid particles within l0 of the centre line.
    fn centreline(&self, s: &Particles) -> f64 {
        let c = 0.5 * self.exact.l;
        let v: Vec<f64> = (0..s.len())
            .filter(|&i| s.kind[i] == Kind::Fluid && (s.x[i].y - c).abs() < self.l0)
            .map(|i| s.u[i].x)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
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

impl CaseMetrics for Metrics {
    fn sample(&mut self, _t: f64, _s: &Particles) {}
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
    fn row(&self, t: f64, s: &Particles) -> Vec<f64> {
        vec![self.centreline(s), self.exact.centreline(t)]
    }
}
