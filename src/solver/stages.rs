//! The stages of the projection step that are not the PPE: free-surface
//! detection, pressure sources, particle shifting, walls and the time step.
//! Each is a plain function of the state it reads.

use crate::geometry::{Domain, Vec3};
use crate::neighbours::Pair;
use crate::operators::{self, Factors, PairCoefficients};
use crate::pair_list::{par_for_each, PairView, Radial};
use crate::particles::Kind;
use crate::scene::{Pressure, Source};

/// What the PPE sources read, per particle, beside `⟨∇·u*⟩`: `n*/n0`,
/// `n^n/n0` (the last step's) and `(1/n0) Dn*/Dt`; the sources that do not
/// need a field get an empty slice for it.
pub struct SourceFields<'a> {
    pub ratio: &'a [f64],
    pub ratio_prev: &'a [f64],
    pub rate: &'a [f64],
}

/// The PPE right-hand side `s_i` of `⟨∇²P⟩_i = s_i` (paper eqs. 8 and 31):
/// - divergence: `(ρ/Δt) ⟨∇·u*⟩_i`;
/// - density: `−γ (ρ/Δt²) (n*_i − n0)/n0`;
/// - mixed: `(1 − α)(ρ/Δt) ⟨∇·u*⟩_i − α (ρ/Δt²)(n*_i − n0)/n0` (Tanaka & Masunaga 2010);
/// - HS: `−(ρ/Δt)(1/n0) Dn*/Dt` (Khayyer & Gotoh 2009);
/// - ECS: HS `× (1 + |n* − n0|/n0) − (ρ/Δt²)|Δt Dn/Dt/n0| (n* − n0)/n0` (Khayyer & Gotoh 2011);
/// - Kondo & Koshizuka (2011): `−(ρ/Δt²)[(n* − n^n)/n0 + γ (n* − n0)/n0]`.
///
/// In place: `out` holds `⟨∇·u*⟩_i` on entry where the source reads it (the
/// PPE's fill pass sums it there, `PpeSource::Divergence`).
pub fn pressure_source(pc: &Pressure, rho: f64, dt: f64, f: &SourceFields, out: &mut [f64]) {
    let (relaxation, mixed_weight) = (pc.relaxation, pc.mixed_weight);
    let a = rho / dt;
    let b = rho / (dt * dt);
    for (i, o) in out.iter_mut().enumerate() {
        let div_u = *o;
        *o = match pc.source {
            Source::Divergence => a * div_u,
            Source::Density => -relaxation * b * (f.ratio[i] - 1.0),
            Source::Mixed => (1.0 - mixed_weight) * a * div_u - mixed_weight * b * (f.ratio[i] - 1.0),
            Source::Hs => -a * f.rate[i],
            Source::Ecs => {
                let (err, rate) = (f.ratio[i] - 1.0, f.rate[i]);
                -a * (1.0 + err.abs()) * rate - b * (dt * rate).abs() * err
            }
            Source::KondoKoshizuka => -b * ((f.ratio[i] - f.ratio_prev[i]) + relaxation * (f.ratio[i] - 1.0)),
        };
    }
}

/// The interior's density relaxation over the time `τ`: `s_i −= (ρ/(Δt τ))
/// (n*_i/n0 − 1)` at fluid particles off the surface band (`near` false),
/// the mixed source's density term (Tanaka & Masunaga 2010) at weight `Δt/τ`.
pub fn relax_density(rho: f64, dt: f64, tau: f64, (kind, near): (&[Kind], &[bool]), ratio: &[f64], source: &mut [f64]) {
    let b = rho / (dt * tau);
    par_for_each(source, |i, s| {
        if kind[i] == Kind::Fluid && !near[i] {
            *s -= b * (ratio[i] - 1.0);
        }
    });
}

/// The size of a shift: `δr = −D ∇C`, its length capped at `max`.
#[derive(Clone, Copy, Debug)]
pub struct ShiftSize {
    pub d: f64,
    pub max: f64,
}

/// What shifting reads of a particle's pairs, and the pressure gradient
/// that can share their pass: `(⟨∇Π⟩_i, ∇C_i, near_i)`.
pub type ShiftPass = (Vec3, Vec3, bool);

