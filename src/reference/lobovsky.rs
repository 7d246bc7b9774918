//! Dam break with `H = 300 mm` of Lobovský, Botia-Vera, Castellana, Mas-Soler & Souto-Iglesias (2014),
//! J. Fluids Struct. 48:407: wall pressure of the single "peak event 5" run (Fig. 18) and water levels
//! (Fig. 16), as distributed with TNL-SPH; data: `cases/reference/dambreak_Lobovsky2014_H300_pressure_event5.csv`
//! (block means and maxima over 10 samples of the 20 kHz record) and `..._waterlevel.csv`.
//!
//! Tank 1.61 m long, column 0.6 m wide and `H = 0.3 m` high against the upstream wall `x = 0`; pressure
//! sensors on the downstream wall `x = 1.61 m`. Time `t* = t √(g/H)`, pressure `p/(ρgH)`, level `h/H`.
//! Peaks scatter widely between runs (Lobovský et al.): compare the impact time and the plateau.

use super::csv::{embedded, expect};
use super::dam_break::interpolate;

pub const PRESSURE_CSV: &str = include_str!("../../cases/reference/dambreak_Lobovsky2014_H300_pressure_event5.csv");
pub const WATER_LEVEL_CSV: &str = include_str!("../../cases/reference/dambreak_Lobovsky2014_H300_waterlevel.csv");
/// P1 over the 100 repetitions (Lobovský et al. 2014, Fig. 20): the median and the 2.5 / 97.5 %
/// percentile levels, as distributed with AQUAgpusph.
pub const REPETITIONS_CSV: &str = include_str!("../../cases/reference/dambreak_Lobovsky2014_H300_P1_repetitions.csv");
/// The same geometry computed in 2D, single phase (De Courcy, Rendall, Constantin, Titurus & Cooper
/// 2024, CMAME 420:116700, incompressible δ-SPH, 400 particles per H; digitised in TrixiParticles.jl).
pub const COMPUTED_2D_CSV: &str =
    include_str!("../../cases/reference/dambreak_DeCourcy2024_2D_pressure_H300_sensors.csv");

/// Initial column height [m].
pub const H: f64 = 0.3;
/// Initial column width (gate position) [m].
pub const COLUMN_WIDTH: f64 = 0.6;
/// Tank length: the downstream wall carrying the sensors [m].
pub const TANK_LENGTH: f64 = 1.61;
/// Impact: the first `t*` with `p/(ρgH)` above this.
pub const IMPACT_THRESHOLD: f64 = 0.1;
/// The plateau window `3 < t* < 5.5`.
pub const PLATEAU_WINDOW: (f64, f64) = (3.0, 5.5);

/// How far a computed impact `t*` may lie from the `measured` one at spacing `l0`: 5 % (the surge
/// front's speed, which the dam-break scene reproduces to ~8 %), plus the probe's patch, which
/// averages over `2 l0` and so responds up to `2 l0 / u` early, with the front's speed
/// `u ≈ 2 √(gH)`: `l0/H` in `t*`.
pub fn impact_tolerance(measured: f64, l0: f64) -> f64 {
    0.05 * measured + l0 / H
}

/// `t* = t √(g/H)`.
pub fn time_star(t: f64, g: f64, h: f64) -> f64 {
    t * (g / h).sqrt()
}

/// `p/(ρgH)`.
pub fn pressure_star(p: f64, rho: f64, g: f64, h: f64) -> f64 {
    p / (rho * g * h)
}

/// The downstream-wall pressure sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {
    P1,
    P2,
    /// Laterally offset twin of P2; its height (15 mm) is an assumption of the data's compiler.
    P2L,
    P3,
    P4,
}

impl Sensor {
    pub const ALL: [Sensor; 5] = [Sensor::P1, Sensor::P2, Sensor::P2L, Sensor::P3, Sensor::P4];

