//! 2D Taylor–Green vortex in a periodic box, exactly as pypr/pysph `examples/taylor_green.py` codes it
//! (`exact_solution`, `post_process`); data: `cases/reference/taylor_green_2d_Re100_analytic.csv`.
//!
//! With `k = 2π/L` and `b = −2νk² = −8π²ν/L²` (PySPH, `U = L = 1`: `b = −8π²/Re`):
//! `u = −U e^{bt} cos(kx) sin(ky)`, `v = U e^{bt} sin(kx) cos(ky)`,
//! `p = −(ρU²/4) e^{2bt} (cos 2kx + cos 2ky)`.

use std::f64::consts::PI;

/// The embedded reference table.
pub const CSV: &str = include_str!("../../cases/reference/taylor_green_2d_Re100_analytic.csv");

/// Flow parameters: speed scale `u`, box side `l` (the box is `[0, l]²`), viscosity `nu`, density `rho`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaylorGreen {
    pub u: f64,
    pub l: f64,
    pub nu: f64,
    pub rho: f64,
}

impl TaylorGreen {
    /// PySPH's default case: `U = L = ρ = 1`, `Re = 100` (`ν = 0.01`), as in the reference CSV.
    pub fn pysph_re100() -> Self {
        Self::from_reynolds(1.0, 1.0, 1.0, 100.0)
    }

    /// The case with `ν = U L / Re`.
    pub fn from_reynolds(u: f64, l: f64, rho: f64, re: f64) -> Self {
        TaylorGreen {
            u,
            l,
            nu: u * l / re,
            rho,
        }
    }

    pub fn reynolds(&self) -> f64 {
        self.u * self.l / self.nu
    }

    fn k(&self) -> f64 {
        2.0 * PI / self.l
    }

    /// Velocity decay rate `b = −8π²ν/L²` [1/s]; `−8π²/Re` in units of `U/L`.
    pub fn decay_rate(&self) -> f64 {
        -8.0 * PI * PI * self.nu / (self.l * self.l)
    }

    /// `U e^{bt}`: the maximum speed at time `t`.
    pub fn max_speed(&self, t: f64) -> f64 {
        self.u * (self.decay_rate() * t).exp()
    }

    /// Velocity `(u, v)` at `(x, y)`, time `t`.
    pub fn velocity(&self, x: f64, y: f64, t: f64) -> [f64; 2] {
        let (k, a) = (self.k(), self.max_speed(t));
        [-a * (k * x).cos() * (k * y).sin(), a * (k * x).sin() * (k * y).cos()]
    }

    /// Pressure at `(x, y)`, time `t` (zero mean over the box).
    pub fn pressure(&self, x: f64, y: f64, t: f64) -> f64 {
        let k2 = 2.0 * self.k();
        -0.25 * self.rho * self.u * self.u * (2.0 * self.decay_rate() * t).exp() * ((k2 * x).cos() + (k2 * y).cos())
    }

    /// Box-averaged kinetic energy per unit area, `(1/L²)∫ ½ρ|v|² = ρU²e^{2bt}/4`.
    pub fn kinetic_energy_per_area(&self, t: f64) -> f64 {
        0.25 * self.rho * self.u * self.u * (2.0 * self.decay_rate() * t).exp()
    }

    /// `max |p| = ρU²e^{2bt}/2`.
    pub fn max_abs_pressure(&self, t: f64) -> f64 {
        2.0 * self.kinetic_energy_per_area(t)
    }

    /// At a particle at `p` with velocity `v`, time `t`: the exact velocity,
    /// `| |v| − |u_e| |` and `|u_e|`, the terms of the L1 speed error.
    pub fn speed_error(&self, t: f64, p: [f64; 2], v: [f64; 2]) -> ([f64; 2], f64, f64) {
        let e = self.velocity(p[0], p[1], t);
        let speed_e = e[0].hypot(e[1]);
        (e, (v[0].hypot(v[1]) - speed_e).abs(), speed_e)
    }

    /// PySPH's L1 speed error `mean| |v| − |u_e| | / mean|u_e|` from the
    /// sums of [`TaylorGreen::speed_error`]'s terms over `n` particles.
    pub fn l1_speed_error(n: f64, sum_mag_diff: f64, sum_exact: f64) -> f64 {
        sum_mag_diff / n / (sum_exact / n)
    }

