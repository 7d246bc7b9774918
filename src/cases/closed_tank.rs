//! Closed tank (pure-Neumann PPE): the pressure must be hydrostatic up to a
//! constant, `dp/dy = −ρ g`; the mean pressure must not drift.

use super::{line_fit, line_sums, pressure_line, CaseMetrics, Sample, Tally};
use crate::particles::Particles;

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
}

/// The mean fluid pressure `Σp / n` of line sums `[n, Σy, Σp, Σy², Σyp]`.
fn mean_pressure(sums: &[f64]) -> f64 {
    sums[2] / sums[0].max(1.0)
}

impl CaseMetrics for Metrics {
    fn tally(&self, _t: f64, s: &Particles, owned: usize) -> Option<Tally> {
        Some(Tally {
            sums: line_sums(s, 1, |i| i < owned).to_vec(),
            maxima: Vec::new(),
        })
    }
    fn sample(&mut self, t: f64, on: Sample<'_>) {
        if t > 0.0 {
            let sums = self.totals(t, on).sums;
            self.mean.push((t, mean_pressure(&sums)));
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
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64> {
        let sums = self.totals(t, on).sums;
        vec![mean_pressure(&sums), line_fit(&sums).map_or(f64::NAN, |f| f.1)]
    }
}