    pub fn name(self) -> &'static str {
        match self {
            Sensor::P1 => "P1",
            Sensor::P2 => "P2",
            Sensor::P2L => "P2L",
            Sensor::P3 => "P3",
            Sensor::P4 => "P4",
        }
    }

    /// Height of the sensor centre above the tank floor [m].
    pub fn height(self) -> f64 {
        match self {
            Sensor::P1 => 0.003,
            Sensor::P2 | Sensor::P2L => 0.015,
            Sensor::P3 => 0.030,
            Sensor::P4 => 0.080,
        }
    }
}

/// How a block of 10 raw samples is reduced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Block {
    Mean,
    Max,
}

/// The measured pressure at `sensor`: `(t*, p/(ρgH))`, 2500 points with `Δt* = 0.00286`.
pub fn pressure(sensor: Sensor, block: Block) -> Vec<(f64, f64)> {
    let table = embedded("dambreak_Lobovsky2014_H300_pressure_event5.csv", PRESSURE_CSV);
    let names = expect(table.str_column("sensor"));
    let z = expect(table.f64_column("z_mm"));
    let t = expect(table.f64_column("t_sqrt_g_over_H"));
    let p = expect(table.f64_column(match block {
        Block::Mean => "p_over_rho_g_H_blockmean",
        Block::Max => "p_over_rho_g_H_blockmax",
    }));
    let mut out = Vec::new();
    for i in 0..names.len() {
        if names[i] == sensor.name() {
            assert!(
                (z[i] * 1e-3 - sensor.height()).abs() < 1e-12,
                "sensor {} height {} mm",
                names[i],
                z[i]
            );
            out.push((t[i], p[i]));
        }
    }
    out
}

/// De Courcy et al.'s 2D computed pressure at `sensor` (P1–P4; not P2L): `(t*, p/(ρgH))`, digitised,
/// so not uniform in time (use [`plateau_mean_interpolated`]).
pub fn computed_2d(sensor: Sensor) -> Vec<(f64, f64)> {
    let table = embedded("dambreak_DeCourcy2024_2D_pressure_H300_sensors.csv", COMPUTED_2D_CSV);
    let names = expect(table.str_column("sensor"));
    let z = expect(table.f64_column("z_mm"));
    let t = expect(table.f64_column("t_sqrt_g_over_H"));
    let p = expect(table.f64_column("p_over_rho_g_H"));
    (0..names.len())
        .filter(|&i| names[i] == sensor.name())
        .map(|i| {
            assert!(
                (z[i] * 1e-3 - sensor.height()).abs() < 1e-12,
                "sensor {} height {} mm",
                names[i],
                z[i]
            );
            (t[i], p[i])
        })
        .collect()
}

/// P1 over the 100 repetitions: `(t*, [p2.5, median, p97.5])` in `p/(ρgH)`, 2500 points with
/// `Δt* = 0.00286`.
pub fn repetitions_p1() -> Vec<(f64, [f64; 3])> {
    let table = embedded("dambreak_Lobovsky2014_H300_P1_repetitions.csv", REPETITIONS_CSV);
    let t = expect(table.f64_column("t_sqrt_g_over_H"));
    let cols =
        ["p_over_rho_g_H_p2_5", "p_over_rho_g_H_median", "p_over_rho_g_H_p97_5"].map(|c| expect(table.f64_column(c)));
    (0..t.len())
        .map(|i| (t[i], [cols[0][i], cols[1][i], cols[2][i]]))
        .collect()
}

/// The plateau (mean over `3 < t* < 5.5`) of P1's 2.5 % and 97.5 % percentile levels over the 100
/// repetitions: the band 95 % of the experiment's runs fall in, at each instant.
pub fn repetitions_plateau_band() -> (f64, f64) {
    let r = repetitions_p1();
    let level = |k: usize| plateau_mean(&r.iter().map(|p| (p.0, p.1[k])).collect::<Vec<_>>()).expect("window covered");
    (level(0), level(2))
}

