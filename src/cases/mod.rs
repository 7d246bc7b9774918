//! The error metric of each case against its reference, sampled during a
//! run and summarised at its end. The references live in `reference`.

mod closed_tank;
pub mod dam_break;
mod hydrostatic;
pub mod measure;
mod poiseuille;
pub mod shapes;
mod taylor_green;

use crate::particles::{Kind, Particles};
use crate::scene::{Case, Scene, Setup};

/// A case's metrics: sampled after each step, summarised at the end.
pub trait CaseMetrics {
    /// Called at t = 0 and after every step.
    fn sample(&mut self, t: f64, state: &Particles);
    /// The metrics at the end of the run, as JSON fields. The first field is
    /// the case's headline error.
    fn summary(&self, t: f64, state: &Particles) -> serde_json::Value;
    /// The names of the per-step columns [`CaseMetrics::row`] gives.
    fn columns(&self) -> Vec<String>;
    /// The case's metrics now, for the time series.
    fn row(&self, t: f64, state: &Particles) -> Vec<f64>;
    /// Writes the case's plots into `dir` at the end of a run; returns their paths.
    fn plots(&self, _dir: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
        Ok(Vec::new())
    }
    /// Times at which the run writes a PNG snapshot of the particles, with their names.
    fn snapshot_times(&self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

/// The metrics of `scene`'s case.
pub fn metrics_for(scene: &Scene, setup: &Setup) -> anyhow::Result<Box<dyn CaseMetrics>> {
    let (rho, g, nu, l0) = (
        scene.fluid.density,
        scene.fluid.gravity.magnitude(),
        scene.fluid.viscosity,
        scene.spacing,
    );
    Ok(match &scene.case {
        Case::TaylorGreen(c) => Box::new(taylor_green::Metrics::new(c.velocity, nu, rho)),
        Case::Hydrostatic(c) => Box::new(hydrostatic::Metrics::new(
            rho,
            g,
            c.depth,
            [c.width, c.breadth.unwrap_or(c.width)],
            c.dimension,
            l0,
        )),
        Case::DamBreak(c) => Box::new(
            dam_break::Metrics::new(g, c.column_width, c.tank_width, l0, &setup.domain)?.with_probes(
                &c.pressure_probes,
                rho,
                c.column_height,
            ),
        ),
        Case::Poiseuille(c) => Box::new(poiseuille::Metrics::new(c.body_force, nu, c.width, l0)),
        Case::ClosedTank(c) => Box::new(closed_tank::Metrics::new(rho, g, c.height)),
        Case::Shapes(c) => {
            let own = shapes::Metrics::new(c, rho, l0, &setup.domain)?;
            match c.reference.as_ref() {
                Some(r) => {
                    let mut known = scene.clone();
                    known.case = r.clone();
                    Box::new(Both(metrics_for(&known, setup)?, own))
                }
                None => Box::new(own),
            }
        }
    })
}

/// A known case's metrics and a scene of shapes' own, in that order.
struct Both(Box<dyn CaseMetrics>, shapes::Metrics);

impl CaseMetrics for Both {
    fn sample(&mut self, t: f64, state: &Particles) {
        self.0.sample(t, state);
        self.1.sample(t, state);
    }
    fn summary(&self, t: f64, state: &Particles) -> serde_json::Value {
        // The known case's fields win: a measurement named like one of them
        // cannot replace the reference's error.
        let mut a = self.0.summary(t, state);
        if let (Some(a), serde_json::Value::Object(b)) = (a.as_object_mut(), self.1.summary(t, state)) {
            for (k, v) in b {
                a.entry(k).or_insert(v);
            }
        }
        a
    }
    fn columns(&self) -> Vec<String> {
        let mut c = self.0.columns();
        c.extend(self.1.columns());
        c
    }
    fn row(&self, t: f64, state: &Particles) -> Vec<f64> {
        let mut r = self.0.row(t, state);
        r.extend(self.1.row(t, state));
        r
    }
    fn plots(&self, dir: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
        let mut p = self.0.plots(dir)?;
        p.extend(self.1.plots(dir)?);
        Ok(p)
    }
    fn snapshot_times(&self) -> Vec<(String, f64)> {
        self.0.snapshot_times()
    }
}

/// Least-squares line `p = a + b y` (`y` the coordinate along `axis`)
/// through the fluid particles' pressures that pass `keep`: (a, b).
pub(crate) fn pressure_line(s: &Particles, axis: usize, keep: impl Fn(usize) -> bool) -> Option<(f64, f64)> {
    let (mut n, mut sy, mut sp, mut syy, mut syp) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..s.len() {
        if s.kind[i] == Kind::Fluid && keep(i) {
            let (y, p) = (s.x[i][axis], s.p[i]);
            n += 1.0;
            sy += y;
            sp += p;
            syy += y * y;
            syp += y * p;
        }
    }
    let det = n * syy - sy * sy;
    if n < 2.0 || det.abs() < 1e-300 {
        return None;
    }
    let b = (n * syp - sy * sp) / det;
    Some(((sp - b * sy) / n, b))
}