    /// Velocity errors of particles at `positions` with `velocities` at time `t` (see [`VelocityErrors`]).
    /// Returns `None` for no particles or mismatched slices.
    pub fn velocity_errors(&self, t: f64, positions: &[[f64; 2]], velocities: &[[f64; 2]]) -> Option<VelocityErrors> {
        if positions.len() != velocities.len() {
            return None;
        }
        self.velocity_errors_of(t, positions.iter().copied().zip(velocities.iter().copied()))
    }

    /// [`TaylorGreen::velocity_errors`] of `(position, velocity)` pairs as they
    /// come (no copy of a run's particles); `None` for none.
    pub fn velocity_errors_of(
        &self,
        t: f64,
        particles: impl IntoIterator<Item = ([f64; 2], [f64; 2])>,
    ) -> Option<VelocityErrors> {
        let mut n = 0usize;
        let (mut sum_mag_diff, mut sum_vec_diff, mut sum_exact, mut max_speed, mut max_vec_diff) =
            (0.0, 0.0, 0.0, 0.0, 0.0);
        for (p, v) in particles {
            n += 1;
            let (e, mag_diff, speed_e) = self.speed_error(t, p, v);
            let speed = v[0].hypot(v[1]);
            let diff = (v[0] - e[0]).hypot(v[1] - e[1]);
            sum_mag_diff += mag_diff;
            sum_vec_diff += diff;
            sum_exact += speed_e;
            max_speed = f64::max(max_speed, speed);
            max_vec_diff = f64::max(max_vec_diff, diff);
        }
        if n == 0 {
            return None;
        }
        let n = n as f64;
        let mean_exact = sum_exact / n;
        let decay = self.max_speed(t);
        Some(VelocityErrors {
            l1_magnitude: Self::l1_speed_error(n, sum_mag_diff, sum_exact),
            linf_max_speed: (max_speed - decay).abs() / decay,
            l1_vector: sum_vec_diff / n / mean_exact,
            linf_vector: max_vec_diff / decay,
        })
    }

    /// PySPH's pressure error `mean(|p − p_e|)/max|p_e|` (`max|p_e|` over the particles). PySPH first
    /// replaces `p` by `p − p_avg` with a neighbour-averaged `p_avg` (EDAC); that shift is the caller's:
    /// pass the pressures as they should be compared. `None` for no particles or mismatched slices.
    pub fn pressure_l1_error(&self, t: f64, positions: &[[f64; 2]], pressures: &[f64]) -> Option<f64> {
        if positions.len() != pressures.len() {
            return None;
        }
        self.pressure_l1_error_of(t, positions.iter().copied().zip(pressures.iter().copied()))
    }

    /// [`TaylorGreen::pressure_l1_error`] of `(position, pressure)` pairs as
    /// they come; `None` for none.
    pub fn pressure_l1_error_of(&self, t: f64, particles: impl IntoIterator<Item = ([f64; 2], f64)>) -> Option<f64> {
        let (mut n, mut sum, mut max_exact) = (0usize, 0.0, 0.0);
        for (x, p) in particles {
            n += 1;
            let e = self.pressure(x[0], x[1], t);
            sum += (p - e).abs();
            max_exact = f64::max(max_exact, e.abs());
        }
        (n > 0).then(|| sum / n as f64 / max_exact)
    }
}

/// Velocity error metrics at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityErrors {
    /// PySPH `L1`: `mean(| |v| − |v_e| |) / mean(|v_e|)`.
    pub l1_magnitude: f64,
    /// PySPH `Linf`: `| max|v| − U e^{bt} | / (U e^{bt})`.
    pub linf_max_speed: f64,
    /// `mean(|v − v_e|) / mean(|v_e|)`: sees direction errors that `l1_magnitude` misses.
    pub l1_vector: f64,
    /// `max |v − v_e| / (U e^{bt})`.
    pub linf_vector: f64,
}

/// What a decay series measures: the maximum speed decays as `e^{bt}`, the kinetic energy as `e^{2bt}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecayQuantity {
    MaxSpeed,
    KineticEnergy,
}

