//! The initial particles of each case: its geometry (`shapes`) filled on the
//! square lattice of spacing `l0` at half-cell offsets, walls as
//! `wall_layers` rows of fixed particles (the first carries pressure, the
//! rest are dummies completing the support), and its initial velocity.

use super::config::{Case, DomainBox, InitialPressure, InitialVelocity, Scene, Shape, Shapes};
use super::shapes::{point, Geometry};
use crate::geometry::{Dim, Domain, Vec3};
use crate::operators::particle_sets::SplitMix64;
use crate::particles::{Kind, Particles};
use crate::solver::WallPlane;
use std::f64::consts::PI;

/// What a run starts from.
#[derive(Clone, Debug)]
pub struct Setup {
    pub particles: Particles,
    pub domain: Domain,
    /// Gravity, the part of the body force with a potential.
    pub gravity: Vec3,
    /// Body force per unit mass (gravity and the channel's driving force).
    pub body_force: Vec3,
    pub dim: Dim,
    /// Any wall particles at all (else the wall stages are skipped).
    pub has_walls: bool,
    /// The wall particles' lines that fluid must not cross.
    pub walls: Vec<WallPlane>,
    /// The solid walls' shapes, which fluid must not enter.
    pub solid: Vec<Shape>,
}

/// The geometry of `scene`: its shapes, or the built-in case's box tank and
/// water, on the lattice anchored at the tank's (or domain's) corner.
pub fn geometry(scene: &Scene) -> Geometry {
    let l0 = scene.spacing;
    let b = |lo: [f64; 2], hi: [f64; 2]| Shape::Box {
        lo: lo.to_vec(),
        hi: hi.to_vec(),
        subtract: false,
    };
    // A 2D tank `[0, w] × [0, h]` with walls on the faces of `walled` (−x, +x, −y, +y).
    let tank = |w: f64, h: f64, walled: [bool; 4]| {
        Some((
            Vec3::zeros(),
            Vec3::new(w, h, 0.0),
            [walled[0], walled[1], walled[2], walled[3], false, false],
        ))
    };
    let (d, layers, container, fluid, solid) = match &scene.case {
        Case::Hydrostatic(c) if c.dimension == 3 => {
            let y = c.breadth.unwrap_or(c.width);
            (
                3,
                c.wall_layers,
                Some((
                    Vec3::zeros(),
                    Vec3::new(c.width, y, c.depth * 1.5),
                    [true, true, true, true, true, false],
                )),
                vec![Shape::Box {
                    lo: vec![0.0; 3],
                    hi: vec![c.width, y, c.depth],
                    subtract: false,
                }],
                vec![],
            )
        }
        Case::Hydrostatic(c) => (
            2,
            c.wall_layers,
            tank(c.width, c.depth * 1.5, [true, true, true, false]),
            vec![b([0.0, 0.0], [c.width, c.depth])],
            vec![],
        ),
        Case::DamBreak(c) => (
            2,
            c.wall_layers,
            tank(c.tank_width, c.tank_height, [true, true, true, false]),
            vec![b([0.0, 0.0], [c.column_width, c.column_height])],
            vec![],
        ),
        Case::TaylorGreen(_) => (2, 0, None, vec![b([0.0, 0.0], [1.0, 1.0])], vec![]),
        Case::Poiseuille(c) => (
            2,
            c.wall_layers,
            tank(c.length, c.width, [false, false, true, true]),
            vec![b([0.0, 0.0], [c.length, c.width])],
            vec![],
        ),
        Case::ClosedTank(c) => (
            2,
            c.wall_layers,
            tank(c.width, c.height, [true; 4]),
            vec![b([0.0, 0.0], [c.width, c.height])],
            vec![],
        ),
        Case::Shapes(c) => (
            c.dimension,
            c.wall_layers.unwrap_or(scene.max_radius().ceil() as usize),
            c.container.as_ref().map(|k| Geometry::container_of(k, c.dimension)),
            c.fluid.clone(),
            c.solid.clone(),
        ),
    };
    let anchor = match (&scene.case, &container) {
        (Case::Shapes(c), None) => c.domain.as_ref().map_or(Vec3::zeros(), |b| point(&b.lo)),
        (_, Some((lo, _, _))) => *lo,
        _ => Vec3::zeros(),
    };
    Geometry {
        d,
        l0,
        layers,
        container,
        fluid,
        solid,
        anchor,
    }
}

