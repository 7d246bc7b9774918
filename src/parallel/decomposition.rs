//! The domain divided among ranks by recursive coordinate bisection: the box
//! is cut across its longest side where the particles split in proportion
//! to the ranks on each side, and each half is cut again, until each rank
//! has a box. Counts come from a histogram summed over the ranks, so every
//! rank computes the same cuts.

use crate::geometry::{Domain, Vec3};
use crate::petsc::Session;
use anyhow::Result;

/// Bins of the histogram a cut is placed in (a cut sits on a bin edge).
const BINS: usize = 4096;

/// One rank's part of the domain: `[lo, hi)` per axis; the outer faces of a
/// non-periodic axis are at ±∞ (a particle past the box still has an owner).
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub lo: Vec3,
    pub hi: Vec3,
}

#[derive(Clone, Debug)]
enum Node {
    Leaf(usize),
    Cut {
        axis: usize,
        at: f64,
        below: Box<Node>,
        above: Box<Node>,
    },
}

/// Which rank owns which part of the domain.
#[derive(Clone, Debug)]
pub struct Decomposition {
    domain: Domain,
    tree: Node,
    parts: Vec<Part>,
}

impl Decomposition {
    /// Cuts the domain for the session's ranks so that each owns about the
    /// same number of the particles `x` (each rank passes its own).
    pub fn balance(session: &Session, domain: &Domain, x: &[Vec3]) -> Result<Decomposition> {
        let d = domain.dim.d();
        let mut lo = Vec3::zeros();
        let mut hi = Vec3::zeros();
        for k in 0..d {
            (lo[k], hi[k]) = if domain.periodic[k] {
                (domain.lo[k], domain.hi[k])
            } else {
                (f64::NEG_INFINITY, f64::INFINITY)
            };
        }
        let mut parts = vec![Part { lo, hi }; session.size()];
        let members: Vec<u32> = (0..x.len() as u32).collect();
        let tree = split(
            session,
            domain,
            x,
            members,
            Part { lo, hi },
            0..session.size(),
            &mut parts,
        )?;
        Ok(Decomposition {
            domain: domain.clone(),
            tree,
            parts,
        })
    }

    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// The rank that owns a particle at `x`.
    pub fn owner(&self, x: &Vec3) -> usize {
        let mut node = &self.tree;
        loop {
            match node {
                Node::Leaf(r) => return *r,
                Node::Cut { axis, at, below, above } => {
                    node = if wrapped(&self.domain, x[*axis], *axis) < *at {
                        below
                    } else {
                        above
                    };
                }
            }
        }
    }

    /// The ranks other than `owner` whose part lies within `width` of `x`
    /// (minimum image along periodic axes), ascending, into `out`.
    pub fn near(&self, x: &Vec3, owner: usize, width: f64, out: &mut Vec<usize>) {
        out.clear();
        let d = self.domain.dim.d();
        let own = &self.parts[owner];
        // Far from every face of its own part: no other part is near.
        let mut c = *x;
        self.domain.wrap(&mut c);
        if (0..d).all(|k| self.gap(c[k], own.lo[k]) > width && self.gap(own.hi[k], c[k]) > width) {
            return;
        }
        for (r, p) in self.parts.iter().enumerate() {
            if r != owner && (0..d).all(|k| self.distance(c[k], p.lo[k], p.hi[k], k) <= width) {
                out.push(r);
            }
        }
    }

    /// `b − a`, ∞ for an outer face at infinity.
    fn gap(&self, b: f64, a: f64) -> f64 {
        if !a.is_finite() || !b.is_finite() {
            return f64::INFINITY;
        }
        b - a
    }

    /// Distance along axis `k` from coordinate `c` to the interval `[lo, hi)`.
    fn distance(&self, c: f64, lo: f64, hi: f64, k: usize) -> f64 {
        let plain = |c: f64| {
            if c < lo {
                lo - c
            } else if c > hi {
                c - hi
            } else {
                0.0
            }
        };
        if self.domain.periodic[k] {
            let l = self.domain.length()[k];
            if hi - lo >= l {
                return 0.0;
            }
            [-l, 0.0, l].iter().map(|s| plain(c + s)).fold(f64::INFINITY, f64::min)
        } else {
            plain(c)
        }
    }
}

/// Coordinate `c` along `axis`, put back in the box if the axis is periodic.
fn wrapped(domain: &Domain, c: f64, axis: usize) -> f64 {
    if domain.periodic[axis] {
        domain.lo[axis] + (c - domain.lo[axis]).rem_euclid(domain.length()[axis])
    } else {
        c
    }
}

/// Cuts `part` (holding the local particles `members`) for `ranks`.
fn split(
    session: &Session,
    domain: &Domain,
    x: &[Vec3],
    members: Vec<u32>,
    part: Part,
    ranks: std::ops::Range<usize>,
    parts: &mut [Part],
) -> Result<Node> {
    if ranks.len() == 1 {
        parts[ranks.start] = part;
        return Ok(Node::Leaf(ranks.start));
    }
    // The longest side of the part within the domain's box.
    let d = domain.dim.d();
    let clip = |k: usize| (part.lo[k].max(domain.lo[k]), part.hi[k].min(domain.hi[k]));
    let axis = (0..d)
        .max_by(|&a, &b| {
            let (la, lb) = (clip(a).1 - clip(a).0, clip(b).1 - clip(b).0);
            la.partial_cmp(&lb).unwrap_or(std::cmp::Ordering::Equal).then(b.cmp(&a))
        })
        .unwrap_or(0);
    let (a, b) = clip(axis);
    let width = (b - a) / BINS as f64;
    let bin = |c: f64| (((c - a) / width).floor().max(0.0) as usize).min(BINS - 1);
    let coordinate = |i: u32| wrapped(domain, x[i as usize][axis], axis);
    let mut hist = vec![0.0; BINS];
    for &i in &members {
        hist[bin(coordinate(i))] += 1.0;
    }
    session.allreduce_sum(&mut hist)?;
    let total: f64 = hist.iter().sum();
    let below_ranks = ranks.len() / 2;
    let target = total * below_ranks as f64 / ranks.len() as f64;
    // The first bin edge with at least the target below it.
    let mut acc = 0.0;
    let mut edge = BINS / 2;
    if total > 0.0 {
        for (k, h) in hist.iter().enumerate() {
            if acc + h / 2.0 >= target {
                edge = k;
                break;
            }
            acc += h;
        }
    }
    let at = a + edge as f64 * width;
    let (mut lower, mut upper) = (part.clone(), part);
    lower.hi[axis] = at;
    upper.lo[axis] = at;
    let (below, above): (Vec<u32>, Vec<u32>) = members.into_iter().partition(|&i| coordinate(i) < at);
    let mid = ranks.start + below_ranks;
    let lo_node = split(session, domain, x, below, lower, ranks.start..mid, parts)?;
    let hi_node = split(session, domain, x, above, upper, mid..ranks.end, parts)?;
    Ok(Node::Cut {
        axis,
        at,
        below: Box::new(lo_node),
        above: Box::new(hi_node),
    })
}
