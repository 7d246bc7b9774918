//! Measurements anywhere in a scene of shapes: pressure probes at points and
//! water-height gauges along vertical lines, each a time-series column,
//! compared with a measured signal (a CSV reference) when the scene attaches one.

use crate::geometry::Vec3;
use crate::particles::{Kind, Particles};
use crate::plot::{line_plot, Series};
use crate::scene::config::{Front, Gauge, Probe, Reference};
use std::path::{Path, PathBuf};

/// A signal sampled at increasing times.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signal {
    pub t: Vec<f64>,
    pub v: Vec<f64>,
}

impl Signal {
    /// Linear interpolation at `t` (`None` outside the samples).
    pub fn at(&self, t: f64) -> Option<f64> {
        let k = self.t.partition_point(|&s| s < t);
        if k == 0 {
            return (self.t.first() == Some(&t)).then(|| self.v[0]);
        }
        if k == self.t.len() {
            return None;
        }
        let (t0, t1) = (self.t[k - 1], self.t[k]);
        let a = (t - t0) / (t1 - t0);
        Some(self.v[k - 1] + a * (self.v[k] - self.v[k - 1]))
    }
    /// The first time the signal exceeds `threshold`.
    pub fn arrival(&self, threshold: f64) -> Option<f64> {
        self.t
            .iter()
            .zip(&self.v)
            .find(|(_, &v)| v > threshold)
            .map(|(&t, _)| t)
    }
    /// The mean of the samples in `[a, b]`; with none there, the value
    /// interpolated at the window's middle.
    pub fn mean(&self, [a, b]: [f64; 2]) -> Option<f64> {
        let v: Vec<f64> = (0..self.t.len())
            .filter(|&k| self.t[k] >= a && self.t[k] <= b && self.v[k].is_finite())
            .map(|k| self.v[k])
            .collect();
        if v.is_empty() {
            self.at(0.5 * (a + b))
        } else {
            Some(v.iter().sum::<f64>() / v.len() as f64)
        }
    }
}

/// The most a reference series may hold.
const REFERENCE_BYTES: u64 = 64 << 20;

/// Reads column `column` of a reference CSV against its first column (time):
/// `#` lines are comments, the first other line the header.
pub fn load_reference(path: &Path, column: &str) -> Result<Signal, String> {
    let bytes = crate::scene::read_bounded(path, REFERENCE_BYTES, "a reference series (CSV)")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|e| format!("{}: not UTF-8 text ({e})", path.display()))?;
    let mut lines = text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty());
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| format!("{}: no header line", path.display()))?
        .split(',')
        .map(str::trim)
        .collect();
    let k = header.iter().position(|h| *h == column).ok_or_else(|| {
        format!(
            "{}: no column `{column}` (the columns are {})",
            path.display(),
            header.join(", ")
        )
    })?;
    if k == 0 {
        return Err(format!("{}: `{column}` is the time column", path.display()));
    }
    let mut s = Signal::default();
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize| -> Result<f64, String> {
            f.get(i).and_then(|x| x.parse::<f64>().ok()).ok_or_else(|| {
                format!(
                    "{}: data row {}: field {} is not a number",
                    path.display(),
                    n + 1,
                    i + 1
                )
            })
        };
        let (t, v) = (num(0)?, num(k)?);
        if s.t.last().is_some_and(|&last| t <= last) {
            return Err(format!(
                "{}: data row {}: time {t} does not increase",
                path.display(),
                n + 1
            ));
        }
        s.t.push(t);
        s.v.push(v);
    }
    if s.t.len() < 2 {
        return Err(format!("{}: fewer than two data rows", path.display()));
    }
    Ok(s)
}

/// The mean of a patch's [`patch_sums`]: NaN when it holds no particle.
pub fn patch_mean(sum: f64, n: f64) -> f64 {
    if n == 0.0 {
        f64::NAN
    } else {
        sum / n
    }
}

/// The sum of the pressures of the fluid and wall particles among the first
/// `owned` of `s` within `r` of `at` (the first `d` coordinates), in index
/// order, and their count: sums that combine over the ranks ([`patch_mean`]
/// of them is the patch's mean pressure, a sensor-sized patch: single
/// particle pressures are noisy).
pub fn patch_sums(s: &Particles, owned: usize, at: &Vec3, r: f64, d: usize) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..owned {
        if s.kind[i] != Kind::Dummy && (0..d).map(|k| (s.x[i][k] - at[k]).powi(2)).sum::<f64>().sqrt() < r {
            sum += s.p[i];
            n += 1;
        }
    }
    (sum, n)
}

