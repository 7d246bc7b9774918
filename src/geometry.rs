//! Points, dimensions and the computational box shared by every module.

/// A point or vector. 2D runs keep `z = 0` (and never read it).
pub type Vec3 = nalgebra::Vector3<f64>;

/// Spatial dimension `d` of a run: 2 or 3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Dim {
    #[serde(rename = "2")]
    Two,
    #[serde(rename = "3")]
    Three,
}

impl Dim {
    pub fn new(d: usize) -> Option<Dim> {
        match d {
            2 => Some(Dim::Two),
            3 => Some(Dim::Three),
            _ => None,
        }
    }
    /// `d` as a number.
    pub fn d(self) -> usize {
        match self {
            Dim::Two => 2,
            Dim::Three => 3,
        }
    }
    pub fn df(self) -> f64 {
        self.d() as f64
    }
    /// `S_d`, the measure of the unit sphere: 2π in 2D, 4π in 3D (docs/MATH.md, Notation).
    pub fn sphere_measure(self) -> f64 {
        match self {
            Dim::Two => 2.0 * std::f64::consts::PI,
            Dim::Three => 4.0 * std::f64::consts::PI,
        }
    }
}

/// An axis-aligned box `[lo, hi]`, with each direction periodic or not.
#[derive(Clone, Debug, PartialEq)]
pub struct Domain {
    pub dim: Dim,
    pub lo: Vec3,
    pub hi: Vec3,
    pub periodic: [bool; 3],
    /// Open above (beyond `hi` along the last axis, y in 2D and z in 3D, the
    /// side gravity points away from): an open
    /// tank's spray may fly over the box and fall back. The cell list bins such a
    /// particle into the top row, which keeps every pair (clamping never
    /// separates neighbours), so nothing but [`Domain::contains`] changes.
    pub open_above: bool,
}

impl Domain {
    pub fn new(dim: Dim, lo: Vec3, hi: Vec3, periodic: [bool; 3]) -> Domain {
        Domain {
            dim,
            lo,
            hi,
            periodic,
            open_above: false,
        }
    }
    /// The same box, open above.
    pub fn open_above(self) -> Domain {
        Domain {
            open_above: true,
            ..self
        }
    }
    pub fn length(&self) -> Vec3 {
        self.hi - self.lo
    }
    /// `b − a` under the minimum-image convention in the periodic directions.
    #[inline]
    pub fn delta(&self, a: &Vec3, b: &Vec3) -> Vec3 {
        let mut d = b - a;
        for k in 0..self.dim.d() {
            if self.periodic[k] {
                let l = self.hi[k] - self.lo[k];
                d[k] -= l * (d[k] / l).round();
            }
        }
        d
    }
    /// Maps a point back into the box along the periodic directions.
    #[inline]
    pub fn wrap(&self, x: &mut Vec3) {
        for k in 0..self.dim.d() {
            if self.periodic[k] {
                let l = self.hi[k] - self.lo[k];
                x[k] = self.lo[k] + (x[k] - self.lo[k]).rem_euclid(l);
            }
        }
    }
    /// True when `x` lies inside the box (periodic directions always are; an
    /// open box has no upper bound along the last axis).
    pub fn contains(&self, x: &Vec3) -> bool {
        let up = self.dim.d() - 1;
        (0..self.dim.d())
            .all(|k| self.periodic[k] || (x[k] >= self.lo[k] && (x[k] <= self.hi[k] || (k == up && self.open_above))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_open_box_has_no_ceiling_and_nothing_else_changes() {
        let closed = Domain::new(Dim::Two, Vec3::zeros(), Vec3::new(1.0, 2.0, 0.0), [false; 3]);
        let open = closed.clone().open_above();
        let above = Vec3::new(0.5, 7.0, 0.0);
        assert!(!closed.contains(&above));
        assert!(open.contains(&above));
        for x in [
            Vec3::new(-0.1, 1.0, 0.0),
            Vec3::new(1.1, 1.0, 0.0),
            Vec3::new(0.5, -0.1, 0.0),
        ] {
            assert!(
                !closed.contains(&x) && !open.contains(&x),
                "{x:?} is outside either box"
            );
        }
        assert!(open.contains(&Vec3::new(0.5, 1.0, 0.0)));
    }
}
