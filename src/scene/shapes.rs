//! Scenes as geometry: fluid regions and walls made of shapes, filled on the
//! lattice of the scene's spacing `l0` (sites at `anchor + (i + ½) l0` per
//! axis), in 2D or 3D.
//!
//! A region is an ordered list of shapes combined by signed distance: a
//! shape adds (`min`) or, with `subtract`, removes (`max(a, −b)`) what the
//! shapes before it filled; a site belongs to the region where the combined
//! distance is `≤ 0`. Fluid is one region; solid walls (obstacles) another,
//! filled with wall particles down to `wall_layers · l0` below their surface
//! (the first spacing carries pressure, the rest are dummies). A box
//! container puts its wall layers outside its inside box on every face that
//! is not open, the layer of a site being its L∞ distance from the box in
//! spacings, its cell whole inside the walls (as the built-in cases always
//! had), and gives the mirror walls their planes.

use super::config::{Container, Shape};
use crate::geometry::Vec3;
use crate::particles::Kind;
use crate::solver::WallPlane;

/// The resolved geometry of a scene, in `d` dimensions.
#[derive(Clone, Debug)]
pub struct Geometry {
    pub d: usize,
    pub l0: f64,
    pub layers: usize,
    /// Inside box and, per face (−x, +x, −y, +y, −z, +z), whether it has a wall.
    pub container: Option<(Vec3, Vec3, [bool; 6])>,
    pub fluid: Vec<Shape>,
    pub solid: Vec<Shape>,
    /// The lattice's origin: sites at `anchor + (i + ½) l0`.
    pub anchor: Vec3,
}

/// A point of `d` components as a `Vec3` (zeros beyond `d`).
pub fn point(v: &[f64]) -> Vec3 {
    let mut p = Vec3::zeros();
    for (k, c) in v.iter().enumerate().take(3) {
        p[k] = *c;
    }
    p
}

impl Shape {
    pub fn subtracts(&self) -> bool {
        match self {
            Shape::Box { subtract, .. }
            | Shape::Sphere { subtract, .. }
            | Shape::Ellipsoid { subtract, .. }
            | Shape::Cylinder { subtract, .. }
            | Shape::Polygon { subtract, .. } => *subtract,
        }
    }