/// What a measurement reads from the particles.
#[derive(Clone, Debug)]
enum Reads {
    /// Mean pressure of the fluid and wall particles within `r` of `at`.
    Probe { at: Vec3, r: f64 },
    /// Eq. (37): `Σ l0^d P_b W(|x_b − at|; r)` over the fluid, Wendland C2.
    Kernel { at: Vec3, r: f64 },
    /// Fluid volume near the vertical line at `at` (a smooth weight of
    /// horizontal radius `r`) over the weight's cross-section.
    Gauge { at: Vec3, r: f64 },
    /// The main body's furthest particle along `axis`, `sign` = ±1, ± l0/2.
    Front { axis: usize, sign: f64 },
}

/// One measurement, its series and its reference.
#[derive(Clone, Debug)]
pub struct Measurement {
    pub name: String,
    reads: Reads,
    reference: Option<(Reference, Signal)>,
    series: Signal,
}

/// A reference's file, resolved against the scene's directory when relative.
pub fn reference_path(r: &Reference) -> PathBuf {
    PathBuf::from(&r.file)
}

impl Measurement {
    fn with_reference(name: &str, reads: Reads, reference: &Option<Reference>) -> anyhow::Result<Measurement> {
        let reference = match reference {
            Some(r) => {
                let mut sig = load_reference(&reference_path(r), &r.column).map_err(anyhow::Error::msg)?;
                let (ts, vs) = (r.time_scale.unwrap_or(1.0), r.value_scale.unwrap_or(1.0));
                sig.t.iter_mut().for_each(|t| *t *= ts);
                sig.v.iter_mut().for_each(|v| *v *= vs);
                Some((r.clone(), sig))
            }
            None => None,
        };
        Ok(Measurement {
            name: name.to_string(),
            reads,
            reference,
            series: Signal::default(),
        })
    }
    pub fn probe(p: &Probe, l0: f64) -> anyhow::Result<Measurement> {
        let at = crate::scene::shapes::point(&p.at);
        let r = p.radius * l0;
        let reads = match p.method {
            crate::scene::config::ProbeMethod::Patch => Reads::Probe { at, r },
            crate::scene::config::ProbeMethod::Kernel => Reads::Kernel { at, r },
        };
        Self::with_reference(&p.name, reads, &p.reference)
    }
    pub fn gauge(g: &Gauge, l0: f64) -> anyhow::Result<Measurement> {
        let at = crate::scene::shapes::point(&g.at);
        Self::with_reference(&g.name, Reads::Gauge { at, r: g.radius * l0 }, &g.reference)
    }

    pub fn front(f: &Front) -> anyhow::Result<Measurement> {
        let reads = Reads::Front {
            axis: f.axis.index(),
            sign: if f.backward { -1.0 } else { 1.0 },
        };
        Self::with_reference(&f.name, reads, &f.reference)
    }

    /// Whether the measurement needs the main body of water (a front).
    pub fn needs_body(&self) -> bool {
        matches!(self.reads, Reads::Front { .. })
    }

    /// How many sums and maxima [`Measurement::tally_into`] gives.
    pub fn parts(&self) -> (usize, usize) {
        match self.reads {
            Reads::Front { .. } => (0, 1),
            Reads::Probe { .. } => (2, 0),
            Reads::Kernel { .. } | Reads::Gauge { .. } => (1, 0),
        }
    }

