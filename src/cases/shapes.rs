//! A scene of shapes has no reference: its summary reports the fluid's
//! integrals at the start and the end, and their time series — kinetic
//! energy, centre of mass, angular momentum about the centre of mass, and
//! the fluid's extent along each axis, and its moment volume
//! `√det C` (`C` the covariance of the fluid's positions), which every
//! volume-preserving affine motion `x ↦ F x + b`, `det F = 1`, conserves
//! exactly (`C ↦ F C Fᵀ`) whatever the shape: the area or volume check of a
//! strained drop.

use super::measure::Measurement;
use super::{particles, CaseMetrics, Sample};
use crate::geometry::Vec3;
use crate::particles::{Kind, Particles};

pub struct Metrics {
    d: usize,
    /// Mass of one particle, `ρ l0^d`.
    mass: f64,
    l0: f64,
    start: Option<Integrals>,
    /// The scene's probes, gauges and fronts.
    measures: Vec<Measurement>,
    /// The main body's flags (for fronts), with the cell list and scratch that find them.
    body: Vec<bool>,
    cells: Option<crate::neighbours::CellList>,
    scratch: Vec<Vec3>,
}

/// The fluid's integrals at one time.
#[derive(Clone, Copy, Debug)]
pub struct Integrals {
    pub kinetic_energy: f64,
    pub centre: Vec3,
    /// About the centre of mass (2D: the z component only).
    pub angular_momentum: Vec3,
    pub extent: Vec3,
    /// `√det C`, `C` the covariance of the positions.
    pub moment_volume: f64,
}

impl Metrics {
    pub fn new(
        c: &crate::scene::Shapes,
        rho: f64,
        l0: f64,
        domain: &crate::geometry::Domain,
    ) -> anyhow::Result<Metrics> {
        let d = c.dimension;
        let mut measures = Vec::new();
        for p in &c.probe {
            measures.push(Measurement::probe(p, l0)?);
        }
        for g in &c.gauge {
            measures.push(Measurement::gauge(g, l0)?);
        }
        for f in &c.front {
            measures.push(Measurement::front(f)?);
        }
        let cells = if measures.iter().any(|m| m.needs_body()) {
            Some(crate::neighbours::CellList::new(
                domain,
                super::dam_break::SPRAY_RADIUS * l0,
            )?)
        } else {
            None
        };
        Ok(Metrics {
            d,
            mass: rho * l0.powi(d as i32),
            l0,
            start: None,
            measures,
            body: Vec::new(),
            cells,
            scratch: Vec::new(),
        })
    }

    /// The integrals of the fluid particles of `s`.
    pub fn integrals(&self, s: &Particles) -> Integrals {
        let fluid: Vec<usize> = (0..s.len()).filter(|&i| s.kind[i] == Kind::Fluid).collect();
        let n = fluid.len().max(1) as f64;
        let centre = fluid.iter().map(|&i| s.x[i]).sum::<Vec3>() / n;
        let (mut e, mut l) = (0.0, Vec3::zeros());
        let (mut lo, mut hi) = (Vec3::from_element(f64::INFINITY), Vec3::from_element(f64::NEG_INFINITY));
        for &i in &fluid {
            e += 0.5 * self.mass * s.u[i].norm_squared();
            l += self.mass * (s.x[i] - centre).cross(&s.u[i]);
            lo = lo.inf(&s.x[i]);
            hi = hi.sup(&s.x[i]);
        }
        let mut extent = Vec3::zeros();
        for k in 0..self.d {
            extent[k] = hi[k] - lo[k] + self.l0;
        }
        let mut c = nalgebra::Matrix3::<f64>::zeros();
        for &i in &fluid {
            let r = s.x[i] - centre;
            c += r * r.transpose();
        }
        c /= n;
        let det = if self.d == 2 {
            c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(1, 0)]
        } else {
            c.determinant()
        };
        Integrals {
            kinetic_energy: e,
            centre,
            angular_momentum: l,
            extent,
            moment_volume: det.max(0.0).sqrt(),
        }
    }
}

impl CaseMetrics for Metrics {
    fn sample(&mut self, t: f64, on: Sample<'_>) {
        let s = particles(on);
        if self.start.is_none() {
            self.start = Some(self.integrals(s));
        }
        if let Some(cells) = self.cells.as_mut() {
            super::dam_break::main_body(s, s.len(), self.l0, cells, &mut self.scratch, &mut self.body);
        }
        for m in &mut self.measures {
            m.sample(t, s, self.d, self.l0, &self.body);
        }
    }
    fn summary(&self, _t: f64, s: &Particles) -> serde_json::Value {
        let end = self.integrals(s);
        let start = self.start.unwrap_or(end);
        let v = |x: &Vec3| x.iter().take(self.d).copied().collect::<Vec<f64>>();
        let l = |i: &Integrals| {
            if self.d == 2 {
                serde_json::json!(i.angular_momentum.z)
            } else {
                serde_json::json!(v(&i.angular_momentum))
            }
        };
        let mut out = serde_json::Map::new();
        for m in &self.measures {
            m.summary(&mut out);
        }
        let mut all = serde_json::json!({
            "kinetic_energy_start": start.kinetic_energy,
            "kinetic_energy_end": end.kinetic_energy,
            "angular_momentum_start": l(&start),
            "angular_momentum_end": l(&end),
            "centre_of_mass_start": v(&start.centre),
            "centre_of_mass_end": v(&end.centre),
            "extent_start": v(&start.extent),
            "extent_end": v(&end.extent),
            "moment_volume_start": start.moment_volume,
            "moment_volume_end": end.moment_volume,
            "moment_volume_change": end.moment_volume / start.moment_volume - 1.0,
        });
        // The measurements first: a reference's error is the headline.
        if let Some(m) = all.as_object_mut() {
            out.append(m);
        }
        serde_json::Value::Object(out)
    }
    fn plots(&self, dir: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
        let mut out = Vec::new();
        for m in &self.measures {
            out.extend(m.plot(dir, m.unit())?);
        }
        Ok(out)
    }
    fn columns(&self) -> Vec<String> {
        let mut c = vec!["kinetic_energy", "centre_x", "centre_y"];
        if self.d == 3 {
            c.push("centre_z");
            c.extend(["angular_momentum_x", "angular_momentum_y"]);
        }
        c.push("angular_momentum_z");
        c.extend(["extent_x", "extent_y"]);
        if self.d == 3 {
            c.push("extent_z");
        }
        c.push("moment_volume");
        let mut c: Vec<String> = c.into_iter().map(String::from).collect();
        c.extend(self.measures.iter().map(|m| m.name.clone()));
        c
    }
    fn row(&self, _t: f64, on: Sample<'_>) -> Vec<f64> {
        let s = particles(on);
        let i = self.integrals(s);
        let mut r = vec![i.kinetic_energy, i.centre.x, i.centre.y];
        if self.d == 3 {
            r.extend([i.centre.z, i.angular_momentum.x, i.angular_momentum.y]);
        }
        r.push(i.angular_momentum.z);
        r.extend([i.extent.x, i.extent.y]);
        if self.d == 3 {
            r.push(i.extent.z);
        }
        r.push(i.moment_volume);
        r.extend(self.measures.iter().map(|m| m.last()));
        r
    }
}
