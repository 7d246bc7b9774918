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
            | Shape::Polygon { subtract, .. }
            | Shape::Mesh { subtract, .. } => *subtract,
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
            Shape::Mesh { .. } => "mesh",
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
            Shape::Mesh { mesh, .. } => mesh.as_ref().map_or(f64::INFINITY, |m| m.distance(x)),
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
            Shape::Mesh { mesh, .. } => mesh.as_ref().map_or((Vec3::zeros(), Vec3::zeros()), |m| (m.lo, m.hi)),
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

/// A closed triangle mesh: its triangles and box.
#[derive(Debug, PartialEq)]
pub struct TriMesh {
    pub triangles: Vec<[Vec3; 3]>,
    pub lo: Vec3,
    pub hi: Vec3,
}

impl TriMesh {
    /// Reads an STL file (`stl_io`, ASCII or binary) and checks that it is
    /// closed: every edge shared by exactly two triangles, once each way.
    pub fn read(path: &std::path::Path) -> Result<TriMesh, String> {
        let bytes = super::read_bounded(path, MESH_BYTES, "a mesh (an STL file)")
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let m = stl_io::read_stl(&mut std::io::Cursor::new(bytes))
            .map_err(|e| format!("{}: not an STL file: {e}", path.display()))?;
        if m.faces.is_empty() {
            return Err(format!("{}: no triangles", path.display()));
        }
        let mut edges = std::collections::HashMap::<(usize, usize), i32>::new();
        for t in &m.faces {
            for k in 0..3 {
                let (a, b) = (t.vertices[k], t.vertices[(k + 1) % 3]);
                *edges.entry((a, b)).or_default() += 1;
            }
        }
        let open = edges
            .iter()
            .filter(|(&(a, b), &n)| n != 1 || edges.get(&(b, a)) != Some(&1))
            .count();
        if open > 0 {
            return Err(format!(
                "{}: the mesh is not closed ({open} of its {} directed edges lack exactly one opposite edge: \
                 a hole, a non-manifold edge or a flipped triangle)",
                path.display(),
                edges.len()
            ));
        }
        let v = |i: usize| {
            let p = m.vertices[i].0;
            Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
        };
        let triangles: Vec<[Vec3; 3]> = m
            .faces
            .iter()
            .map(|t| [v(t.vertices[0]), v(t.vertices[1]), v(t.vertices[2])])
            .collect();
        let (mut lo, mut hi) = (Vec3::from_element(f64::INFINITY), Vec3::from_element(f64::NEG_INFINITY));
        for p in triangles.iter().flatten() {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        Ok(TriMesh { triangles, lo, hi })
    }

    /// Signed distance: the nearest triangle's distance, negative where
    /// the winding number (the triangles' solid angles over 4π, van
    /// Oosterom & Strackee 1983) exceeds ½, whichever way they are oriented.
    pub fn distance(&self, x: &Vec3) -> f64 {
        let (mut d2, mut omega) = (f64::INFINITY, 0.0);
        for [a, b, c] in &self.triangles {
            d2 = d2.min((closest_on_triangle(x, a, b, c) - x).norm_squared());
            let (p, q, r) = (a - x, b - x, c - x);
            let (lp, lq, lr) = (p.norm(), q.norm(), r.norm());
            let num = p.dot(&q.cross(&r));
            let den = lp * lq * lr + p.dot(&q) * lr + q.dot(&r) * lp + r.dot(&p) * lq;
            omega += 2.0 * num.atan2(den);
        }
        let inside = (omega / (4.0 * std::f64::consts::PI)).abs() > 0.5;
        if inside {
            -d2.sqrt()
        } else {
            d2.sqrt()
        }
    }
}

/// The point of triangle `abc` closest to `p` (Ericson, Real-Time Collision
/// Detection, 2005, §5.1.5).
fn closest_on_triangle(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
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
            self.site_range(lo[k], hi[k], k)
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

    /// The first and last index `i` along axis `k` of the sites whose centre,
    /// `anchor + (i + 1/2) l0`, lies in `[lo, hi]`.
    fn site_range(&self, lo: f64, hi: f64, k: usize) -> (i64, i64) {
        let (a, l0) = (self.anchor[k], self.l0);
        let first = ((lo - a) / l0 - 0.5 - 1e-9).ceil() as i64;
        let last = ((hi - a) / l0 - 0.5 + 1e-9).floor() as i64;
        (first, last)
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

    /// The container's wall planes (mirror walls), in face order: each
    /// through the centres of the first lattice sites beyond its face, where
    /// the first layer of wall particles would be, one spacing from the
    /// fluid's outermost sites. A face on the lattice (its distance from the
    /// anchor a whole number of spacings, as in every shipped scene) has it
    /// half a spacing out; a face between sites has it at that site, not
    /// half a spacing out, which would leave the fluid's last layer closer
    /// to its images than to its other neighbours (a tank at rest sloshed).
    pub fn planes(&self) -> Vec<WallPlane> {
        let (half, l0) = (0.5 * self.l0, self.l0);
        let mut planes = Vec::new();
        if let Some((lo, hi, walled)) = &self.container {
            for axis in 0..self.d {
                // The first and last sites inside, as `sites` finds them.
                let a = self.anchor[axis];
                let (first, last) = self.site_range(lo[axis], hi[axis], axis);
                let (first, last) = (first as f64, last as f64);
                let on_lattice = |face: f64, site: f64| ((face - a) / l0 - site).abs() < 1e-6;
                if walled[2 * axis] {
                    let at = if on_lattice(lo[axis], first) {
                        lo[axis] - half
                    } else {
                        a + (first - 0.5) * l0
                    };
                    planes.push(WallPlane { axis, at, inside: 1.0 });
                }
                if walled[2 * axis + 1] {
                    let at = if on_lattice(hi[axis], last + 1.0) {
                        hi[axis] + half
                    } else {
                        a + (last + 1.5) * l0
                    };
                    planes.push(WallPlane { axis, at, inside: -1.0 });
                }
            }
        }
        planes
    }

    /// The container with its walls: its inside box grown by `layers`
    /// spacings beyond each walled face.
    fn walls_box(&self) -> Option<(Vec3, Vec3)> {
        let (lo, hi, walled) = self.container.as_ref()?;
        let t = self.layers as f64 * self.l0;
        let (mut a, mut b) = (*lo, *hi);
        for k in 0..self.d {
            if walled[2 * k] {
                a[k] -= t;
            }
            if walled[2 * k + 1] {
                b[k] += t;
            }
        }
        Some((a, b))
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
        if let Some((a, b)) = self.walls_box() {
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
        for (group, shapes) in [("case.fluid", &self.fluid), ("case.solid", &self.solid)] {
            for (i, s) in shapes.iter().enumerate() {
                let (lo, hi) = s.bounds(d);
                let mut n = 0u64;
                self.sites(&lo, &hi, |x| n += u64::from(s.distance(&x, d) <= 0.0));
                if n == 0 {
                    return Err((
                        format!("{group}[{i}]"),
                        format!(
                            "this {} holds no lattice site of spacing {l0} m (smaller than a spacing, or between sites)",
                            s.name()
                        ),
                    ));
                }
            }
        }
        let outside = |x: &Vec3| self.container.is_some() && self.outside_container(x) != Some(0.0);
        let in_solid = |x: &Vec3| !self.solid.is_empty() && region_distance(&self.solid, x, d) <= 0.0;
        match self.first_fluid_site(|x| outside(x) || in_solid(x)) {
            Some((shape, x)) if outside(&x) => Err((
                format!("case.fluid[{shape}]"),
                format!(
                    "fluid at {} lies outside the container's inside box (case.container)",
                    self.site_text(&x)
                ),
            )),
            Some((shape, x)) => Err((
                format!("case.fluid[{shape}]"),
                format!(
                    "fluid at {} lies inside a solid wall (case.solid): subtract the solid from the fluid",
                    self.site_text(&x)
                ),
            )),
            None => Ok(()),
        }
    }

    /// The first fluid site (lattice order) that `bad` accepts, with the
    /// fluid shape holding it.
    fn first_fluid_site(&self, bad: impl Fn(&Vec3) -> bool) -> Option<(usize, Vec3)> {
        let d = self.d;
        let (lo, hi) = region_bounds(&self.fluid, d)?;
        let mut found = None;
        self.sites(&lo, &hi, |x| {
            if found.is_some() || region_distance(&self.fluid, &x, d) > 0.0 || !bad(&x) {
                return;
            }
            let shape = self
                .fluid
                .iter()
                .position(|s| !s.subtracts() && s.distance(&x, d) <= 0.0)
                .unwrap_or(0);
            found = Some((shape, x));
        });
        found
    }

    /// `(x, y)` or `(x, y, z)`, to the micrometre.
    fn site_text(&self, x: &Vec3) -> String {
        let c: Vec<String> = (0..self.d).map(|k| format!("{:.6}", x[k])).collect();
        format!("({})", c.join(", "))
    }

    /// What lies outside the domain box `lo..hi` (`case.domain`), as (key,
    /// reason): a fluid site, the container's walls or a solid's bounds.
    /// `open_top`: the box has no top along the last axis (gravity, not periodic).
    pub fn check_inside(&self, lo: &Vec3, hi: &Vec3, open_top: bool) -> Result<(), (String, String)> {
        let d = self.d;
        let top = if open_top { d - 1 } else { usize::MAX };
        let box_text = |v: &Vec3| {
            let c: Vec<String> = (0..d).map(|k| format!("{}", v[k])).collect();
            format!("[{}]", c.join(", "))
        };
        let range = format!("lo = {}, hi = {}", box_text(lo), box_text(hi));
        // A box from `a` to `b` sticks out along some axis (by more than
        // round-off: a wall's outer face may be the domain's own).
        let tol = 1e-9 * self.l0;
        let out = |a: &Vec3, b: &Vec3| (0..d).any(|k| a[k] < lo[k] - tol || (k != top && b[k] > hi[k] + tol));
        // A site at the upper bound is outside (along a periodic axis it is its own image).
        let out_point = |x: &Vec3| (0..d).any(|k| x[k] < lo[k] || (k != top && x[k] >= hi[k]));
        if let Some((shape, x)) = self.first_fluid_site(out_point) {
            return Err((
                format!("case.fluid[{shape}]"),
                format!(
                    "fluid at {} lies outside the domain (case.domain: {range}): move the fluid or widen the domain",
                    self.site_text(&x)
                ),
            ));
        }
        if let Some((wlo, whi)) = self.walls_box() {
            if out(&wlo, &whi) {
                return Err((
                    "case.container".into(),
                    format!(
                        "the container with its walls ({} to {}) does not fit in the domain (case.domain: {range})",
                        box_text(&wlo),
                        box_text(&whi)
                    ),
                ));
            }
        }
        for (i, solid) in self.solid.iter().enumerate() {
            let (slo, shi) = solid.bounds(d);
            if !solid.subtracts() && out(&slo, &shi) {
                return Err((
                    format!("case.solid[{i}]"),
                    format!(
                        "this {} reaches outside the domain (case.domain: {range})",
                        solid.name()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The most a mesh file may hold (binary STL: 50 bytes a triangle, so
/// about 10 million triangles).
const MESH_BYTES: u64 = 512 << 20;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::config::Axis;
    use crate::scratch::Scratch;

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

    /// A mirror plane lies where the first layer of wall particles would: one
    /// spacing beyond the fluid's outermost sites, on the lattice or not.
    #[test]
    fn mirror_planes_sit_one_spacing_beyond_the_outermost_sites() {
        let l0 = 0.1;
        for (w, last_site) in [(1.0, 0.95), (1.04, 0.95), (0.97, 0.95), (1.06, 1.05)] {
            let mut g = geometry(2, l0, vec![bx(&[0.0, 0.0], &[w, 0.5], false)]);
            g.container = Some((
                Vec3::zeros(),
                Vec3::new(w, 1.0, 0.0),
                [true, true, true, false, false, false],
            ));
            let mut right = f64::MIN;
            g.fill(|k, x| {
                if k == Kind::Fluid {
                    right = right.max(x.x);
                }
            });
            assert!((right - last_site).abs() < 1e-12, "width {w}: outermost site {right}");
            let planes = g.planes();
            let at =
                |axis: usize, inside: f64| planes.iter().find(|p| p.axis == axis && p.inside == inside).unwrap().at;
            assert!((at(0, -1.0) - (last_site + l0)).abs() < 1e-12, "width {w}: {planes:?}");
            assert!((at(0, 1.0) + 0.5 * l0).abs() < 1e-12 && (at(1, 1.0) + 0.5 * l0).abs() < 1e-12);
        }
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

    /// The 12 triangles of the box `[lo, hi]`, each turned to face outwards.
    fn box_triangles(lo: [f32; 3], hi: [f32; 3]) -> Vec<stl_io::Triangle> {
        let corner = |i: usize| {
            stl_io::Vector::new([
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ])
        };
        let c = Vec3::new(
            0.5 * (lo[0] + hi[0]) as f64,
            0.5 * (lo[1] + hi[1]) as f64,
            0.5 * (lo[2] + hi[2]) as f64,
        );
        let v = |p: stl_io::Vertex| Vec3::new(p.0[0] as f64, p.0[1] as f64, p.0[2] as f64);
        // Faces by corner bits: x = 0/1, y = 0/1, z = 0/1.
        let quads = [
            [0, 2, 6, 4],
            [1, 3, 7, 5],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 1, 3, 2],
            [4, 5, 7, 6],
        ];
        let mut out = Vec::new();
        for q in quads {
            for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                let mut t = t.map(corner);
                let n = (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0])));
                if n.dot(&(v(t[0]) - c)) < 0.0 {
                    t.swap(1, 2);
                }
                out.push(stl_io::Triangle {
                    normal: stl_io::Vector::new([0.0; 3]),
                    vertices: t,
                });
            }
        }
        out
    }

    #[test]
    fn a_closed_mesh_fills_as_its_box_and_an_open_one_is_refused() {
        let dir = Scratch::new("mesh");
        let (lo, hi) = ([0.1f32, 0.1, 0.05], [0.3f32, 0.2, 0.25]);
        let tris = box_triangles(lo, hi);
        let file = dir.join("box.stl");
        let mut f = std::fs::File::create(&file).unwrap();
        stl_io::write_stl(&mut f, tris.iter()).unwrap();
        drop(f);
        let mesh = TriMesh::read(&file).unwrap();
        let l0 = 0.01;
        let m = geometry(
            3,
            l0,
            vec![Shape::Mesh {
                file: file.display().to_string(),
                subtract: false,
                mesh: Some(std::sync::Arc::new(mesh)),
            }],
        );
        let b = geometry(3, l0, vec![bx(&lo.map(f64::from), &hi.map(f64::from), false)]);
        assert_eq!(m.count(), b.count());
        assert_eq!(m.count().0, 20 * 10 * 20);
        // Distances agree with the box's exact ones, inside and out (f32 vertices: 1e-7).
        for x in [
            Vec3::new(0.2, 0.15, 0.15),
            Vec3::new(0.35, 0.15, 0.1),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.12, 0.19, 0.06),
        ] {
            let (dm, db) = (m.fluid[0].distance(&x, 3), b.fluid[0].distance(&x, 3));
            assert!((dm - db).abs() < 1e-6, "{x:?}: mesh {dm}, box {db}");
        }
        // Without one triangle the mesh has a hole.
        let open = dir.join("open.stl");
        let mut f = std::fs::File::create(&open).unwrap();
        stl_io::write_stl(&mut f, tris[..11].iter()).unwrap();
        drop(f);
        let e = TriMesh::read(&open).unwrap_err();
        assert!(e.contains("not closed"), "{e}");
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
