//! Closed tank (pure-Neumann PPE): the pressure must be hydrostatic up to a
//! constant, `dp/dy = −ρ g`; the mean pressure must not drift.

use super::{pressure_line, CaseMetrics};
use crate::particles::{Kind, Particles};

pub struct Metrics {
    rho_g: f64,
    height: f64,
    mean: Vec<(f64, f64)>,
}

impl Metrics {
    pub fn new(rho: f64, g: f64, height: f64) -> Metrics {
        Metrics {
            rho_g: rho * g,
            height,
            mean: Vec::new(),
        }
    }
    fn mean_pressure(s: &Particles) -> f64 {
        let p: Vec<f64> = (0..s.len())
            .filter(|&i| s.kind[i] == Kind::Fluid)
            .map(|i| s.p[i])
            .collect();
        p.iter().sum::<f64>() / p.len().max(1) as f64
    }
}

impl CaseMetrics for Metrics {
    fn sample(&mut self, t: f64, s: &Particles) {
        if t > 0.0 {
            self.mean.push((t, Self::mean_pressure(s)));
        }
    }
    fn summary(&self, _t: f64, s: &Particles) -> serde_json::Value {
        let fit = pressure_line(s, 1, |_| true);
        let scale = self.rho_g * self.height;
        // Drift: the largest change of the mean pressure from its first sample,
        // over the whole run (a drift that comes back is still a drift).
        let drift = match self.mean.first() {
            Some(&(_, a)) => self.mean.iter().map(|m| (m.1 - a).abs()).fold(0.0, f64::max) / scale,
            None => f64::NAN,
        };
        serde_json::json!({
            "pressure_gradient_error": fit.map(|f| (f.1 + self.rho_g).abs() / self.rho_g),
            "pressure_gradient": fit.map(|f| f.1),
            "pressure_gradient_exact": -self.rho_g,
            "mean_pressure_drift": drift,
        })
    }
    fn columns(&self) -> Vec<String> {
        ["mean_pressure", "pressure_gradient"].map(String::from).to_vec()
    }
    fn row(&self, _t: f64, s: &Particles) -> Vec<f64> {
        vec![
            Self::mean_pressure(s),
            pressure_line(s, 1, |_| true).map_or(f64::NAN, |f| f.1),
        ]
    }
}