    /// The measurement's sums and maxima over the first `owned` particles
    /// of `s` in `d` dimensions, appended to `sums` and `maxima`: they
    /// combine over the ranks, and [`Measurement::value_of`] makes the value
    /// of them. `body` flags the main body's particles (fronts only).
    pub fn tally_into(
        &self,
        (s, owned): (&Particles, usize),
        d: usize,
        body: &[bool],
        sums: &mut Vec<f64>,
        maxima: &mut Vec<f64>,
    ) {
        match &self.reads {
            Reads::Front { axis, sign } => maxima.push(
                (0..owned)
                    .filter(|&i| body.get(i).copied().unwrap_or(false))
                    .map(|i| sign * s.x[i][*axis])
                    .fold(f64::NEG_INFINITY, f64::max),
            ),
            Reads::Probe { at, r } => {
                let (sum, n) = patch_sums(s, owned, at, *r, d);
                sums.extend([sum, n as f64]);
            }
            Reads::Kernel { at, r } => {
                // Wendland C2: α (1 − q)⁴ (1 + 4q), α = 7/(π r²) in 2D, 21/(2π r³) in 3D.
                let alpha = if d == 2 {
                    7.0 / (std::f64::consts::PI * r * r)
                } else {
                    21.0 / (2.0 * std::f64::consts::PI * r * r * r)
                };
                sums.push(
                    (0..owned)
                        .filter(|&i| s.kind[i] == Kind::Fluid)
                        .map(|i| {
                            let q = (0..d).map(|k| (s.x[i][k] - at[k]).powi(2)).sum::<f64>().sqrt() / r;
                            if q < 1.0 {
                                alpha * (1.0 - q).powi(4) * (1.0 + 4.0 * q) * s.p[i]
                            } else {
                                0.0
                            }
                        })
                        .sum::<f64>(),
                );
            }
            Reads::Gauge { at, r } => {
                // h = l0^d Σ w(ρ_i) / ∫ w over the horizontal section, ρ_i the
                // horizontal distance to the line and w the Wendland C2 profile
                // (1 − q)⁴ (1 + 4q), q = ρ/R (the section in `value_of`).
                let h = d - 1;
                let w = |q: f64| {
                    if q < 1.0 {
                        (1.0 - q).powi(4) * (1.0 + 4.0 * q)
                    } else {
                        0.0
                    }
                };
                sums.push(
                    (0..owned)
                        .filter(|&i| s.kind[i] == Kind::Fluid)
                        .map(|i| w((0..h).map(|k| (s.x[i][k] - at[k]).powi(2)).sum::<f64>().sqrt() / r))
                        .sum(),
                );
            }
        }
    }

    /// The value of the measurement's sums and maxima (those of
    /// [`Measurement::tally_into`], over every particle).
    pub fn value_of(&self, sums: &[f64], maxima: &[f64], d: usize, l0: f64) -> f64 {
        match &self.reads {
            Reads::Front { sign, .. } => {
                let far = maxima[0];
                if far.is_finite() {
                    sign * (far + 0.5 * l0)
                } else {
                    f64::NAN
                }
            }
            Reads::Probe { .. } => patch_mean(sums[0], sums[1]),
            Reads::Kernel { .. } => sums[0] * l0.powi(d as i32),
            Reads::Gauge { r, .. } => {
                // ∫ w = 2R/3 across a 2D strip, π R²/7 over a 3D disc. The
                // weight's lattice sum is within 0.7 % of the integral at
                // R = 3 l0 (the default) whatever the line's place on the
                // lattice, where a sharp cut-off's is not.
                let section = if d == 2 {
                    2.0 * r / 3.0
                } else {
                    std::f64::consts::PI * r * r / 7.0
                };
                sums[0] * l0.powi(d as i32) / section
            }
        }
    }

    /// The measurement on every particle of `s` (`body` as for `tally_into`).
    pub fn value(&self, s: &Particles, d: usize, l0: f64, body: &[bool]) -> f64 {
        let (mut sums, mut maxima) = (Vec::new(), Vec::new());
        self.tally_into((s, s.len()), d, body, &mut sums, &mut maxima);
        self.value_of(&sums, &maxima, d, l0)
    }

    /// Adds the value `v` at time `t` to the series (once a time).
    pub fn push(&mut self, t: f64, v: f64) {
        if self.series.t.last().is_some_and(|&last| t <= last) {
            return;
        }
        self.series.t.push(t);
        self.series.v.push(v);
    }

    /// The last sampled value.
    pub fn last(&self) -> f64 {
        self.series.v.last().copied().unwrap_or(f64::NAN)
    }

