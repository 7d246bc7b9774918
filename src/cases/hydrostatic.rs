//! Tank at rest against `p = ρ g (H − y)` (`z` in 3D) (`reference::hydrostatic`): the
//! bottom pressure from a line fitted through the pressures of the central
//! half of the tank, averaged over the second half of the run, and the pressure noise (temporal standard deviation of
//! the bottom pressure over the second half of the run).

use super::{line_fit, line_sums, CaseMetrics, Sample, Tally};
use crate::particles::{Kind, Particles};
use crate::reference::hydrostatic::Hydrostatic;

pub struct Metrics {
    exact: Hydrostatic,
    /// The tank's inside along x and (3D) y.
    width: [f64; 2],
    /// The vertical axis: y in 2D, z in 3D.
    up: usize,
    l0: f64,
    /// (t, fitted bottom pressure).
    bottom: Vec<(f64, f64)>,
}

impl Metrics {
    pub fn new(rho: f64, g: f64, depth: f64, width: [f64; 2], d: usize, l0: f64) -> Metrics {
        Metrics {
            exact: Hydrostatic { rho, g, depth },
            width,
            up: d - 1,
            l0,
            bottom: Vec::new(),
        }
    }
    /// The sums of the line fitted through the pressures of the central half
    /// of each horizontal axis, away from the surface.
    /// The line sums of the first `owned` particles of `s`.
    fn sums(&self, s: &Particles, owned: usize) -> [f64; 5] {
        let (w, h, l0, up) = (self.width, self.exact.depth, self.l0, self.up);
        let central = |i: usize| (0..up).all(|k| (s.x[i][k] - 0.5 * w[k]).abs() < 0.25 * w[k]);
        line_sums(s, up, |i| i < owned && central(i) && s.x[i][up] < h - 3.0 * l0)
    }
    /// Fitted (bottom pressure, gradient).
    fn fit(&self, s: &Particles) -> Option<(f64, f64)> {
        line_fit(&self.sums(s, s.len()))
    }
}

impl CaseMetrics for Metrics {
    fn tally(&self, _t: f64, s: &Particles, owned: usize) -> Option<Tally> {
        Some(Tally {
            sums: self.sums(s, owned).to_vec(),
            maxima: Vec::new(),
        })
    }
    fn sample(&mut self, t: f64, on: Sample<'_>) {
        if let Some((a, _)) = line_fit(&self.totals(t, on).sums) {
            self.bottom.push((t, a));
        }
    }
    fn summary(&self, t: f64, s: &Particles) -> serde_json::Value {
        let fit = self.fit(s);
        let scale = self.exact.scale();
        let p_bottom = fit.map(|f| f.0);
        // The headline: the bottom pressure averaged over the second half of
        // the run (after the start-up transient); the noise about that mean is reported apart.
        let late: Vec<f64> = self
            .bottom
            .iter()
            .filter(|(tt, _)| *tt >= 0.5 * t)
            .map(|b| b.1)
            .collect();
        let p_mean = (!late.is_empty()).then(|| late.iter().sum::<f64>() / late.len() as f64);
        let noise = self.exact.pressure_noise_in_window(&self.bottom, 0.5 * t, t);
        let leaked = (0..s.len())
            .filter(|&i| {
                s.kind[i] == Kind::Fluid
                    && ((0..self.up).any(|k| s.x[i][k] < 0.0 || s.x[i][k] > self.width[k]) || s.x[i][self.up] < 0.0)
            })
            .count();
        serde_json::json!({
            "mean_bottom_pressure_error": p_mean.map(|p| self.exact.bottom_pressure_error(p)),
            "mean_bottom_pressure": p_mean,
            "bottom_pressure_error_last": p_bottom.map(|p| self.exact.bottom_pressure_error(p)),
            "bottom_pressure_last": p_bottom,
            "bottom_pressure_exact": scale,
            "pressure_gradient_error": fit.map(|f| (f.1 + self.exact.rho * self.exact.g).abs() / (self.exact.rho * self.exact.g)),
            "pressure_noise": noise,
            "particles_outside_tank": leaked,
        })
    }
    fn columns(&self) -> Vec<String> {
        ["bottom_pressure", "bottom_pressure_exact"].map(String::from).to_vec()
    }
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64> {
        let fit = line_fit(&self.totals(t, on).sums);
        vec![fit.map_or(f64::NAN, |f| f.0), self.exact.scale()]
    }
}