/// Shifting's `∇C_i = Σ_j G_ij s_j (x_j − x_i)` (the gradient of the
/// constant field "1"; Xu, Stansby & Laurence 2009) over every pair, and
/// whether a free-surface fluid particle is among `i`'s neighbours, into
/// `out[i].1` and `out[i].2`. Given `φ`, the same pass also sums the plain
/// gradient `⟨∇φ⟩_i` (eq. 9's) over the list's leading pairs into
/// `out[i].0`, with the bits of [`operators::gradient`] over
/// `pairs.leading()`: one pass of `G_ij` where there were two (issue 10).
/// Without `φ`, `out[i].0` is zero.
pub fn shift_pass<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    ops: &C,
    kind: &[Kind],
    free_surface: Option<&[bool]>,
    gradient_of: Option<&[f64]>,
    out: &mut [ShiftPass],
) {
    par_for_each(out, |_, o| *o = (Vec3::zeros(), Vec3::zeros(), false));
    let combine = |o: &mut ShiftPass, s: ShiftPass| {
        o.0 += s.0;
        o.1 += s.1;
        o.2 |= s.2;
    };
    let s = Factors::of(ops);
    pairs.for_each_weighted_pair_marked(
        (ops, Radial::Grad),
        out,
        ((Vec3::zeros(), Vec3::zeros(), false), combine),
        |p, g, leads, oi, oj| {
            let (i, j) = (p.i as usize, p.j as usize);
            if let (Some(phi), true) = (gradient_of, leads) {
                operators::add_gradient_terms(p, g, phi, &s, &mut oi.0, &mut oj.0);
            }
            oi.1 += (g * s.get(j)) * p.dx;
            oj.1 -= (g * s.get(i)) * p.dx;
            if let Some(fs) = free_surface {
                if fs[i] && kind[i] == Kind::Fluid {
                    oj.2 = true;
                }
                if fs[j] && kind[j] == Kind::Fluid {
                    oi.2 = true;
                }
            }
        },
    );
}

/// Particle shifting `δr_i = −D ∇C_i` from [`shift_pass`]'s `∇C` (`D = A
/// r_e u_max Δt`, Skillen et al. 2013). Near a free surface only the
/// tangential part is kept (Lind et al. 2012). Writes `δr` for fluid
/// particles, zero for the others.
pub fn shifting(kind: &[Kind], free_surface: Option<&[bool]>, size: ShiftSize, pass: &[ShiftPass], out: &mut [Vec3]) {
    let (d_coef, max_shift) = (size.d, size.max);
    par_for_each(out, |i, o| {
        if kind[i] != Kind::Fluid {
            *o = Vec3::zeros();
            return;
        }
        let (_, gc, near) = pass[i];
        let mut dr = -d_coef * gc;
        if let Some(fs) = free_surface {
            if fs[i] || near {
                // Keep the component tangent to the surface, whose normal is ∇C/|∇C|.
                let n = gc.try_normalize(1e-300).unwrap_or_else(Vec3::zeros);
                dr -= dr.dot(&n) * n;
            }
        }
        let len = dr.norm();
        if len > max_shift {
            dr *= max_shift / len;
        }
        *o = dr;
    });
}

/// `(δr · ∇) u` at each particle, with the gradient operator of the scheme:
/// the first-order Taylor correction of the velocity of a shifted particle.
pub fn shift_velocity<C: PairCoefficients + ?Sized>(
    pairs: PairView<'_>,
    ops: &C,
    dim: usize,
    (u, dr): (&[Vec3], &[Vec3]),
    out: &mut [Vec3],
) {
    operators::directional_derivative(pairs, u, dr, dim, ops, out);
}

/// Walls as half-planes: a fluid particle beyond one has crossed the wall.
#[derive(Clone, Debug)]
pub struct WallPlane {
    pub axis: usize,
    /// The wall particles' line; fluid lies on the `inside` side.
    pub at: f64,
    /// +1 when the fluid is at larger coordinates.
    pub inside: f64,
}

impl WallPlane {
    /// Where a fluid particle's centre is kept, `margin` inside the line.
    fn limit(&self, margin: f64) -> f64 {
        self.at + self.inside * margin
    }
}

/// The mirror image of `x` in the walls it lies beyond: each wall's boundary
/// is `l0/2` inside its wall particles' line (the fluid's first row mirrors the
/// wall particles, the second the first dummies, and so on).
pub fn mirror_point(planes: &[WallPlane], l0: f64, x: &Vec3) -> Vec3 {
    let mut m = *x;
    for w in planes {
        let boundary = w.at + 0.5 * l0 * w.inside;
        if (m[w.axis] - boundary) * w.inside < 0.0 {
            m[w.axis] = 2.0 * boundary - m[w.axis];
        }
    }
    m
}

/// No-slip by mirrored velocities (after Morris, Fox & Zhu 1997): each wall
/// or dummy particle takes minus the fluid velocity at its mirror image in the
/// wall, so that the velocity interpolates to zero on the wall itself rather
/// than on the wall particles' line. `fluid_velocity_at` interpolates the
/// fluid velocity at a point (`None` where no fluid is near).
pub fn mirror_wall_velocities(
    planes: &[WallPlane],
    l0: f64,
    kind: &[Kind],
    x: &[Vec3],
    u: &mut [Vec3],
    fluid_velocity_at: impl Fn(&Vec3) -> Option<Vec3> + Sync,
) {
    par_for_each(&mut u[..x.len()], |i, u| {
        if kind[i] != Kind::Fluid {
            let m = mirror_point(planes, l0, &x[i]);
            *u = fluid_velocity_at(&m).map_or(Vec3::zeros(), |v| -v);
        }
    });
}

