//! Taylor–Green vortex (periodic unit box) against the analytic solution,
//! with PySPH's metrics (`reference::taylor_green`).

use super::{CaseMetrics, Sample, Tally};
use crate::particles::{Kind, Particles};
use crate::reference::taylor_green::{fit_decay_rate, DecayQuantity, TaylorGreen};

pub struct Metrics {
    exact: TaylorGreen,
    /// (t, max |u|) for the fitted decay rate.
    umax: Vec<(f64, f64)>,
}

impl Metrics {
    pub fn new(u0: f64, nu: f64, rho: f64) -> Metrics {
        Metrics {
            exact: TaylorGreen::from_reynolds(u0, 1.0, rho, u0 / nu),
            umax: Vec::new(),
        }
    }
}

impl CaseMetrics for Metrics {
    /// Sums `[n, Σ| |u| − |u_e| |, Σ|u_e|]` over the fluid (the L1 speed error
    /// of [`TaylorGreen::velocity_errors`], in its order) and the largest speed.
    fn tally(&self, t: f64, s: &Particles, owned: usize) -> Option<Tally> {
        let (mut n, mut sum_mag_diff, mut sum_exact) = (0.0, 0.0, 0.0);
        for i in (0..owned).filter(|&i| s.kind[i] == Kind::Fluid) {
            let (x, u) = (s.x[i], s.u[i]);
            let (_, mag_diff, speed_e) = self.exact.speed_error(t, [x.x, x.y], [u.x, u.y]);
            sum_mag_diff += mag_diff;
            sum_exact += speed_e;
            n += 1.0;
        }
        Some(Tally {
            sums: vec![n, sum_mag_diff, sum_exact],
            maxima: vec![crate::solver::fluid_speed_max(&s.u[..owned], &s.kind[..owned])],
        })
    }
    fn sample(&mut self, t: f64, on: Sample<'_>) {
        self.umax.push((t, self.totals(t, on).maxima[0]));
    }
    fn summary(&self, t: f64, s: &Particles) -> serde_json::Value {
        // The fluid particles as they are: no copy (at 10⁶ particles a copy
        // of them was the run's peak memory, 48 bytes a particle).
        let fluid = || (0..s.len()).filter(|&i| s.kind[i] == Kind::Fluid);
        let xy = |i: usize| [s.x[i].x, s.x[i].y];
        let e = self
            .exact
            .velocity_errors_of(t, fluid().map(|i| (xy(i), [s.u[i].x, s.u[i].y])));
        let rate = fit_decay_rate(&self.umax, DecayQuantity::MaxSpeed);
        // Pressure up to a constant: compare after removing the mean.
        let mean = fluid().map(|i| s.p[i]).sum::<f64>() / fluid().count().max(1) as f64;
        let p_err = self
            .exact
            .pressure_l1_error_of(t, fluid().map(|i| (xy(i), s.p[i] - mean)));
        let b = self.exact.decay_rate();
        serde_json::json!({
            "l1_speed_error": e.map(|e| e.l1_magnitude),
            "l1_velocity_error": e.map(|e| e.l1_vector),
            "linf_max_speed_error": e.map(|e| e.linf_max_speed),
            "linf_velocity_error": e.map(|e| e.linf_vector),
            "l1_pressure_error": p_err,
            "decay_rate": rate,
            "decay_rate_exact": b,
            "decay_rate_error": rate.map(|r| (r - b).abs() / b.abs()),
        })
    }
    fn columns(&self) -> Vec<String> {
        ["max_speed", "max_speed_exact", "l1_speed_error"]
            .map(String::from)
            .to_vec()
    }
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64> {
        let x = self.totals(t, on);
        let [n, sum_mag_diff, sum_exact] = x.sums[..] else {
            return vec![f64::NAN; 3];
        };
        let e = if n > 0.0 {
            TaylorGreen::l1_speed_error(n, sum_mag_diff, sum_exact)
        } else {
            f64::NAN
        };
        vec![x.maxima[0], self.exact.max_speed(t), e]
    }
}