/// The velocity decay rate `b` fitted to a series `(t, q)` by least squares on `ln q = c + s t`
/// (`b = s` for the maximum speed, `s/2` for the kinetic energy). `None` with fewer than two points,
/// a non-positive or non-finite `q`, or all `t` equal.
pub fn fit_decay_rate(series: &[(f64, f64)], quantity: DecayQuantity) -> Option<f64> {
    if series.len() < 2
        || series
            .iter()
            .any(|&(t, q)| !(q > 0.0 && q.is_finite() && t.is_finite()))
    {
        return None;
    }
    let n = series.len() as f64;
    let t_mean = series.iter().map(|p| p.0).sum::<f64>() / n;
    let y_mean = series.iter().map(|p| p.1.ln()).sum::<f64>() / n;
    let (mut sty, mut stt) = (0.0, 0.0);
    for &(t, q) in series {
        sty += (t - t_mean) * (q.ln() - y_mean);
        stt += (t - t_mean) * (t - t_mean);
    }
    if stt == 0.0 {
        return None;
    }
    let slope = sty / stt;
    Some(match quantity {
        DecayQuantity::MaxSpeed => slope,
        DecayQuantity::KineticEnergy => 0.5 * slope,
    })
}

#[cfg(test)]
mod tests {
    use super::super::csv::{embedded, expect};
    use super::*;

    fn column(name: &str) -> Vec<f64> {
        expect(embedded("taylor_green_2d_Re100_analytic.csv", CSV).f64_column(name))
    }

    /// The CSV prints 10 significant digits: 1e-9 relative is its precision.
    fn assert_rel(a: f64, b: f64, tol: f64, what: &str) {
        assert!((a - b).abs() <= tol * b.abs(), "{what}: {a} vs {b}");
    }

    #[test]
    fn matches_the_csv_columns() {
        let tg = TaylorGreen::pysph_re100();
        assert_rel(tg.decay_rate(), -0.78956835, 1e-8, "b in the header");
        let ts = column("t");
        assert!(ts.len() > 50);
        let columns = [
            ("umax_over_U", 1.0),
            ("KE_over_KE0", 2.0),
            ("KE_per_area_over_rhoU2", 2.0),
            ("abs_p_max_over_rhoU2", 2.0),
        ];
        for (name, _) in columns {
            let values = column(name);
            for (&t, &v) in ts.iter().zip(&values) {
                let model = match name {
                    "umax_over_U" => tg.max_speed(t) / tg.u,
                    "KE_over_KE0" => tg.kinetic_energy_per_area(t) / tg.kinetic_energy_per_area(0.0),
                    "KE_per_area_over_rhoU2" => tg.kinetic_energy_per_area(t) / (tg.rho * tg.u * tg.u),
                    _ => tg.max_abs_pressure(t) / (tg.rho * tg.u * tg.u),
                };
                assert_rel(model, v, 1e-9, &format!("{name} at t={t}"));
            }
        }
        // the fitted rate from the CSV's own series
        for (name, exponent) in columns {
            let series: Vec<(f64, f64)> = ts.iter().copied().zip(column(name)).collect();
            let quantity = if exponent == 1.0 {
                DecayQuantity::MaxSpeed
            } else {
                DecayQuantity::KineticEnergy
            };
            assert_rel(fit_decay_rate(&series, quantity).unwrap(), tg.decay_rate(), 1e-8, name);
        }
    }