/// Puts back every fluid particle that crossed a wall's limit, `margin`
/// inside its particles' line (mirrored to the fluid side, normal velocity
/// reversed and damped), and returns how many. Particles more than `deep`
/// beyond the limit after this step are listed in `inside` by index:
/// putting them back hides a wall that failed to stop them.
pub fn enforce_walls(
    planes: &[WallPlane],
    kind: &[Kind],
    (x, u): (&mut [Vec3], &mut [Vec3]),
    margin: f64,
    deep: f64,
    inside: &mut Vec<usize>,
) -> usize {
    let mut crossed = 0;
    inside.clear();
    // A particle at rest on the lattice sits on the limit (margin l0): a
    // round-off beyond it is no crossing, or the reversed velocity would
    // hinge on the last bit of a position.
    let tolerance = 1e-9 * margin;
    for i in 0..x.len() {
        if kind[i] != Kind::Fluid {
            continue;
        }
        for w in planes {
            let limit = w.limit(margin);
            let depth = (limit - x[i][w.axis]) * w.inside;
            if depth > tolerance {
                if depth > deep && inside.last() != Some(&i) {
                    inside.push(i);
                }
                x[i][w.axis] = limit + w.inside * depth.min(margin);
                if u[i][w.axis] * w.inside < 0.0 {
                    u[i][w.axis] *= -0.2;
                }
                crossed += 1;
            }
        }
    }
    crossed
}

/// Trims each fluid particle's shift `δr` so that it does not carry the
/// particle beyond a wall's limit (`at + inside · margin`, where
/// [`enforce_walls`] would put it back): the part of `δr` towards the wall
/// past the limit is dropped (none of it if the particle is past it
/// already). The shift that is made is then the one the velocity's
/// correction `(δr·∇)u` reads: a shift into the wall that the wall undoes
/// would carry the velocity from beyond the fluid, read by a one-sided
/// gradient there.
pub fn limit_shift_at_walls(planes: &[WallPlane], kind: &[Kind], x: &[Vec3], margin: f64, shift: &mut [Vec3]) {
    par_for_each(shift, |i, s| {
        if kind[i] != Kind::Fluid {
            return;
        }
        for w in planes {
            let inward = -s[w.axis] * w.inside;
            if inward <= 0.0 {
                continue;
            }
            // How far the shift goes past the limit, towards the wall.
            let past = (w.limit(margin) - (x[i][w.axis] + s[w.axis])) * w.inside;
            if past > 0.0 {
                s[w.axis] += w.inside * past.min(inward);
            }
        }
    });
}

/// Puts back every fluid particle that entered a solid wall (the region of
/// `solid`'s shapes) onto its surface along the distance's gradient, normal
/// velocity reversed and damped as at a plane wall; returns how many.
/// Particles deeper than `deep` are listed in `inside` (a wall that failed).
pub fn enforce_solid(
    solid: &[crate::scene::Shape],
    d: usize,
    kind: &[Kind],
    (x, u): (&mut [Vec3], &mut [Vec3]),
    deep: f64,
    inside: &mut Vec<usize>,
) -> usize {
    use crate::scene::shapes::{region_bounds, region_distance};
    let Some((lo, hi)) = region_bounds(solid, d) else {
        return 0;
    };
    let h = 1e-6 * deep;
    let mut crossed = 0;
    for i in 0..x.len() {
        if kind[i] != Kind::Fluid || (0..d).any(|k| x[i][k] < lo[k] || x[i][k] > hi[k]) {
            continue;
        }
        let q = region_distance(solid, &x[i], d);
        if q >= 0.0 {
            continue;
        }
        let mut n = Vec3::zeros();
        for k in 0..d {
            let (mut a, mut b) = (x[i], x[i]);
            a[k] += h;
            b[k] -= h;
            n[k] = region_distance(solid, &a, d) - region_distance(solid, &b, d);
        }
        let norm = n.norm();
        if norm == 0.0 {
            continue;
        }
        n /= norm;
        if -q > deep && inside.last() != Some(&i) {
            inside.push(i);
        }
        x[i] += -q * n;
        let un = u[i].dot(&n);
        if un < 0.0 {
            u[i] -= 1.2 * un * n;
        }
        crossed += 1;
    }
    crossed
}