/// Particles `scene` will build, counted from its geometry without storing
/// them (the same fill as [`build`]): `(fluid, all)`. Beyond 10¹⁰ lattice
/// sites (a mistyped spacing) the bound on the sites, for both: too many to
/// count one by one, and far too many to run.
pub fn particle_count(scene: &Scene) -> (u64, u64) {
    let geo = geometry(scene);
    let bound = geo.sites_bound();
    if bound > 1e10 {
        return (bound as u64, bound as u64);
    }
    geo.count()
}

/// The initial state of `scene`.
pub fn build(scene: &Scene) -> Setup {
    let l0 = scene.spacing;
    let geo = geometry(scene);
    let d = geo.d;
    let dim = Dim::new(d).expect("validated: dimension 2 or 3");
    let gravity = scene.fluid.gravity.vector(d);
    let mut p = Particles::default();
    geo.fill(|k, x| p.push(k, x, Vec3::zeros()));
    let planes = geo.planes();
    let t = geo.layers as f64 * l0;
    let mut extra_force = Vec3::zeros();
    let domain = match &scene.case {
        Case::Hydrostatic(c) if c.dimension == 3 => {
            let (y, t) = (c.breadth.unwrap_or(c.width), c.wall_layers as f64 * l0);
            Domain::new(
                dim,
                Vec3::from_element(-t),
                Vec3::new(c.width + t, y + t, c.depth * 3.0 + t),
                [false; 3],
            )
            .open_above()
        }
        Case::Hydrostatic(c) => closed_box(dim, c.width, c.depth * 3.0, l0, c.wall_layers).open_above(),
        // Room above the open tank for the run-up jet (a drop thrown up at
        // 2√(2gH) climbs 4H); a drop of spray thrown higher flies over the
        // box and falls back (open above).
        Case::DamBreak(c) => closed_box(
            dim,
            c.tank_width,
            c.tank_height.max(c.column_height) * 5.0,
            l0,
            c.wall_layers,
        )
        .open_above(),
        Case::TaylorGreen(c) => {
            let u0 = c.velocity;
            for i in 0..p.len() {
                p.u[i] = taylor_green(u0, 1.0, &p.x[i]);
            }
            Domain::new(dim, Vec3::zeros(), Vec3::new(1.0, 1.0, 0.0), [true, true, false])
        }
        Case::Poiseuille(c) => {
            extra_force = Vec3::new(c.body_force, 0.0, 0.0);
            Domain::new(
                dim,
                Vec3::new(0.0, -t, 0.0),
                Vec3::new(c.length, c.width + t, 0.0),
                [true, false, false],
            )
        }
        Case::ClosedTank(c) => closed_box(dim, c.width, c.height, l0, c.wall_layers),
        Case::Shapes(c) => {
            for i in 0..p.len() {
                if p.kind[i] == Kind::Fluid {
                    p.u[i] = initial_velocity(&c.velocity, &p.x[i], d);
                }
            }
            shapes_domain(c, &geo, &p, gravity)
        }
    };
    if let Case::Shapes(c) = &scene.case {
        if c.initial_pressure == InitialPressure::Hydrostatic && gravity.norm() > 0.0 {
            // Height against gravity, the surface half a spacing above the highest particle.
            let up = -gravity / gravity.norm();
            let top = (0..p.len())
                .filter(|&i| p.kind[i] == Kind::Fluid)
                .map(|i| p.x[i].dot(&up) + 0.5 * l0)
                .fold(f64::NEG_INFINITY, f64::max);
            for i in 0..p.len() {
                if p.kind[i] == Kind::Fluid {
                    p.p[i] = scene.fluid.density * gravity.norm() * (top - p.x[i].dot(&up));
                }
            }
        }
    }
    if let Some(j) = &scene.jitter {
        let mut rng = SplitMix64::new(j.seed);
        let a = j.amplitude * l0;
        for i in 0..p.len() {
            if p.kind[i] == Kind::Fluid {
                for k in 0..d {
                    p.x[i][k] += a * (2.0 * rng.uniform() - 1.0);
                }
            }
        }
    }
    let has_walls = p.kind.iter().any(|&k| k != Kind::Fluid);
    Setup {
        particles: p,
        domain,
        gravity,
        body_force: gravity + extra_force,
        dim,
        has_walls,
        walls: planes,
        solid: geo.solid.clone(),
    }
}