    #[test]
    fn fields_satisfy_the_navier_stokes_equations() {
        // incompressible and momentum balance, checked by central differences at a few points
        let tg = TaylorGreen::from_reynolds(2.0, 3.0, 5.0, 50.0);
        let h = 1e-4;
        for &(x, y, t) in &[(0.3, 1.1, 0.2), (2.2, 0.7, 1.5), (1.0, 2.9, 0.05)] {
            let d = |f: &dyn Fn(f64, f64, f64) -> f64, dx: f64, dy: f64, dt: f64| {
                (f(x + dx, y + dy, t + dt) - f(x - dx, y - dy, t - dt)) / (2.0 * h)
            };
            let lap = |f: &dyn Fn(f64, f64, f64) -> f64| {
                (f(x + h, y, t) + f(x - h, y, t) + f(x, y + h, t) + f(x, y - h, t) - 4.0 * f(x, y, t)) / (h * h)
            };
            let u = |x: f64, y: f64, t: f64| tg.velocity(x, y, t)[0];
            let v = |x: f64, y: f64, t: f64| tg.velocity(x, y, t)[1];
            let p = |x: f64, y: f64, t: f64| tg.pressure(x, y, t);
            let [u0, v0] = tg.velocity(x, y, t);
            let div = d(&u, h, 0.0, 0.0) + d(&v, 0.0, h, 0.0);
            assert!(div.abs() < 1e-6, "div = {div}");
            for (c, f) in [(0, &u as &dyn Fn(f64, f64, f64) -> f64), (1, &v)] {
                let dp = if c == 0 { d(&p, h, 0.0, 0.0) } else { d(&p, 0.0, h, 0.0) };
                let residual =
                    d(f, 0.0, 0.0, h) + u0 * d(f, h, 0.0, 0.0) + v0 * d(f, 0.0, h, 0.0) + dp / tg.rho - tg.nu * lap(f);
                assert!(residual.abs() < 1e-5, "momentum {c}: {residual}");
            }
        }
    }

    fn lattice(tg: &TaylorGreen, n: usize) -> Vec<[f64; 2]> {
        let dx = tg.l / n as f64;
        (0..n * n)
            .map(|i| [((i % n) as f64 + 0.5) * dx, ((i / n) as f64 + 0.5) * dx])
            .collect()
    }

    #[test]
    fn errors_vanish_for_the_exact_field_and_see_perturbations() {
        let tg = TaylorGreen::pysph_re100();
        let (t, x) = (0.7, lattice(&tg, 40));
        let exact: Vec<[f64; 2]> = x.iter().map(|p| tg.velocity(p[0], p[1], t)).collect();
        let e = tg.velocity_errors(t, &x, &exact).unwrap();
        // the lattice includes no point of the maximum exactly: max|v| falls short of U e^{bt} by O(dx²)
        assert!(
            e.l1_magnitude < 1e-15 && e.l1_vector < 1e-15 && e.linf_vector < 1e-15,
            "{e:?}"
        );
        assert!(e.linf_max_speed < 1e-2);
        // scaled by 1.1: magnitude and vector errors 10%; rotated by 90°: magnitude error 0, vector error √2
        let scaled: Vec<[f64; 2]> = exact.iter().map(|v| [1.1 * v[0], 1.1 * v[1]]).collect();
        let e = tg.velocity_errors(t, &x, &scaled).unwrap();
        assert!(
            (e.l1_magnitude - 0.1).abs() < 1e-12 && (e.l1_vector - 0.1).abs() < 1e-12,
            "{e:?}"
        );
        let rotated: Vec<[f64; 2]> = exact.iter().map(|v| [-v[1], v[0]]).collect();
        let e = tg.velocity_errors(t, &x, &rotated).unwrap();
        assert!(
            e.l1_magnitude < 1e-15 && (e.l1_vector - 2f64.sqrt()).abs() < 1e-12,
            "{e:?}"
        );
        assert!(tg.velocity_errors(t, &x, &exact[1..]).is_none());

        let p: Vec<f64> = x.iter().map(|q| tg.pressure(q[0], q[1], t)).collect();
        assert!(tg.pressure_l1_error(t, &x, &p).unwrap() < 1e-15);
        let shifted: Vec<f64> = p.iter().map(|q| q + 0.01 * tg.max_abs_pressure(t)).collect();
        let e = tg.pressure_l1_error(t, &x, &shifted).unwrap();
        assert!((e - 0.01).abs() < 1e-3, "{e}");
    }

    #[test]
    fn decay_fit_rejects_bad_series() {
        assert!(fit_decay_rate(&[(0.0, 1.0)], DecayQuantity::MaxSpeed).is_none());
        assert!(fit_decay_rate(&[(0.0, 1.0), (1.0, 0.0)], DecayQuantity::MaxSpeed).is_none());
        assert!(fit_decay_rate(&[(1.0, 1.0), (1.0, 0.5)], DecayQuantity::MaxSpeed).is_none());
        let b = fit_decay_rate(
            &[(0.0, 1.0), (1.0, (-0.3f64).exp()), (2.0, (-0.6f64).exp())],
            DecayQuantity::KineticEnergy,
        );
        assert!((b.unwrap() + 0.15).abs() < 1e-14);
    }
}