    /// The shape's name in the scene file.
    pub fn name(&self) -> &'static str {
        match self {
            Shape::Box { .. } => "box",
            Shape::Sphere { .. } => "sphere",
            Shape::Ellipsoid { .. } => "ellipsoid",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Polygon { .. } => "polygon",
        }
    }

    /// Signed distance from `x` to the surface, negative inside, in the first
    /// `d` coordinates. Exact for boxes, spheres and polygons; for ellipsoids
    /// `(k − 1) min a` with `k² = Σ (x_i/a_i)²`, and for cylinders the
    /// box-like `max` of the radial and axial distances outside an edge:
    /// the sign is exact, the magnitude only sets wall layers.
    pub fn distance(&self, x: &Vec3, d: usize) -> f64 {
        match self {
            Shape::Box { lo, hi, .. } => {
                let (lo, hi) = (point(lo), point(hi));
                let (mut outside, mut inside) = (0.0f64, f64::NEG_INFINITY);
                for k in 0..d {
                    let c = 0.5 * (lo[k] + hi[k]);
                    let q = (x[k] - c).abs() - 0.5 * (hi[k] - lo[k]);
                    outside += q.max(0.0).powi(2);
                    inside = inside.max(q);
                }
                outside.sqrt() + inside.min(0.0)
            }
            Shape::Sphere { centre, radius, .. } => {
                let c = point(centre);
                (0..d).map(|k| (x[k] - c[k]).powi(2)).sum::<f64>().sqrt() - radius
            }
            Shape::Ellipsoid { centre, semi_axes, .. } => {
                let (c, a) = (point(centre), point(semi_axes));
                let k = (0..d).map(|i| ((x[i] - c[i]) / a[i]).powi(2)).sum::<f64>().sqrt();
                let amin = (0..d).map(|i| a[i]).fold(f64::INFINITY, f64::min);
                (k - 1.0) * amin
            }
            Shape::Cylinder {
                centre,
                axis,
                radius,
                length,
                ..
            } => {
                let (c, ax) = (point(centre), axis.index());
                let radial = (0..3)
                    .filter(|&k| k != ax)
                    .map(|k| (x[k] - c[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let (q1, q2) = (radial - radius, (x[ax] - c[ax]).abs() - 0.5 * length);
                (q1.max(0.0).powi(2) + q2.max(0.0).powi(2)).sqrt() + q1.max(q2).min(0.0)
            }
            Shape::Polygon { vertices, .. } => {
                let (px, py) = (x[0], x[1]);
                let n = vertices.len();
                let (mut dist2, mut inside) = (f64::INFINITY, false);
                for i in 0..n {
                    let [ax, ay] = vertices[i];
                    let [bx, by] = vertices[(i + 1) % n];
                    let (ex, ey) = (bx - ax, by - ay);
                    let len2 = ex * ex + ey * ey;
                    let t = if len2 > 0.0 {
                        (((px - ax) * ex + (py - ay) * ey) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    dist2 = dist2.min((px - ax - t * ex).powi(2) + (py - ay - t * ey).powi(2));
                    // Crossing number along +x.
                    if (ay > py) != (by > py) && px < ax + (py - ay) / (by - ay) * ex {
                        inside = !inside;
                    }
                }
                if inside {
                    -dist2.sqrt()
                } else {
                    dist2.sqrt()
                }
            }
        }
    }

    /// The axis-aligned box holding the shape.
    pub fn bounds(&self, d: usize) -> (Vec3, Vec3) {
        let (lo, hi) = match self {
            Shape::Box { lo, hi, .. } => (point(lo), point(hi)),
            Shape::Sphere { centre, radius, .. } => {
                let r = Vec3::from_element(*radius);
                (point(centre) - r, point(centre) + r)
            }
            Shape::Ellipsoid { centre, semi_axes, .. } => {
                (point(centre) - point(semi_axes), point(centre) + point(semi_axes))
            }
            Shape::Cylinder {
                centre,
                axis,
                radius,
                length,
                ..
            } => {
                let mut h = Vec3::from_element(*radius);
                h[axis.index()] = 0.5 * length;
                (point(centre) - h, point(centre) + h)
            }
            Shape::Polygon { vertices, .. } => {
                let mut lo = Vec3::from_element(f64::INFINITY);
                let mut hi = Vec3::from_element(f64::NEG_INFINITY);
                for v in vertices {
                    for k in 0..2 {
                        lo[k] = lo[k].min(v[k]);
                        hi[k] = hi[k].max(v[k]);
                    }
                }
                (lo, hi)
            }
        };
        flatten(lo, hi, d)
    }
}

/// `(lo, hi)` with the components beyond `d` set to zero.
fn flatten(mut lo: Vec3, mut hi: Vec3, d: usize) -> (Vec3, Vec3) {
    for k in d..3 {
        lo[k] = 0.0;
        hi[k] = 0.0;
    }
    (lo, hi)
}

/// The signed distance of a region (its shapes combined in order).
pub fn region_distance(shapes: &[Shape], x: &Vec3, d: usize) -> f64 {
    let mut acc = f64::INFINITY;
    for s in shapes {
        let q = s.distance(x, d);
        acc = if s.subtracts() { acc.max(-q) } else { acc.min(q) };
    }
    acc
}

/// The box holding a region: the union of the boxes of the shapes that add.
pub fn region_bounds(shapes: &[Shape], d: usize) -> Option<(Vec3, Vec3)> {
    shapes
        .iter()
        .filter(|s| !s.subtracts())
        .map(|s| s.bounds(d))
        .reduce(|a, b| {
            (
                Vec3::new(a.0.x.min(b.0.x), a.0.y.min(b.0.y), a.0.z.min(b.0.z)),
                Vec3::new(a.1.x.max(b.1.x), a.1.y.max(b.1.y), a.1.z.max(b.1.z)),
            )
        })
}

impl Geometry {
    /// The container's faces with walls, from the scene's open faces.
    pub fn container_of(c: &Container, d: usize) -> (Vec3, Vec3, [bool; 6]) {
        let mut walled = [false; 6];
        for (f, w) in walled.iter_mut().enumerate().take(2 * d) {
            *w = !c.open.iter().any(|o| {
                let (axis, side) = o.axis_side();
                2 * axis + usize::from(side > 0.0) == f
            });
        }
        let (lo, hi) = flatten(point(&c.lo), point(&c.hi), d);
        (lo, hi, walled)
    }

    /// Every lattice site whose centre lies in the closed box `[lo, hi]`, the
    /// last axis outermost and x innermost.
    pub fn sites(&self, lo: &Vec3, hi: &Vec3, mut f: impl FnMut(Vec3)) {
        let l0 = self.l0;
        let range = |k: usize| -> (i64, i64) {
            if k >= self.d {
                return (0, 0);
            }
            let a = ((lo[k] - self.anchor[k]) / l0 - 0.5 - 1e-9).ceil() as i64;
            let b = ((hi[k] - self.anchor[k]) / l0 - 0.5 + 1e-9).floor() as i64;
            (a, b)
        };
        let (rx, ry, rz) = (range(0), range(1), range(2));
        let at = |k: usize, i: i64| {
            if k >= self.d {
                0.0
            } else {
                self.anchor[k] + (i as f64 + 0.5) * l0
            }
        };
        for kz in rz.0..=rz.1 {
            for jy in ry.0..=ry.1 {
                for ix in rx.0..=rx.1 {
                    f(Vec3::new(at(0, ix), at(1, jy), at(2, kz)));
                }
            }
        }
    }

    /// The L∞ distance of `x` outside the container's inside box, over the
    /// walled faces (0 inside; `None` beyond an open face).
    fn outside_container(&self, x: &Vec3) -> Option<f64> {
        let (lo, hi, walled) = self.container.as_ref()?;
        let mut o = 0.0f64;
        for k in 0..self.d {
            for (side, beyond) in [(2 * k, lo[k] - x[k]), (2 * k + 1, x[k] - hi[k])] {
                if beyond > 0.0 {
                    if !walled[side] {
                        return None;
                    }
                    o = o.max(beyond);
                }
            }
        }
        Some(o)
    }

    /// The container's wall planes (mirror walls), in face order.
    pub fn planes(&self) -> Vec<WallPlane> {
        let half = 0.5 * self.l0;
        let mut planes = Vec::new();
        if let Some((lo, hi, walled)) = &self.container {
            for axis in 0..self.d {
                if walled[2 * axis] {
                    planes.push(WallPlane {
                        axis,
                        at: lo[axis] - half,
                        inside: 1.0,
                    });
                }
                if walled[2 * axis + 1] {
                    planes.push(WallPlane {
                        axis,
                        at: hi[axis] + half,
                        inside: -1.0,
                    });
                }
            }
        }
        planes
    }

    /// Every particle: the fluid (sites of the fluid region), then the
    /// container's walls, then the solids', each in lattice order.
    pub fn fill(&self, mut f: impl FnMut(Kind, Vec3)) {
        let (d, l0) = (self.d, self.l0);
        let t = self.layers as f64 * l0;
        if let Some((lo, hi)) = region_bounds(&self.fluid, d) {
            self.sites(&lo, &hi, |x| {
                if region_distance(&self.fluid, &x, d) <= 0.0 {
                    f(Kind::Fluid, x)
                }
            });
        }
        if let Some((lo, hi, walled)) = &self.container {
            let (mut a, mut b) = (*lo, *hi);
            for k in 0..d {
                if walled[2 * k] {
                    a[k] -= t;
                }
                if walled[2 * k + 1] {
                    b[k] += t;
                }
            }
            // Whole cells only (a site's cell inside `[a, b]`): the outer
            // layer ends at `t`, and a wall stops a whole cell below an open face.
            let half = Vec3::from_element(0.5 * l0);
            self.sites(&(a + half), &(b - half), |x| {
                if let Some(o) = self.outside_container(&x) {
                    if o > 0.0 {
                        let layer = (o / l0 - 0.5).round() as usize;
                        f(if layer == 0 { Kind::Wall } else { Kind::Dummy }, x)
                    }
                }
            });
        }
        if let Some((lo, hi)) = region_bounds(&self.solid, d) {
            self.sites(&lo, &hi, |x| {
                let depth = -region_distance(&self.solid, &x, d);
                // A site inside the container's walls is already one of them.
                let in_container_wall = self.outside_container(&x).is_some_and(|o| o > 0.0);
                if depth >= 0.0 && depth < t && !in_container_wall {
                    f(if depth < l0 { Kind::Wall } else { Kind::Dummy }, x)
                }
            });
        }
    }

    /// An upper bound of the lattice sites [`Geometry::fill`] visits (the
    /// boxes of the fluid, the container with its walls and the solids).
    pub fn sites_bound(&self) -> f64 {
        let t = self.layers as f64 * self.l0;
        let sites = |lo: Vec3, hi: Vec3, pad: f64| -> f64 {
            (0..self.d)
                .map(|k| ((hi[k] - lo[k] + 2.0 * pad) / self.l0).max(0.0) + 1.0)
                .product()
        };
        let mut n = 0.0;
        if let Some((lo, hi)) = region_bounds(&self.fluid, self.d) {
            n += sites(lo, hi, 0.0);
        }
        if let Some((lo, hi, _)) = &self.container {
            n += sites(*lo, *hi, t);
        }
        if let Some((lo, hi)) = region_bounds(&self.solid, self.d) {
            n += sites(lo, hi, 0.0);
        }
        n
    }

    /// Particles by kind: `(fluid, all)`, counted without storing them.
    pub fn count(&self) -> (u64, u64) {
        let (mut fluid, mut all) = (0u64, 0u64);
        self.fill(|k, _| {
            all += 1;
            fluid += u64::from(k == Kind::Fluid);
        });
        (fluid, all)
    }

    /// What is wrong with the geometry, as (key, reason): a fluid shape with
    /// no lattice site, fluid outside the container or inside a wall, an empty solid.
    pub fn check(&self) -> Result<(), (String, String)> {
        let (d, l0) = (self.d, self.l0);
        for (i, s) in self.fluid.iter().enumerate() {
            let (lo, hi) = s.bounds(d);
            let mut n = 0u64;
            self.sites(&lo, &hi, |x| n += u64::from(s.distance(&x, d) <= 0.0));
            if n == 0 {
                return Err((
                    format!("case.fluid[{i}]"),
                    format!(
                        "this {} holds no lattice site of spacing {l0} m (smaller than a spacing, or between sites)",
                        s.name()
                    ),
                ));
            }
        }
        for (i, s) in self.solid.iter().enumerate() {
            let (lo, hi) = s.bounds(d);
            let mut n = 0u64;
            self.sites(&lo, &hi, |x| n += u64::from(s.distance(&x, d) <= 0.0));
            if n == 0 {
                return Err((
                    format!("case.solid[{i}]"),
                    format!("this {} holds no lattice site of spacing {l0} m", s.name()),
                ));
            }
        }
        let mut bad: Option<(String, String)> = None;
        if let Some((lo, hi)) = region_bounds(&self.fluid, d) {
            self.sites(&lo, &hi, |x| {
                if bad.is_some() || region_distance(&self.fluid, &x, d) > 0.0 {
                    return;
                }
                let shape = self
                    .fluid
                    .iter()
                    .position(|s| !s.subtracts() && s.distance(&x, d) <= 0.0)
                    .unwrap_or(0);
                let at = format!(
                    "({:.6}, {:.6}{})",
                    x.x,
                    x.y,
                    if d == 3 { format!(", {:.6}", x.z) } else { String::new() }
                );
                if self.container.is_some() && self.outside_container(&x) != Some(0.0) {
                    bad = Some((
                        format!("case.fluid[{shape}]"),
                        format!("fluid at {at} lies outside the container's inside box (case.container)"),
                    ));
                } else if !self.solid.is_empty() && region_distance(&self.solid, &x, d) <= 0.0 {
                    bad = Some((
                        format!("case.fluid[{shape}]"),
                        format!(
                            "fluid at {at} lies inside a solid wall (case.solid): subtract the solid from the fluid"
                        ),
                    ));
                }
            });
        }
        bad.map_or(Ok(()), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::config::Axis;

    fn geometry(d: usize, l0: f64, fluid: Vec<Shape>) -> Geometry {
        Geometry {
            d,
            l0,
            layers: 3,
            container: None,
            fluid,
            solid: Vec::new(),
            anchor: Vec3::zeros(),
        }
    }

    fn bx(lo: &[f64], hi: &[f64], subtract: bool) -> Shape {
        Shape::Box {
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            subtract,
        }
    }

    /// Each shape fills its area or volume within one layer of particles:
    /// `|N l0^d − V| ≤ S l0` (the surface `S` times one spacing) — in fact
    /// far closer, the lattice's error on a smooth shape being a fraction of that.
    #[test]
    fn each_shape_fills_its_area_or_volume_within_one_layer() {
        use std::f64::consts::PI;
        let l0 = 0.01;
        let cases: Vec<(usize, Shape, f64, f64)> = vec![
            (2, bx(&[0.0, 0.0], &[0.3, 0.2], false), 0.06, 1.0),
            (
                2,
                Shape::Sphere {
                    centre: vec![0.5, 0.5],
                    radius: 0.137,
                    subtract: false,
                },
                PI * 0.137f64.powi(2),
                2.0 * PI * 0.137,
            ),
            (
                2,
                Shape::Ellipsoid {
                    centre: vec![0.5, 0.5],
                    semi_axes: vec![0.2, 0.1],
                    subtract: false,
                },
                PI * 0.2 * 0.1,
                2.0 * PI * ((0.04 + 0.01) / 2.0f64).sqrt(),
            ),
            (
                2,
                Shape::Polygon {
                    vertices: vec![[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]],
                    subtract: false,
                },
                0.045,
                0.6 + 0.3 * 2.0f64.sqrt(),
            ),
            (
                3,
                Shape::Sphere {
                    centre: vec![0.5, 0.5, 0.5],
                    radius: 0.1,
                    subtract: false,
                },
                4.0 / 3.0 * PI * 1e-3,
                4.0 * PI * 0.01,
            ),
            (
                3,
                Shape::Cylinder {
                    centre: vec![0.5, 0.5, 0.5],
                    axis: Axis::Z,
                    radius: 0.08,
                    length: 0.15,
                    subtract: false,
                },
                PI * 0.0064 * 0.15,
                2.0 * PI * 0.08 * 0.15 + 2.0 * PI * 0.0064,
            ),
            (
                3,
                bx(&[0.0, 0.0, 0.0], &[0.2, 0.1, 0.05], false),
                0.001,
                2.0 * (0.02 + 0.01 + 0.005),
            ),
        ];
        for (d, shape, volume, surface) in cases {
            let g = geometry(d, l0, vec![shape.clone()]);
            let (n, all) = g.count();
            assert_eq!(n, all);
            let filled = n as f64 * l0.powi(d as i32);
            assert!(
                (filled - volume).abs() <= surface * l0,
                "{}: {filled} against {volume} (one layer {})",
                shape.name(),
                surface * l0
            );
        }
    }

    #[test]
    fn a_difference_removes_the_second_shape_and_a_union_counts_overlap_once() {
        let l0 = 0.01;
        // A 0.4 × 0.4 square less a centred 0.2 × 0.2 one: 1600 − 400 sites.
        let g = geometry(
            2,
            l0,
            vec![bx(&[0.0, 0.0], &[0.4, 0.4], false), bx(&[0.1, 0.1], &[0.3, 0.3], true)],
        );
        assert_eq!(g.count().0, 1200);
        // Two overlapping squares: 400 + 400 − 100.
        let g = geometry(
            2,
            l0,
            vec![bx(&[0.0, 0.0], &[0.2, 0.2], false), bx(&[0.1, 0.1], &[0.3, 0.3], false)],
        );
        assert_eq!(g.count().0, 700);
    }

    #[test]
    fn container_walls_are_layers_outside_the_closed_faces() {
        let l0 = 0.1;
        let mut g = geometry(2, l0, vec![bx(&[0.0, 0.0], &[1.0, 0.5], false)]);
        g.container = Some((
            Vec3::zeros(),
            Vec3::new(1.0, 1.0, 0.0),
            [true, true, true, false, false, false],
        ));
        let (mut wall, mut dummy) = (0, 0);
        g.fill(|k, _| match k {
            Kind::Wall => wall += 1,
            Kind::Dummy => dummy += 1,
            Kind::Fluid => {}
        });
        // Layer k of an open-top tank of 10 × 10 cells: 10 + 2·10 + 2(k+1)... layer 0: 10 + 2·10 + 2 corners.
        assert_eq!(wall, 10 + 2 * 10 + 2);
        let all = (10 + 6) * (10 + 3) - 100;
        assert_eq!(wall + dummy, all);
        assert_eq!(g.planes().len(), 3);
        assert!(g.check().is_ok());
        // Fluid above the tank is refused, naming the shape.
        g.fluid.push(bx(&[0.0, 0.9], &[0.3, 1.2], false));
        let (key, why) = g.check().unwrap_err();
        assert_eq!(key, "case.fluid[1]");
        assert!(why.contains("outside the container"), "{why}");
    }

    #[test]
    fn fluid_inside_a_solid_and_empty_shapes_are_refused() {
        let l0 = 0.01;
        let mut g = geometry(2, l0, vec![bx(&[0.0, 0.0], &[0.5, 0.5], false)]);
        g.solid = vec![Shape::Sphere {
            centre: vec![0.25, 0.25],
            radius: 0.05,
            subtract: false,
        }];
        let (key, why) = g.check().unwrap_err();
        assert_eq!(key, "case.fluid[0]");
        assert!(why.contains("inside a solid"), "{why}");
        g.fluid.push(g.solid[0].clone().with_subtract());
        assert!(g.check().is_ok());
        // Solid particles: a ring three spacings deep (disc of radius 5 l0).
        let wall = {
            let mut n = 0;
            g.fill(|k, _| n += usize::from(k != Kind::Fluid));
            n
        };
        assert!(wall > 0);
        let mut tiny = geometry(2, l0, vec![bx(&[0.001, 0.001], &[0.004, 0.004], false)]);
        tiny.layers = 3;
        let (key, why) = tiny.check().unwrap_err();
        assert_eq!(key, "case.fluid[0]");
        assert!(why.contains("no lattice site"), "{why}");
    }

    impl Shape {
        fn with_subtract(self) -> Shape {
            match self {
                Shape::Sphere { centre, radius, .. } => Shape::Sphere {
                    centre,
                    radius,
                    subtract: true,
                },
                s => s,
            }
        }
    }
}