/// `u = −U cos(2πx/L) sin(2πy/L)`, `v = U sin(2πx/L) cos(2πy/L)`.
fn taylor_green(u0: f64, wavelength: f64, x: &Vec3) -> Vec3 {
    let (a, b) = (2.0 * PI * x.x / wavelength, 2.0 * PI * x.y / wavelength);
    Vec3::new(-u0 * a.cos() * b.sin(), u0 * a.sin() * b.cos(), 0.0)
}

/// The initial velocity field at `x`.
fn initial_velocity(v: &InitialVelocity, x: &Vec3, d: usize) -> Vec3 {
    match v {
        InitialVelocity::Zero => Vec3::zeros(),
        InitialVelocity::Uniform { value } => point(value),
        InitialVelocity::Affine { u0, gradient, x0 } => {
            let (u0, x0) = (
                u0.as_deref().map_or(Vec3::zeros(), point),
                x0.as_deref().map_or(Vec3::zeros(), point),
            );
            let r = x - x0;
            let mut u = u0;
            for (i, row) in gradient.iter().enumerate().take(d) {
                for (j, g) in row.iter().enumerate().take(d) {
                    u[i] += g * r[j];
                }
            }
            u
        }
        InitialVelocity::TaylorGreen { amplitude, wavelength } => taylor_green(*amplitude, *wavelength, x),
    }
}

/// The computational box of a shapes scene: the one given, else the
/// container with its walls (or all particles' box), widened on every side
/// without a wall by the fluid's largest extent, and open above when there is
/// gravity (spray flies over the box and falls back).
/// A given domain has no top (its last axis, up) where gravity acts and
/// that axis is not periodic: fluid may rise above `hi` there.
pub fn open_above(b: &DomainBox, gravity: Vec3, d: usize) -> bool {
    gravity.norm() > 0.0 && !b.periodic.iter().any(|a| a.index() == d - 1)
}

fn shapes_domain(c: &Shapes, geo: &Geometry, p: &Particles, gravity: Vec3) -> Domain {
    let d = geo.d;
    let dim = Dim::new(d).expect("validated");
    if let Some(b) = &c.domain {
        let mut periodic = [false; 3];
        for a in &b.periodic {
            periodic[a.index()] = true;
        }
        let (lo, hi) = (point(&b.lo), point(&b.hi));
        let dom = Domain::new(dim, lo, hi, periodic);
        return if open_above(b, gravity, d) {
            dom.open_above()
        } else {
            dom
        };
    }
    let (mut lo, mut hi) = (Vec3::from_element(f64::INFINITY), Vec3::from_element(f64::NEG_INFINITY));
    let (mut flo, mut fhi) = (lo, hi);
    for i in 0..p.len() {
        for k in 0..d {
            lo[k] = lo[k].min(p.x[i][k] - 0.5 * geo.l0);
            hi[k] = hi[k].max(p.x[i][k] + 0.5 * geo.l0);
            if p.kind[i] == Kind::Fluid {
                flo[k] = flo[k].min(p.x[i][k]);
                fhi[k] = fhi[k].max(p.x[i][k]);
            }
        }
    }
    let extent = (0..d).map(|k| fhi[k] - flo[k] + geo.l0).fold(0.0, f64::max);
    let walled = geo.container.map_or([false; 6], |c| c.2);
    for k in 0..d {
        if !walled[2 * k] {
            lo[k] -= extent;
        }
        if !walled[2 * k + 1] {
            hi[k] += extent;
        }
    }
    for k in d..3 {
        lo[k] = 0.0;
        hi[k] = 0.0;
    }
    let dom = Domain::new(dim, lo, hi, [false; 3]);
    if gravity.norm() > 0.0 {
        dom.open_above()
    } else {
        dom
    }
}

/// The non-periodic box holding a tank of inner size `w × h` and its walls.
fn closed_box(dim: Dim, w: f64, h: f64, l0: f64, layers: usize) -> Domain {
    let t = layers as f64 * l0;
    Domain::new(dim, Vec3::new(-t, -t, 0.0), Vec3::new(w + t, h + t, 0.0), [false; 3])
}

#[cfg(test)]
mod tests {
    use super::{build, SplitMix64};
    use crate::particles::Kind;
    use crate::scene::Scene;

