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

/// Sums and maxima over particles: what a reducible case's sample and row
/// read. On several ranks each rank tallies its own particles and the
/// tallies are combined (`MPI_Allreduce`, sum and max), so that no rank
/// gathers every particle to measure.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    pub sums: Vec<f64>,
    pub maxima: Vec<f64>,
}

/// What a sample or a row reads: every particle in one place, or the
/// combined tallies of the ranks.
#[derive(Clone, Copy, Debug)]
pub enum Sample<'a> {
    Particles(&'a Particles),
    Tally(&'a Tally),
}

/// A case's metrics: sampled after each step, summarised at the end.
pub trait CaseMetrics {
    /// The sums and maxima that [`CaseMetrics::sample`] and
    /// [`CaseMetrics::row`] read from the first `owned` particles of `s`
    /// (on several ranks, one rank's own), or `None` when the case needs
    /// every particle in one place: then rank 0 gathers them. Particles
    /// past `owned` are other ranks' within [`CaseMetrics::tally_reach`]
    /// (of this case or of one it is measured with), read only as neighbours.
    fn tally(&self, _t: f64, _s: &Particles, _owned: usize) -> Option<Tally> {
        None
    }
    /// How far around a particle its part of the tally reads other
    /// particles (the dam break counts the neighbours within 2.1 `l0` to
    /// tell spray), or `None`: each particle's own fields only. On several
    /// ranks each rank then receives the other ranks' particles within this
    /// reach of its part before it tallies.
    fn tally_reach(&self) -> Option<f64> {
        None
    }
    /// The tally a sample stands for: its own, or the particles' (a case
    /// with a tally only).
    fn totals(&self, t: f64, on: Sample<'_>) -> Tally {
        match on {
            Sample::Particles(s) => self.tally(t, s, s.len()).unwrap_or_default(),
            Sample::Tally(x) => x.clone(),
        }
    }
    /// Called at t = 0 and after every step: with the particles, or with the
    /// ranks' combined tally where the case has one.
    fn sample(&mut self, t: f64, on: Sample<'_>);
    /// The metrics at the end of the run, as JSON fields, from every
    /// particle. The first field is the case's headline error.
    fn summary(&self, t: f64, state: &Particles) -> serde_json::Value;
    /// The names of the per-step columns [`CaseMetrics::row`] gives.
    fn columns(&self) -> Vec<String>;
    /// The case's metrics now, for the time series (read as for `sample`).
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64>;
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

impl Both {
    /// The scene's own sample and the known case's: a combined tally is
    /// the scene's (its length fixed by its measurements) then the case's.
    fn split(&self, on: Sample<'_>) -> (Option<Tally>, Option<Tally>) {
        match on {
            Sample::Particles(_) => (None, None),
            Sample::Tally(x) => {
                let (s, m) = self.1.parts();
                let part = |a: &[f64], b: &[f64]| Tally {
                    sums: a.to_vec(),
                    maxima: b.to_vec(),
                };
                (
                    Some(part(&x.sums[..s], &x.maxima[..m])),
                    Some(part(&x.sums[s..], &x.maxima[m..])),
                )
            }
        }
    }
}

/// `on`, or the part `x` of its tally.
fn part<'a>(on: Sample<'a>, x: &'a Option<Tally>) -> Sample<'a> {
    x.as_ref().map_or(on, Sample::Tally)
}

impl CaseMetrics for Both {
    fn tally(&self, t: f64, s: &Particles, owned: usize) -> Option<Tally> {
        let mut x = self.1.tally(t, s, owned)?;
        let y = self.0.tally(t, s, owned)?;
        x.sums.extend(y.sums);
        x.maxima.extend(y.maxima);
        Some(x)
    }
    fn tally_reach(&self) -> Option<f64> {
        match (self.0.tally_reach(), self.1.tally_reach()) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }
    fn sample(&mut self, t: f64, on: Sample<'_>) {
        let (own, known) = self.split(on);
        self.0.sample(t, part(on, &known));
        self.1.sample(t, part(on, &own));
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
    fn row(&self, t: f64, on: Sample<'_>) -> Vec<f64> {
        let (own, known) = self.split(on);
        let mut r = self.0.row(t, part(on, &known));
        r.extend(self.1.row(t, part(on, &own)));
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

/// The sums of a least-squares line through the fluid particles' pressures
/// that pass `keep`, against the coordinate along `axis`: `[n, Σy, Σp, Σy², Σyp]`.
pub(crate) fn line_sums(s: &Particles, axis: usize, keep: impl Fn(usize) -> bool) -> [f64; 5] {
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
    [n, sy, sp, syy, syp]
}

/// The line `p = a + b y` of [`line_sums`]: (a, b), if two or more points
/// span it.
pub(crate) fn line_fit(sums: &[f64]) -> Option<(f64, f64)> {
    let [n, sy, sp, syy, syp] = <[f64; 5]>::try_from(sums).ok()?;
    let det = n * syy - sy * sy;
    if n < 2.0 || det.abs() < 1e-300 {
        return None;
    }
    let b = (n * syp - sy * sp) / det;
    Some(((sp - b * sy) / n, b))
}

/// Least-squares line `p = a + b y` (`y` the coordinate along `axis`)
/// through the fluid particles' pressures that pass `keep`: (a, b).
pub(crate) fn pressure_line(s: &Particles, axis: usize, keep: impl Fn(usize) -> bool) -> Option<(f64, f64)> {
    line_fit(&line_sums(s, axis, keep))
}