    /// The summary's fields: the largest and last values and, against a
    /// reference, the RMS error over its window (divided by its scale), the
    /// arrival times and the plateaus.
    pub fn summary(&self, out: &mut serde_json::Map<String, serde_json::Value>) {
        let n = &self.name;
        let finite = || self.series.v.iter().copied().filter(|v| v.is_finite());
        out.insert(format!("{n}_max"), serde_json::json!(finite().reduce(f64::max)));
        out.insert(format!("{n}_end"), serde_json::json!(self.series.v.last()));
        let Some((r, reference)) = &self.reference else {
            return;
        };
        let (t0, t1) = (
            self.series.t.first().copied().unwrap_or(0.0),
            self.series.t.last().copied().unwrap_or(0.0),
        );
        let [a, b] = r.window.unwrap_or([t0, t1]);
        let (a, b) = (a.max(t0), b.min(t1));
        let pairs: Vec<(f64, f64)> = (0..reference.t.len())
            .filter(|&k| reference.t[k] >= a && reference.t[k] <= b)
            .filter_map(|k| Some((self.series.at(reference.t[k])?, reference.v[k])))
            .filter(|(x, _)| x.is_finite())
            .collect();
        let scale = r
            .scale
            .unwrap_or_else(|| pairs.iter().map(|p| p.1.abs()).fold(0.0, f64::max));
        let rms = (!pairs.is_empty() && scale > 0.0)
            .then(|| (pairs.iter().map(|(x, y)| (x - y).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt() / scale);
        out.insert(format!("{n}_rms_error"), serde_json::json!(rms));
        out.insert(format!("{n}_rms_window"), serde_json::json!([a, b]));
        if let Some(th) = r.threshold {
            let (x, y) = (self.series.arrival(th), reference.arrival(th));
            out.insert(format!("{n}_arrival"), serde_json::json!(x));
            out.insert(format!("{n}_arrival_reference"), serde_json::json!(y));
            out.insert(
                format!("{n}_arrival_error"),
                serde_json::json!(x.zip(y).map(|(x, y)| x - y)),
            );
        }
        if let Some(w) = r.plateau {
            out.insert(format!("{n}_plateau"), serde_json::json!(self.series.mean(w)));
            out.insert(format!("{n}_plateau_reference"), serde_json::json!(reference.mean(w)));
        }
    }

    /// `<name>.png`: the run's signal against the reference's.
    pub fn plot(&self, dir: &Path, ylabel: &str) -> anyhow::Result<Option<PathBuf>> {
        let Some((r, reference)) = &self.reference else {
            return Ok(None);
        };
        let t1 = self.series.t.last().copied().unwrap_or(0.0);
        let path = dir.join(format!("{}.png", self.name));
        let series = [
            Series {
                label: "this run".into(),
                points: self
                    .series
                    .t
                    .iter()
                    .copied()
                    .zip(self.series.v.iter().copied())
                    .collect(),
                markers: false,
            },
            Series {
                label: format!(
                    "{} ({})",
                    r.column,
                    Path::new(&r.file)
                        .file_name()
                        .map_or(String::new(), |f| f.to_string_lossy().into_owned())
                ),
                points: (0..reference.t.len())
                    .filter(|&k| reference.t[k] <= t1)
                    .map(|k| (reference.t[k], reference.v[k]))
                    .collect(),
                markers: false,
            },
        ];
        line_plot(&path, &self.name, "t [s]", ylabel, &series, false, false)?;
        Ok(Some(path))
    }

    /// The axis label of its plot.
    pub fn unit(&self) -> &'static str {
        match self.reads {
            Reads::Probe { .. } | Reads::Kernel { .. } => "p [Pa]",
            Reads::Gauge { .. } => "water height [m]",
            Reads::Front { .. } => "front [m]",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn a_reference_is_read_by_column_and_interpolated() {
        let dir = Scratch::new("measure-ref");
        let f = dir.join("r.csv");
        std::fs::write(&f, "# SOURCE: a test\nt_s,a,b\n0.0,0.0,5.0\n1.0,2.0,6.0\n2.0,4.0,7.0\n").unwrap();
        let s = load_reference(&f, "a").unwrap();
        assert_eq!(s.at(0.5), Some(1.0));
        assert_eq!(s.at(0.0), Some(0.0));
        assert_eq!(s.at(2.5), None);
        assert_eq!(s.arrival(1.5), Some(1.0));
        assert_eq!(s.mean([0.5, 2.0]), Some(3.0));
        let e = load_reference(&f, "c").unwrap_err();
        assert!(e.contains("no column `c`") && e.contains("t_s, a, b"), "{e}");
        std::fs::write(&f, "t,a\n0.0,1\n0.0,2\n").unwrap();
        assert!(load_reference(&f, "a").unwrap_err().contains("does not increase"));
    }

    #[test]
    fn a_gauge_reads_the_depth_of_a_resting_layer() {
        // A 2D layer 20 spacings deep: any strip through it holds 20 l0 of water.
        let l0 = 0.01;
        let mut p = Particles::default();
        for j in 0..20 {
            for i in 0..50 {
                p.push(
                    Kind::Fluid,
                    Vec3::new((i as f64 + 0.5) * l0, (j as f64 + 0.5) * l0, 0.0),
                    Vec3::zeros(),
                );
            }
        }
        let g = Gauge {
            name: "h".into(),
            at: vec![0.25],
            radius: 3.0,
            reference: None,
        };
        // The midpoint rule of the weight across the strip at R = 3 l0: within
        // 0.62 % of its integral at any offset (0.25 m lies between two
        // columns, the worst case: +0.62 %).
        let m = Measurement::gauge(&g, l0).unwrap();
        let h = m.value(&p, 2, l0, &[]);
        assert!((h / 0.2 - 1.0).abs() < 0.0065, "{h}");
    }
}