/// The spread of published 2D single-phase computations of P1's plateau about
/// De Courcy et al.'s (0.993): TrixiParticles.jl's reference runs (WCSPH and
/// EDAC at 40, 80 and 400 particles per H, its `validation_reference_*.json`)
/// give 0.885–0.975, at most 11 % below it.
pub const COMPUTED_2D_SPREAD: f64 = 0.11;

/// Whether a plateau lies within [`COMPUTED_2D_SPREAD`] of the 2D computation's
/// `computed` (the stress suite's and the tests' criterion).
pub fn within_computed_2d_spread(plateau: f64, computed: f64) -> bool {
    (plateau - computed).abs() <= COMPUTED_2D_SPREAD * computed
}

/// The mean over `3 < t* < 5.5` of a series' linear interpolant (2501 uniform samples), for series not
/// sampled uniformly in time; `None` if the series does not cover the window.
pub fn plateau_mean_interpolated(series: &[(f64, f64)]) -> Option<f64> {
    let (from, to) = PLATEAU_WINDOW;
    let samples = 2500;
    let mut sum = 0.0;
    for k in 0..=samples {
        let t = from + (to - from) * k as f64 / samples as f64;
        sum += interpolate(series, t)?;
    }
    Some(sum / (samples + 1) as f64)
}

/// The water-level gauges, at distance `x` from the upstream wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gauge {
    /// Inside the initial column.
    H1,
    H2,
    H3,
    H4,
}

impl Gauge {
    pub const ALL: [Gauge; 4] = [Gauge::H1, Gauge::H2, Gauge::H3, Gauge::H4];

    pub fn name(self) -> &'static str {
        match self {
            Gauge::H1 => "H1",
            Gauge::H2 => "H2",
            Gauge::H3 => "H3",
            Gauge::H4 => "H4",
        }
    }

    /// Position [m] from the upstream wall (TNL-SPH measuretool configuration).
    pub fn x(self) -> f64 {
        match self {
            Gauge::H1 => 0.3,
            Gauge::H2 => 0.865,
            Gauge::H3 => 1.114,
            Gauge::H4 => 1.3625,
        }
    }
}

/// The measured water level at `gauge`: `(t*, h/H)`.
pub fn water_level(gauge: Gauge) -> Vec<(f64, f64)> {
    let table = embedded("dambreak_Lobovsky2014_H300_waterlevel.csv", WATER_LEVEL_CSV);
    let names = expect(table.str_column("gauge"));
    let x = expect(table.f64_column("x_m"));
    let t = expect(table.f64_column("t_sqrt_g_over_H"));
    let h = expect(table.f64_column("h_over_H"));
    let mut out = Vec::new();
    for i in 0..names.len() {
        if names[i] == gauge.name() {
            assert!((x[i] - gauge.x()).abs() < 1e-12, "gauge {} at x = {}", names[i], x[i]);
            out.push((t[i], h[i]));
        }
    }
    out
}

/// The first sample `t*` with `p/(ρgH) > 0.1` in a series `(t*, p/(ρgH))` sorted by time; `None` if never.
/// This is the definition behind the numbers of the CSV header (on the block means).
pub fn impact_time(series: &[(f64, f64)]) -> Option<f64> {
    series.iter().find(|p| p.1 > IMPACT_THRESHOLD).map(|p| p.0)
}

/// As [`impact_time`], refined by linear interpolation between the sample before and the first sample
/// above the threshold: for coarsely sampled simulation output. Equals [`impact_time`] when the first
/// sample is already above.
pub fn impact_time_interpolated(series: &[(f64, f64)]) -> Option<f64> {
    let i = series.iter().position(|p| p.1 > IMPACT_THRESHOLD)?;
    if i == 0 {
        return Some(series[0].0);
    }
    let ((t0, p0), (t1, p1)) = (series[i - 1], series[i]);
    Some(t0 + (t1 - t0) * (IMPACT_THRESHOLD - p0) / (p1 - p0))
}

