//! Failure detection after every step: NaN or Inf in any field, a particle
//! outside the domain, a particle that went through a wall, a collapse of
//! number density. A failure names the
//! step, the time, the particles and the reason.

use crate::geometry::{Domain, Vec3};
use crate::particles::{Kind, Particles};
use rayon::prelude::*;
use std::fmt;

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq)]
pub struct Failure {
    pub step: usize,
    pub time: f64,
    pub reason: String,
    /// Ids of (up to ten of) the particles involved.
    pub particles: Vec<u32>,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "step {} (t = {:.6e} s): {}", self.step, self.time, self.reason)?;
        if !self.particles.is_empty() {
            write!(f, " [particle ids: {:?}]", self.particles)?;
        }
        Ok(())
    }
}

impl std::error::Error for Failure {}

fn first_ids(state: &Particles, bad: impl Iterator<Item = usize>) -> (usize, Vec<u32>) {
    let mut count = 0;
    let mut ids = Vec::new();
    for i in bad {
        count += 1;
        if ids.len() < 10 {
            ids.push(state.id[i]);
        }
    }
    (count, ids)
}

/// The default speed limit of a run: ten times its velocity scale, the
/// largest initial fluid speed or the free-fall speed `√(2 |f| L)` over the
/// fluid's initial extent `L` along the body force `f`, whichever is larger.
/// A particle thrown up by an impact reaches two to three times the free-fall
/// speed (measured on the dam breaks); ten times is a blow-up. `∞` when the
/// scene has neither a flow nor a force.
pub fn default_speed_limit(state: &Particles, body_force: &Vec3) -> f64 {
    let fluid = || (0..state.len()).filter(|&i| state.kind[i] == Kind::Fluid);
    let u0 = super::max_speed(state);
    let g = body_force.norm();
    let fall = if g > 0.0 {
        let e = body_force / g;
        let (lo, hi) = fluid().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), i| {
            let s = state.x[i].dot(&e);
            (lo.min(s), hi.max(s))
        });
        if hi > lo {
            (2.0 * g * (hi - lo)).sqrt()
        } else {
            0.0
        }
    } else {
        0.0
    };
    let scale = u0.max(fall);
    if scale > 0.0 {
        10.0 * scale
    } else {
        f64::INFINITY
    }
}

/// Checks the state after a step; `n_max` bounds `n/n0` (particles piling
/// up), `speed_limit` the fluid's speed; `inside_wall` lists the particles
/// (indices) the step found inside a wall (`StepReport::inside_wall`).
pub fn check(
    state: &Particles,
    domain: &Domain,
    (step, time): (usize, f64),
    inside_wall: &[usize],
    (n_max, speed_limit): (f64, f64),
) -> Result<(), Failure> {
    // The usual answer, all well, from one pass on every core over the very
    // tests below; the report, in its order of reasons, only when a particle
    // fails one of them.
    let suspect = |i: usize| {
        let finite = state.x[i].iter().all(|v| v.is_finite())
            && state.u[i].iter().all(|v| v.is_finite())
            && state.p[i].is_finite();
        let fluid = state.kind[i] == Kind::Fluid;
        !finite || (fluid && (!domain.contains(&state.x[i]) || state.u[i].norm() > speed_limit || state.n[i] > n_max))
    };
    if inside_wall.is_empty() && !(0..state.len()).into_par_iter().with_min_len(4096).any(suspect) {
        return Ok(());
    }
    let fail = |reason: String, particles: Vec<u32>| {
        Err(Failure {
            step,
            time,
            reason,
            particles,
        })
    };
    let (c, ids) = first_ids(
        state,
        (0..state.len()).filter(|&i| {
            !(state.x[i].iter().all(|v| v.is_finite())
                && state.u[i].iter().all(|v| v.is_finite())
                && state.p[i].is_finite())
        }),
    );
    if c > 0 {
        return fail(
            format!("NaN or Inf in position, velocity or pressure of {c} particle(s)"),
            ids,
        );
    }
    let (c, ids) = first_ids(
        state,
        (0..state.len()).filter(|&i| state.kind[i] == Kind::Fluid && !domain.contains(&state.x[i])),
    );
    if c > 0 {
        return fail(format!("{c} particle(s) left the domain"), ids);
    }
    if !inside_wall.is_empty() {
        let (c, ids) = first_ids(state, inside_wall.iter().copied());
        return fail(
            format!(
                "{c} particle(s) inside a wall: more than l0 beyond the wall particles' line after the step \
                 (the wall pressure did not stop them; reduce the time step)"
            ),
            ids,
        );
    }
    let (c, ids) = first_ids(
        state,
        (0..state.len()).filter(|&i| state.kind[i] == Kind::Fluid && state.u[i].norm() > speed_limit),
    );
    if c > 0 {
        let fastest = super::max_speed(state);
        return fail(
            format!(
                "blow-up: {c} fluid particle(s) faster than the speed limit {speed_limit:.3e} m/s (fastest \
                 {fastest:.3e} m/s; `[time] speed_limit`, default ten times the scene's velocity scale)"
            ),
            ids,
        );
    }
    let (c, ids) = first_ids(
        state,
        (0..state.len()).filter(|&i| state.kind[i] == Kind::Fluid && state.n[i] > n_max),
    );
    if c > 0 {
        return fail(
            format!("number density collapse: {c} particle(s) with n/n0 > {n_max} (particles piled onto each other)"),
            ids,
        );
    }
    Ok(())
}