/// Koshizuka's collision model (Koshizuka & Oka 1996; textbook code): two
/// particles closer than `distance` that approach each other exchange the
/// normal part of their relative velocity with restitution `e`. Fixed
/// particles (walls, dummies) do not move: the fluid particle takes it all.
/// Pairs are taken in the order of their particles' ids (a collision
/// changes the velocities the next one sees), so the result does not depend
/// on how particles are numbered or divided among ranks.
/// Returns how many pairs collided.
pub fn collisions(pairs: PairView<'_>, (id, kind): (&[u32], &[Kind]), u: &mut [Vec3], distance: f64, e: f64) -> usize {
    let key = |p: &Pair| {
        let (a, b) = (id[p.i as usize], id[p.j as usize]);
        (a.min(b), a.max(b))
    };
    // Every pair read, few kept: on every core (the order of `close` does not
    // matter, it is sorted by the ids next). `r < distance` only where `r²`
    // is below `distance²` (and its rounding): the square root only there.
    let below = distance * distance * (1.0 + 1e-12);
    let mut close: Vec<Pair> = pairs.par_filter(|p| p.dx.norm_squared() < below && p.r() < distance && p.r() > 0.0);
    close.sort_unstable_by_key(|p| key(p));
    let mut count = 0;
    for p in close {
        let (i, j) = (p.i as usize, p.j as usize);
        let (fi, fj) = (kind[i] == Kind::Fluid, kind[j] == Kind::Fluid);
        if !fi && !fj {
            continue;
        }
        let n = p.dx / p.r(); // from i to j
        let approach = (u[i] - u[j]).dot(&n);
        if approach <= 0.0 {
            continue;
        }
        count += 1;
        if fi && fj {
            // Equal masses: each loses (1 + e)/2 of the normal relative velocity.
            let dv = 0.5 * (1.0 + e) * approach * n;
            u[i] -= dv;
            u[j] += dv;
        } else if fi {
            u[i] -= (1.0 + e) * approach * n;
        } else {
            u[j] += (1.0 + e) * approach * n;
        }
    }
    count
}

/// The time step: Courant `C l0 / u_max` and the viscous limit `D l0² / ν`,
/// capped by `dt_max`.
pub fn time_step(courant: f64, diffusion: f64, l0: f64, u_max: f64, nu: f64, dt_max: Option<f64>) -> f64 {
    let mut dt = f64::INFINITY;
    if u_max > 0.0 {
        dt = dt.min(courant * l0 / u_max);
    }
    if nu > 0.0 {
        dt = dt.min(diffusion * l0 * l0 / nu);
    }
    if let Some(m) = dt_max {
        dt = dt.min(m);
    }
    dt
}

/// Keeps periodic positions inside the box.
pub fn wrap_periodic(domain: &Domain, x: &mut [Vec3]) {
    if domain.periodic.iter().any(|&p| p) {
        x.iter_mut().for_each(|x| domain.wrap(x));
    }
}

#[cfg(test)]
mod tests {
    use super::{limit_shift_at_walls, WallPlane};
    use crate::geometry::Vec3;
    use crate::particles::Kind;

    /// A wall at x = 0 (fluid at x > 0) with its limit at 0.5: the part of a
    /// shift past the limit is dropped, the rest of it kept.
    #[test]
    fn a_shift_stops_at_the_walls_limit() {
        let wall = [WallPlane {
            axis: 0,
            at: 0.0,
            inside: 1.0,
        }];
        let x = [
            Vec3::new(0.5, 1.0, 0.0), // at the limit
            Vec3::new(0.6, 1.0, 0.0), // inside, shifted past the limit
            Vec3::new(0.6, 1.0, 0.0), // shifted away from the wall
            Vec3::new(0.4, 1.0, 0.0), // past the limit already
            Vec3::new(0.5, 1.0, 0.0), // a wall particle
        ];
        let kind = [Kind::Fluid, Kind::Fluid, Kind::Fluid, Kind::Fluid, Kind::Wall];
        let mut shift = [
            Vec3::new(-0.01, 0.02, 0.0),
            Vec3::new(-0.25, 0.02, 0.0),
            Vec3::new(0.05, 0.02, 0.0),
            Vec3::new(-0.01, 0.02, 0.0),
            Vec3::new(-0.01, 0.02, 0.0),
        ];
        limit_shift_at_walls(&wall, &kind, &x, 0.5, &mut shift);
        assert_eq!(shift[0], Vec3::new(0.0, 0.02, 0.0));
        assert!((shift[1].x + 0.1).abs() < 1e-15 && shift[1].y == 0.02, "{:?}", shift[1]);
        assert_eq!(shift[2], Vec3::new(0.05, 0.02, 0.0));
        assert_eq!(shift[3], Vec3::new(0.0, 0.02, 0.0));
        assert_eq!(shift[4], Vec3::new(-0.01, 0.02, 0.0));
    }
}