    fn jittered(amplitude: f64, seed: u64) -> Vec<crate::geometry::Vec3> {
        let text = format!(
            "spacing = 0.02\n[case]\nkind = \"hydrostatic\"\nwidth = 0.2\ndepth = 0.1\nwall_layers = 4\n\
             [fluid]\ndensity = 1000.0\ngravity = 9.81\n[method]\nkind = \"mps\"\n[time]\nend = 0.1\n\
             [jitter]\namplitude = {amplitude}\nseed = {seed}\n"
        );
        let s = Scene::parse("t.toml", &text).unwrap();
        let p = build(&s).particles;
        (0..p.len())
            .filter(|&i| p.kind[i] == Kind::Fluid)
            .map(|i| p.x[i])
            .collect()
    }

    #[test]
    fn jitter_is_bounded_seeded_and_reproducible() {
        let (base, a, b, c) = (jittered(0.0, 1), jittered(0.3, 1), jittered(0.3, 1), jittered(0.3, 2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let l0 = 0.02;
        let mut largest = 0.0f64;
        for (x, y) in base.iter().zip(&a) {
            let d = (x - y).abs();
            assert!(d.x <= 0.3 * l0 && d.y <= 0.3 * l0 && d.z == 0.0);
            largest = largest.max(d.x).max(d.y);
        }
        // 100 particles × 2 axes of uniform offsets: the largest is near the bound.
        assert!(largest > 0.25 * l0, "{largest}");
    }

    #[test]
    fn the_particle_count_is_that_of_the_built_scene() {
        let files = crate::scene::shipped_scene_files();
        assert!(files.len() >= 17, "{files:?}");
        for path in files {
            let name = path.display();
            let mut s = Scene::load(&path).unwrap();
            s.spacing *= 2.0;
            if matches!(s.case, crate::scene::Case::TaylorGreen(_)) {
                s.spacing = 0.04;
            }
            let p = build(&s).particles;
            let fluid = p.kind.iter().filter(|&&k| k == Kind::Fluid).count() as u64;
            assert_eq!(super::particle_count(&s), (fluid, p.len() as u64), "{name}");
        }
    }

    #[test]
    fn the_dam_break_as_shapes_has_the_particles_of_the_built_in_case() {
        let load = |name: &str| {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(name);
            build(&Scene::load(&path).unwrap())
        };
        let (a, b) = (load("cases/dam_break.toml"), load("cases/shapes/dam_break.toml"));
        assert_eq!(a.particles.x, b.particles.x);
        assert_eq!(a.particles.kind, b.particles.kind);
        assert_eq!(a.walls.len(), b.walls.len());
        for (p, q) in a.walls.iter().zip(&b.walls) {
            assert_eq!((p.axis, p.at, p.inside), (q.axis, q.at, q.inside));
        }
        assert_eq!(a.gravity, b.gravity);
    }

    #[test]
    fn a_3d_scene_fills_every_axis_and_gravity_points_down_z() {
        let text = "spacing = 0.01\n[case]\nkind = \"shapes\"\ndimension = 3\n\
                    container = { lo = [0.0, 0.0, 0.0], hi = [0.1, 0.05, 0.1], open = [\"+z\"] }\n\
                    [[case.fluid]]\nshape = \"box\"\nlo = [0.0, 0.0, 0.0]\nhi = [0.1, 0.05, 0.04]\n\
                    [fluid]\ndensity = 1000.0\ngravity = 9.81\n[method]\nkind = \"mps\"\n[time]\nend = 0.1\n";
        let s = Scene::parse("t.toml", text).unwrap();
        let setup = build(&s);
        let p = &setup.particles;
        assert_eq!(p.count(Kind::Fluid), 10 * 5 * 4);
        assert_eq!(setup.gravity, crate::geometry::Vec3::new(0.0, 0.0, -9.81));
        // Five walled faces: the mirror planes, and four layers (the default
        // Laplacian reaches r_e = 3.1 l0) below the floor.
        assert_eq!(setup.walls.len(), 5);
        let floor = (0..p.len()).filter(|&i| p.x[i].z < 0.0).count();
        assert_eq!(floor, (10 + 8) * (5 + 8) * 4);
        assert!(setup.domain.open_above);
        assert_eq!(super::particle_count(&s), (200, p.len() as u64));
    }

    #[test]
    fn splitmix64_reference_values() {
        // The first outputs for seed 0 (Vigna's reference splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xe220a8397b1dcdaf);
        assert_eq!(r.next_u64(), 0x6e789e6aa1b965f4);
    }
}