/// Mean of the samples with `3 < t* < 5.5` (the header's plateau); `None` if there are none. A plain
/// sample mean: a simulated series should be sampled uniformly in time.
pub fn plateau_mean(series: &[(f64, f64)]) -> Option<f64> {
    let (from, to) = PLATEAU_WINDOW;
    let inside: Vec<f64> = series.iter().filter(|p| p.0 > from && p.0 < to).map(|p| p.1).collect();
    (!inside.is_empty()).then(|| inside.iter().sum::<f64>() / inside.len() as f64)
}

/// RMS of `h_sim − h_ref` (in units of `H`) over the reference samples of `gauge` with
/// `t_from ≤ t* ≤ t_to` inside the span of `sim` (`(t*, h/H)`, sorted by time, interpolated linearly).
/// Absolute, not relative: the downstream levels start at zero. `(NaN, 0)` with no points.
pub fn water_level_rms_error(gauge: Gauge, sim: &[(f64, f64)], t_from: f64, t_to: f64) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0);
    for (t, h) in water_level(gauge).into_iter().filter(|p| p.0 >= t_from && p.0 <= t_to) {
        if let Some(h_sim) = interpolate(sim, t) {
            sum += (h_sim - h).powi(2);
            n += 1;
        }
    }
    ((sum / n as f64).sqrt(), n)
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_2d_spread_holds_the_limited_scheme_and_not_the_thinned_walls() {
        let computed = plateau_mean_interpolated(&computed_2d(Sensor::P1)).unwrap();
        // README, "Hydrostatic tank and Lobovský's P1": H/120 with the shift's
        // limit at walls 0.904, without it 0.696.
        assert!(within_computed_2d_spread(0.904, computed));
        assert!(!within_computed_2d_spread(0.696, computed));
        assert!(!within_computed_2d_spread(
            computed * (1.0 + 1.01 * COMPUTED_2D_SPREAD),
            computed
        ));
    }

    use super::*;

    /// The header quotes 3 decimals: agreement to half a unit of the last.
    fn assert_quoted(value: f64, quoted: f64, what: &str) {
        assert!(
            (value - quoted).abs() <= 0.0005 + 1e-12,
            "{what}: {value} vs quoted {quoted}"
        );
    }

    #[test]
    fn reproduces_the_header_numbers() {
        let quoted = [
            (Sensor::P1, 2.443, 0.707),
            (Sensor::P2, 2.460, 0.681),
            (Sensor::P3, 2.509, 0.629),
            (Sensor::P4, 2.772, 0.520),
        ];
        for (sensor, impact, plateau) in quoted {
            let series = pressure(sensor, Block::Mean);
            assert_eq!(series.len(), 2500);
            assert_quoted(impact_time(&series).unwrap(), impact, sensor.name());
            assert_quoted(plateau_mean(&series).unwrap(), plateau, sensor.name());
            let refined = impact_time_interpolated(&series).unwrap();
            assert!(
                refined <= impact_time(&series).unwrap() && refined > impact - 0.0029,
                "{refined}"
            );
        }
        // raw peaks: the block maxima keep them; their time within half a block (Δt* = 0.00286)
        let peaks = [
            (Sensor::P1, 3.044, 2.455),
            (Sensor::P2, 1.950, 2.639),
            (Sensor::P2L, 1.892, 2.602),
            (Sensor::P3, 1.544, 2.671),
            (Sensor::P4, 0.844, 5.953),
        ];
        for (sensor, peak, at) in peaks {
            let series = pressure(sensor, Block::Max);
            let max = series
                .iter()
                .copied()
                .fold((0.0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
            assert_quoted(max.1, peak, sensor.name());
            assert!(
                (max.0 - at).abs() <= 0.5 * 0.00286 + 0.0005,
                "{}: peak at {}",
                sensor.name(),
                max.0
            );
        }
    }

    #[test]
    fn reproduces_the_repetitions_header_numbers() {
        let r = repetitions_p1();
        assert_eq!(r.len(), 2500);
        assert!(r.windows(2).all(|w| w[1].0 > w[0].0) && r.iter().all(|p| p.1[0] <= p.1[1] && p.1[1] <= p.1[2]));
        for (k, impact, plateau) in [(0, 2.475, 0.632), (1, 2.446, 0.735), (2, 2.418, 0.924)] {
            let series: Vec<(f64, f64)> = r.iter().map(|p| (p.0, p.1[k])).collect();
            assert_quoted(impact_time(&series).unwrap(), impact, "repetitions");
            assert_quoted(plateau_mean(&series).unwrap(), plateau, "repetitions");
        }
        let (lo, hi) = repetitions_plateau_band();
        assert_quoted(lo, 0.632, "band");
        assert_quoted(hi, 0.924, "band");
    }

    #[test]
    fn reproduces_the_computed_2d_header_numbers() {
        let quoted = [
            (Sensor::P1, 2.408, 0.993),
            (Sensor::P2, 2.401, 0.923),
            (Sensor::P3, 2.459, 0.817),
            (Sensor::P4, 2.808, 0.355),
        ];
        for (sensor, impact, plateau) in quoted {
            let series = computed_2d(sensor);
            assert!(series.len() > 300 && series.windows(2).all(|w| w[1].0 >= w[0].0));
            assert_quoted(impact_time(&series).unwrap(), impact, sensor.name());
            assert_quoted(plateau_mean_interpolated(&series).unwrap(), plateau, sensor.name());
        }
        // On a uniform series the interpolated mean is the sample mean's, to within the window's ends.
        let exp = pressure(Sensor::P1, Block::Mean);
        assert!((plateau_mean_interpolated(&exp).unwrap() - plateau_mean(&exp).unwrap()).abs() < 2e-3);
    }

    #[test]
    fn water_levels() {
        for gauge in Gauge::ALL {
            let series = water_level(gauge);
            assert_eq!(series.len(), 590);
            assert!(series.windows(2).all(|w| w[1].0 > w[0].0));
            let initial = if gauge == Gauge::H1 { 1.0 } else { 0.0 };
            assert_eq!(series[0], (0.0, initial));
            assert!(series.iter().all(|p| (0.0..=1.0).contains(&p.1)));
        }
        let h2 = water_level(Gauge::H2);
        assert_eq!(water_level_rms_error(Gauge::H2, &h2, 0.0, 100.0), (0.0, 590));
        let raised: Vec<(f64, f64)> = h2.iter().map(|&(t, h)| (t, h + 0.02)).collect();
        let (rms, n) = water_level_rms_error(Gauge::H2, &raised, 1.0, 5.0);
        assert!((rms - 0.02).abs() < 1e-12 && n > 200, "{rms} {n}");
    }

    #[test]
    fn metrics_on_a_simulated_series() {
        // a simulated record in SI units, sampled every 1 ms: quiet, impact ramp at t* = 2.5, plateau 0.65
        let (rho, g) = (1000.0, 9.81);
        let sim: Vec<(f64, f64)> = (0..2500)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let ts = time_star(t, g, H);
                let p = rho
                    * g
                    * H
                    * if ts < 2.5 {
                        0.0
                    } else {
                        (0.65 * (ts - 2.5) / 0.1).min(0.65)
                    };
                (ts, pressure_star(p, rho, g, H))
            })
            .collect();
        let impact = impact_time_interpolated(&sim).unwrap();
        assert!((impact - (2.5 + 0.1 / 6.5)).abs() < 1e-9, "{impact}");
        let first = impact_time(&sim).unwrap();
        assert!(first >= impact && first - impact < time_star(1e-3, g, H));
        assert!((plateau_mean(&sim).unwrap() - 0.65).abs() < 1e-12);
        assert_eq!(impact_time(&sim[..100]), None);
        assert_eq!(plateau_mean(&sim[..100]), None);
    }
}
