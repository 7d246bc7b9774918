//! Neighbour search: a cell list, O(N), periodic or not, 2D and 3D.
//!
//! Particles are binned by a counting sort into cells of side ≥ `radius/m`
//! (`m` = 2 in 2D, 1 in 3D), so every neighbour of a particle lies within
//! `m` cells of its own: a stencil of `(2m + 1)^d` cells, walked as runs of
//! x-consecutive cells whose particles are contiguous in the sorted order.
//! Each pair is reported once, `i < j`, with the
//! minimum-image separation `dx = x_j − x_i` and its length `r < radius`.
//! The cell list keeps its buffers across calls: `rebuild` every step
//! costs no allocation once the particle count has settled.

use crate::geometry::{Dim, Domain, Vec3};
use crate::pair_list::{PairKey, PairList};

/// One interacting pair: `i < j`, `dx = x_j − x_i` (minimum image), `r = |dx| < radius`.
/// `r` is not stored, it is computed where it is needed, the same bits as
/// the search's own test ([`Pair::r`]); a [`PairList`] keeps not even `dx`
/// (a 9-byte [`PairKey`] a pair, `dx` found again from the positions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    pub i: u32,
    pub j: u32,
    pub dx: Vec3,
}

impl Pair {
    /// `r = |dx|`, summed in the order the search sums `r²` (x, y, then z;
    /// z is 0 in 2D, which adds nothing), so exactly the `r` it compared
    /// with the radius.
    #[inline]
    pub fn r(&self) -> f64 {
        let d = &self.dx;
        (d.x * d.x + d.y * d.y + d.z * d.z).sqrt()
    }
}

/// Why a cell list cannot be built for a domain.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NeighbourError {
    #[error("search radius must be finite and positive, got {0}")]
    BadRadius(f64),
    #[error(
        "periodic direction {axis} has length {length}, less than twice the search radius {radius}: \
         a particle would meet two images of the same neighbour"
    )]
    BoxTooSmall { axis: usize, length: f64, radius: f64 },
    #[error("direction {axis} has a non-finite or negative length {length}")]
    BadLength { axis: usize, length: f64 },
    #[error("{cells} cells would be needed; enlarge the radius or shrink the box")]
    TooManyCells { cells: usize },
    #[error("{0} particles exceed the u32 index range of Pair")]
    TooManyParticles(usize),
}

/// A pair under test in `emit_pairs`: sorted slot of the neighbour, separation.
#[derive(Clone, Copy)]
struct Candidate<const D: usize> {
    slot: u32,
    dx: [f64; D],
}

impl<const D: usize> Default for Candidate<D> {
    fn default() -> Self {
        Candidate { slot: 0, dx: [0.0; D] }
    }
}

/// The cells within `m` of each cell coordinate along one axis, as runs of
/// consecutive cells `start..end` under one periodic image shift each. Along a
/// periodic axis `c + o ↦ (cell, image)` is one to one, so a cell can appear twice
/// under two shifts when there are few cells, and every image is visited once;
/// the box holds at most one image of a neighbour within the radius (`L ≥ 2r`).
#[derive(Clone, Debug)]
struct AxisStencil {
    runs: Vec<Vec<(usize, usize, f64)>>,
}

impl AxisStencil {
    fn new(nc: usize, m: usize, periodic: bool, length: f64) -> AxisStencil {
        let (n, m) = (nc as i64, m as i64);
        let runs = (0..n)
            .map(|c| {
                let mut runs: Vec<(usize, usize, f64)> = Vec::new();
                for u in c - m..=c + m {
                    if !periodic && !(0..n).contains(&u) {
                        continue;
                    }
                    let (cell, shift) = (u.rem_euclid(n) as usize, u.div_euclid(n) as f64 * length);
                    match runs.last_mut() {
                        Some((_, end, s)) if *s == shift && *end == cell => *end += 1,
                        _ => runs.push((cell, cell + 1, shift)),
                    }
                }
                runs
            })
            .collect();
        AxisStencil { runs }
    }
}

/// Cells are made this much wider than `radius/m` so that rounding in the
/// binning never puts two particles closer than `radius` more than `m` cells apart.
const CELL_SLACK: f64 = 1e-9;
const MAX_CELLS: usize = 1 << 28;
/// Cells per search radius `m` in 2D and 3D: cells of side `radius/m`, a stencil of
/// `(2m + 1)^d` cells. `m = 2` cuts the candidates tested in 2D from `9 r²` to
/// `6.25 r²`; in 3D the extra stencil rows cost more than they save.
const CELLS_PER_RADIUS: [usize; 2] = [2, 1];

/// A cell list over a fixed domain and radius, reused across time steps.
#[derive(Clone, Debug)]
pub struct CellList {
    dim: Dim,
    radius: f64,
    lo: [f64; 3],
    length: [f64; 3],
    periodic: [bool; 3],
    /// Neighbour cells along x, y, z of each cell coordinate.
    stencil: [AxisStencil; 3],
    /// Cells per direction (1 along z in 2D).
    nc: [usize; 3],
    inv_cell: [f64; 3],
    /// `cell_start[c]..cell_start[c + 1]` are the sorted slots of cell `c`.
    cell_start: Vec<u32>,
    /// Sorted slot → original particle index.
    order: Vec<u32>,
    /// Positions in sorted order, wrapped into the box along periodic directions,
    /// `d` coordinates per slot.
    sorted: Vec<f64>,
    /// Cell of each original particle (scratch of the counting sort).
    cell_of: Vec<u32>,
    /// Strips of cell rows along the last axis (0: none), see `pair_list`.
    strips: usize,
    /// Scratch of `pair_list`: strip bounds.
    strip_starts: Vec<usize>,
    /// Scratch of `pair_list_leading`: each sorted slot leads.
    lead_of_slot: Vec<bool>,
    /// Scratch of `pair_list_leading`: each sorted slot is inert.
    inert_of_slot: Vec<bool>,
}

/// What `emit_pairs` sorts its pairs by: with `lead` (per sorted slot),
/// the pairs of two leading slots first in each strip, their end in `ends`.
struct Emission<'a> {
    lead: Option<&'a [bool]>,
    /// Per sorted slot: inert (a pair of two inert slots is not emitted).
    inert: Option<&'a [bool]>,
    ends: &'a mut Vec<usize>,
}

impl CellList {
    /// A cell list for `domain` finding pairs closer than `radius`.
    pub fn new(domain: &Domain, radius: f64) -> Result<CellList, NeighbourError> {
        CellList::with_cells_per_radius(domain, radius, CELLS_PER_RADIUS[domain.dim.d() - 2])
    }

    /// As [`new`](Self::new) with cells as wide as the radius: in 2D a
    /// quarter of the cells (a cheaper rebuild over a large, mostly empty
    /// domain) for more candidates a query. For counts
    /// ([`count_near`](Self::count_near)), which no order changes; the
    /// neighbours of [`for_each_near`](Self::for_each_near) come in another
    /// order than from [`new`](Self::new)'s.
    pub fn coarse(domain: &Domain, radius: f64) -> Result<CellList, NeighbourError> {
        CellList::with_cells_per_radius(domain, radius, 1)
    }

    fn with_cells_per_radius(domain: &Domain, radius: f64, m: usize) -> Result<CellList, NeighbourError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(NeighbourError::BadRadius(radius));
        }
        let d = domain.dim.d();
        let mut nc = [1usize; 3];
        let mut periodic = [false; 3];
        periodic[..d].copy_from_slice(&domain.periodic[..d]);
        let mut inv_cell = [0.0; 3];
        let mut length = [0.0; 3];
        for k in 0..d {
            let l = domain.hi[k] - domain.lo[k];
            if !(l.is_finite() && l >= 0.0) {
                return Err(NeighbourError::BadLength { axis: k, length: l });
            }
            if domain.periodic[k] && l < 2.0 * radius {
                return Err(NeighbourError::BoxTooSmall {
                    axis: k,
                    length: l,
                    radius,
                });
            }
            let cell = radius / m as f64;
            nc[k] = ((l / (cell * (1.0 + CELL_SLACK))).floor() as usize).max(1);
            inv_cell[k] = if l > 0.0 { nc[k] as f64 / l } else { 0.0 };
            length[k] = l;
        }
        let cells = nc
            .iter()
            .try_fold(1usize, |a, &n| a.checked_mul(n))
            .unwrap_or(usize::MAX);
        if cells > MAX_CELLS {
            return Err(NeighbourError::TooManyCells { cells });
        }
        Ok(CellList {
            dim: domain.dim,
            radius,
            lo: [domain.lo.x, domain.lo.y, if d == 3 { domain.lo.z } else { 0.0 }],
            length,
            periodic,
            nc,
            stencil: std::array::from_fn(|k| {
                AxisStencil::new(nc[k], if k < d { m } else { 0 }, periodic[k], length[k])
            }),
            inv_cell,
            cell_start: vec![0; cells + 1],
            order: Vec::new(),
            sorted: Vec::new(),
            cell_of: Vec::new(),
            lead_of_slot: Vec::new(),
            inert_of_slot: Vec::new(),
            strips: {
                // As many strips as rows allow, each at least `m` rows high
                // (see `pair_list`).
                let s = nc[d - 1] / m;
                if s >= 2 {
                    s
                } else {
                    0
                }
            },
            strip_starts: Vec::new(),
        })
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Original particle indices in cell order (from the last rebuild): reordering
    /// the particle arrays by this permutation makes pair loops cache-friendly.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Bins `x` into cells by a counting sort. `pairs` calls it; call it directly
    /// before `for_each_near` when no pairs are wanted.
    pub fn rebuild(&mut self, x: &[Vec3]) -> Result<(), NeighbourError> {
        if x.len() > u32::MAX as usize {
            return Err(NeighbourError::TooManyParticles(x.len()));
        }
        let n = x.len();
        self.cell_of.clear();
        self.cell_of.reserve(n);
        self.cell_start.fill(0);
        for p in x {
            let c = self.cell_index(&self.wrapped(p));
            self.cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 1..self.cell_start.len() {
            self.cell_start[c] += self.cell_start[c - 1];
        }
        // Scatter, advancing `cell_start[c]` as the cursor of cell `c`; restored below.
        self.order.resize(n, 0);
        let d = self.dim.d();
        self.sorted.resize(n * d, 0.0);
        for (a, p) in x.iter().enumerate() {
            let c = self.cell_of[a] as usize;
            let slot = self.cell_start[c] as usize;
            self.cell_start[c] += 1;
            self.order[slot] = a as u32;
            let w = self.wrapped(p);
            self.sorted[slot * d..slot * d + d].copy_from_slice(&w[..d]);
        }
        // Each cell_start[c] now holds the end of cell c, i.e. the start of c + 1.
        for c in (1..self.cell_start.len()).rev() {
            self.cell_start[c] = self.cell_start[c - 1];
        }
        self.cell_start[0] = 0;
        Ok(())
    }

    /// Rebuilds on `x` and writes every pair with `r < radius` into `out` (cleared first).
    pub fn pairs(&mut self, x: &[Vec3], out: &mut Vec<Pair>) -> Result<(), NeighbourError> {
        self.rebuild(x)?;
        out.clear();
        let mut starts = Vec::new();
        let mut ends = Vec::new();
        let emit = Emission {
            lead: None,
            inert: None,
            ends: &mut ends,
        };
        match self.dim {
            Dim::Two => self.emit_pairs::<2, _>(out, &mut starts, emit, &|a, c| self.pair::<2>(a, c)),
            Dim::Three => self.emit_pairs::<3, _>(out, &mut starts, emit, &|a, c| self.pair::<3>(a, c)),
        }
        Ok(())
    }

    /// As `pairs`, into a [`PairList`] with the strips it was emitted in, whose
    /// loops then run in parallel (see `pair_list`).
    pub fn pair_list(&mut self, x: &[Vec3], out: &mut PairList) -> Result<(), NeighbourError> {
        self.emit_list(x, out, None, None)
    }

    /// As `pair_list`, with the pairs of two particles that `lead` accepts
    /// first in each strip, in their order, and the others after them, in
    /// theirs: [`PairList::leading`] is then the first kind (the pressure's
    /// pairs, without the dummy particles'), with no second list. The pairs
    /// of two particles that `inert` accepts are left out, the others kept in
    /// their order (dummy particles complete the sums of the others and have
    /// none of their own).
    pub fn pair_list_leading(
        &mut self,
        x: &[Vec3],
        out: &mut PairList,
        lead: impl Fn(usize) -> bool + Sync,
        inert: impl Fn(usize) -> bool + Sync,
    ) -> Result<(), NeighbourError> {
        self.emit_list(x, out, Some(&lead), Some(&inert))
    }

    fn emit_list(
        &mut self,
        x: &[Vec3],
        out: &mut PairList,
        lead: Option<&(dyn Fn(usize) -> bool + Sync)>,
        inert: Option<&(dyn Fn(usize) -> bool + Sync)>,
    ) -> Result<(), NeighbourError> {
        use rayon::prelude::*;
        self.rebuild(x)?;
        out.clear();
        self.strip_starts.clear();
        let mut starts = std::mem::take(&mut self.strip_starts);
        let mut leading = std::mem::take(&mut self.lead_of_slot);
        let mut inert_slots = std::mem::take(&mut self.inert_of_slot);
        let mut ends = Vec::new();
        let by_slot = |f: &(dyn Fn(usize) -> bool + Sync), into: &mut Vec<bool>| {
            self.order
                .par_iter()
                .with_min_len(crate::pair_list::MIN_PARTICLES_PER_TASK)
                .map(|&o| f(o as usize))
                .collect_into_vec(into);
        };
        if let Some(lead) = lead {
            by_slot(lead, &mut leading);
        }
        if let Some(inert) = inert {
            by_slot(inert, &mut inert_slots);
        }
        let emit = Emission {
            lead: lead.map(|_| &leading[..]),
            inert: inert.map(|_| &inert_slots[..]),
            ends: &mut ends,
        };
        let (mut keys, mut pos) = out.take_compact();
        match self.dim {
            Dim::Two => self.emit_pairs::<2, _>(&mut keys, &mut starts, emit, &|a, c| self.key::<2>(a, c)),
            Dim::Three => self.emit_pairs::<3, _>(&mut keys, &mut starts, emit, &|a, c| self.key::<3>(a, c)),
        }
        self.lead_of_slot = leading;
        self.inert_of_slot = inert_slots;
        // The positions the search saw (wrapped into the box), by particle,
        // `d` numbers each (no zero z in 2D): each pair's `dx` is found again
        // from them, bit for bit. Resized, not cleared: every number is
        // written below, so a list of as many particles as the last is not
        // filled twice.
        let d = self.dim.d();
        pos.resize(x.len() * d, 0.0);
        pos.par_chunks_mut(d)
            .zip(x.par_iter())
            .with_min_len(crate::pair_list::MIN_PARTICLES_PER_TASK)
            .for_each(|(o, p)| o.copy_from_slice(&self.wrapped(p)[..d]));
        out.set_compact(keys, pos, self.length, self.dim.d());
        // Each particle's strip, from the cell it was binned in.
        let mut strip_of = out.take_strip_of();
        strip_of.clear();
        if self.strips >= 2 {
            let per_row = if self.dim == Dim::Three {
                self.nc[0] * self.nc[1]
            } else {
                self.nc[0]
            };
            strip_of.extend(
                self.cell_of
                    .iter()
                    .map(|&c| self.strip_of_row(c as usize / per_row) as u32),
            );
        }
        // Strip 0 reaches the last strip only across a periodic boundary.
        out.set_strips(&starts, strip_of, self.periodic[self.dim.d() - 1]);
        if lead.is_some() {
            out.set_leads(&ends);
        }
        self.strip_starts = starts;
        Ok(())
    }

    /// The strip of cell row `row` along the last axis, of `strips` (≥ 2)
    /// strips (`row_start(k) = k rows / strips`).
    fn strip_of_row(&self, row: usize) -> usize {
        let rows = self.nc[self.dim.d() - 1];
        ((row + 1) * self.strips - 1) / rows
    }

    /// Calls `f(j, dx, r)` for every particle `j` of the last rebuild with
    /// `r = |dx| < radius`, `dx = x_j − point` (minimum image).
    pub fn for_each_near(&self, point: &Vec3, mut f: impl FnMut(usize, Vec3, f64)) {
        self.for_each_near_across(point, |j, dx, r, _| f(j, dx, r));
    }

    /// How many particles `j ≠ skip` of the last rebuild lie within the
    /// radius of `point`, counted up to `limit` (the search stops there):
    /// `min(limit, count)`, whatever the order of the cells.
    pub fn count_near(&self, point: &Vec3, skip: usize, limit: u32) -> u32 {
        let p = self.wrapped(point);
        let r2max = self.radius * self.radius;
        let mut count = 0;
        self.for_each_stencil_run(self.cell_coords(&p), |slots, shift| {
            for b in slots {
                if count >= limit {
                    return;
                }
                // `r < radius` as `for_each_near` gives `r`, and tests it.
                let r2 = self.slot_offset(b, shift, &p).norm_squared();
                if r2 < r2max && r2.sqrt() < self.radius && self.order[b] as usize != skip {
                    count += 1;
                }
            }
        });
        count
    }

    /// As [`for_each_near`](Self::for_each_near), with the box lengths
    /// (−1, 0 or 1 along each periodic axis) that `x_j` was shifted by:
    /// [`offset`](Self::offset) gives `dx` again from them.
    pub fn for_each_near_across(&self, point: &Vec3, f: impl FnMut(usize, Vec3, f64, [i8; 3])) {
        self.near(point, None, f);
    }

    /// Counts the sorted slots of the last rebuild whose particle `mark`
    /// picks into `counts`: `counts[b]`, the marked slots before slot `b`
    /// (for [`for_each_near_marked`](Self::for_each_near_marked)).
    pub fn count_marked_slots(&self, mark: impl Fn(usize) -> bool, counts: &mut Vec<u32>) {
        counts.clear();
        counts.reserve(self.order.len() + 1);
        counts.push(0);
        let mut marked = 0u32;
        for &j in &self.order {
            marked += u32::from(mark(j as usize));
            counts.push(marked);
        }
    }

    /// As [`for_each_near`](Self::for_each_near), passing over the runs of
    /// cells that hold no marked particle (`counts` from
    /// [`count_marked_slots`](Self::count_marked_slots) after the last
    /// rebuild): the marked particles come as `for_each_near` gives them, in
    /// its order (a query that reads only those, e.g. the fluid near a wall).
    pub fn for_each_near_marked(&self, point: &Vec3, counts: &[u32], mut f: impl FnMut(usize, Vec3, f64)) {
        assert_eq!(counts.len(), self.order.len() + 1, "slot counts of another rebuild");
        self.near(point, Some(counts), |j, dx, r, _| f(j, dx, r));
    }

    /// The loop of `for_each_near_across`, skipping the stencil runs where
    /// `counts` has no marked slot.
    fn near(&self, point: &Vec3, counts: Option<&[u32]>, mut f: impl FnMut(usize, Vec3, f64, [i8; 3])) {
        let p = self.wrapped(point);
        let r2max = self.radius * self.radius;
        self.for_each_stencil_run(self.cell_coords(&p), |slots, shift| {
            if counts.is_some_and(|c| c[slots.end] == c[slots.start]) {
                return;
            }
            for b in slots {
                let dx = self.slot_offset(b, shift, &p);
                let r2 = dx.norm_squared();
                if r2 < r2max {
                    let lengths = shift.map(|s| {
                        if s > 0.0 {
                            1
                        } else if s < 0.0 {
                            -1
                        } else {
                            0
                        }
                    });
                    f(self.order[b] as usize, dx, r2.sqrt(), lengths);
                }
            }
        });
    }

    /// `x − p` of sorted slot `b` in the stencil run with image `shift`,
    /// `p` the wrapped query point.
    #[inline]
    fn slot_offset(&self, b: usize, shift: [f64; 3], p: &[f64; 3]) -> Vec3 {
        let d = self.dim.d();
        let q = &self.sorted[b * d..b * d + d];
        let mut dx = Vec3::zeros();
        for k in 0..d {
            dx[k] = q[k] + shift[k] - p[k];
        }
        dx
    }

    /// The `dx = x_j − point` that [`for_each_near_across`](Self::for_each_near_across)
    /// gave with `lengths`, bit for bit, while `x_j` is where the last rebuild saw it.
    #[inline]
    pub fn offset(&self, point: &Vec3, x_j: &Vec3, lengths: [i8; 3]) -> Vec3 {
        let (p, q) = (self.wrapped(point), self.wrapped(x_j));
        let mut dx = Vec3::zeros();
        for k in 0..self.dim.d() {
            // The stencil's shift, `div_euclid(n) as f64 * length`.
            dx[k] = q[k] + f64::from(lengths[k]) * self.length[k] - p[k];
        }
        dx
    }

    /// Emits the pairs into `out`, and into `starts` the first pair of each
    /// strip after the first, rows in order; with `emit.lead`, each strip's
    /// pairs of two leading slots first and the end of them into
    /// `emit.ends`. With strips, on every core: a first pass counts each
    /// strip's pairs (distances only), a second writes each strip's pairs at
    /// its place in `out`, so the list is the serial one, bit for bit, with
    /// no copy of it (one buffer per strip, joined after, measured no faster
    /// on two cores: the join copied every pair).
    fn emit_pairs<const D: usize, T: Copy + Send>(
        &self,
        out: &mut Vec<T>,
        starts: &mut Vec<usize>,
        emit: Emission<'_>,
        make: &(impl Fn(usize, &Candidate<D>) -> T + Sync),
    ) {
        use rayon::prelude::*;
        let rows = self.nc[D - 1];
        let Emission { lead, inert, ends } = emit;
        // The candidates of slot `a` whose pairs lead.
        let leads = |a: usize, kept: &[Candidate<D>]| match lead {
            Some(l) if l[a] => kept.iter().filter(|c| l[c.slot as usize]).count(),
            _ => 0,
        };
        if self.strips < 2 {
            match lead {
                None => self.visit_rows::<D>(0..rows, inert, |a, kept| out.extend(kept.iter().map(|c| make(a, c)))),
                Some(l) => {
                    let mut others = Vec::new();
                    self.visit_rows::<D>(0..rows, inert, |a, kept| {
                        for c in kept {
                            let target = if l[a] && l[c.slot as usize] {
                                &mut *out
                            } else {
                                &mut others
                            };
                            target.push(make(a, c));
                        }
                    });
                    ends.push(out.len());
                    out.extend_from_slice(&others);
                }
            }
            return;
        }
        let counts: Vec<(usize, usize)> = (0..self.strips)
            .into_par_iter()
            .with_max_len(1)
            .map(|k| {
                let (mut n, mut first) = (0, 0);
                self.visit_rows::<D>(self.strip_rows(k), inert, |a, kept| {
                    n += kept.len();
                    first += leads(a, kept);
                });
                (n, first)
            })
            .collect();
        let total: usize = counts.iter().map(|c| c.0).sum();
        let sizes: Vec<usize> = counts.iter().map(|c| c.0).collect();
        let chunks = crate::pair_list::strip_chunks(out, &sizes, starts);
        chunks
            .into_par_iter()
            .with_max_len(1)
            .enumerate()
            .for_each(|(k, chunk)| {
                let first = counts[k].1;
                let (mut w, mut v) = (0, first);
                self.visit_rows::<D>(self.strip_rows(k), inert, |a, kept| match lead {
                    None => {
                        for (slot, c) in chunk[w..w + kept.len()].iter_mut().zip(kept) {
                            slot.write(make(a, c));
                        }
                        w += kept.len();
                    }
                    Some(l) => {
                        for c in kept {
                            let at = if l[a] && l[c.slot as usize] { &mut w } else { &mut v };
                            chunk[*at].write(make(a, c));
                            *at += 1;
                        }
                    }
                });
                let written = if lead.is_some() { w + v - first } else { w };
                assert!(
                    written == chunk.len() && (lead.is_none() || w == first),
                    "strip {k}: the second pass met other pairs than the first"
                );
            });
        if lead.is_some() {
            ends.extend((0..self.strips).map(|k| (if k == 0 { 0 } else { starts[k - 1] }) + counts[k].1));
        }
        // SAFETY: every one of the `total` slots was written just above (each
        // strip's chunk exactly, asserted), and T is Copy.
        unsafe { out.set_len(total) };
    }

    /// The pair of sorted slot `a` and a candidate `c`: original indices `i < j`
    /// and `dx = x_j − x_i`.
    #[inline]
    fn pair<const D: usize>(&self, a: usize, c: &Candidate<D>) -> Pair {
        let (oa, ob) = (self.order[a], self.order[c.slot as usize]);
        let sign = if oa < ob { 1.0 } else { -1.0 };
        Pair {
            i: oa.min(ob),
            j: oa.max(ob),
            dx: Vec3::from_fn(|k, _| if k < D { sign * c.dx[k] } else { 0.0 }),
        }
    }

    /// The key of the pair of sorted slot `a` and a candidate `c`: the
    /// periodic image of `c` found from `c.dx` (a shift is 0 or ±L, far
    /// apart next to round-off), checked to give `c.dx` again, bit for bit.
    #[inline]
    fn key<const D: usize>(&self, a: usize, c: &Candidate<D>) -> PairKey {
        let b = c.slot as usize;
        let mut image = [0i8; 3];
        for (k, m) in image.iter_mut().enumerate().take(D) {
            let (xa, xb, l) = (self.sorted[a * D + k], self.sorted[b * D + k], self.length[k]);
            let e = c.dx[k] - (xb - xa);
            *m = if e > 0.5 * l {
                1
            } else if e < -0.5 * l {
                -1
            } else {
                0
            };
            debug_assert_eq!(
                (xb - (xa - f64::from(*m) * l)).to_bits(),
                c.dx[k].to_bits(),
                "the image shift of a pair"
            );
        }
        PairKey::new(self.order[a], self.order[b], image)
    }

    /// Rows (cell coordinates along the last axis) of strip `k`.
    fn strip_rows(&self, k: usize) -> std::ops::Range<usize> {
        let rows = self.nc[self.dim.d() - 1];
        k * rows / self.strips..(k + 1) * rows / self.strips
    }

    /// Calls `f(a, kept)` for each sorted particle `a` of cell rows `rows`
    /// along the last axis (y in 2D, z in 3D), in cell order, with its
    /// neighbours in later slots closer than the radius (`dx` from `a`).
    fn visit_rows<const D: usize>(
        &self,
        rows: std::ops::Range<usize>,
        inert: Option<&[bool]>,
        mut f: impl FnMut(usize, &[Candidate<D>]),
    ) {
        let r2max = self.radius * self.radius;
        let mut stencil: Vec<(std::ops::Range<usize>, [f64; 3])> = Vec::with_capacity(50);
        // Candidates of one particle, written unconditionally and kept by advancing
        // the cursor: the accept test is then data, not an unpredictable branch.
        let mut cand: Vec<Candidate<D>> = Vec::new();
        let (zs, ys) = if D == 3 { (rows, 0..self.nc[1]) } else { (0..1, rows) };
        for cz in zs {
            for cy in ys.clone() {
                for cx in 0..self.nc[0] {
                    let cell = self.flat([cx, cy, cz]);
                    let (s, e) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
                    if s == e {
                        continue;
                    }
                    stencil.clear();
                    self.for_each_stencil_run([cx, cy, cz], |slots, shift| stencil.push((slots, shift)));
                    let most: usize = stencil.iter().map(|(slots, _)| slots.len()).sum();
                    if cand.len() < most {
                        cand.resize(most, Candidate::default());
                    }
                    for a in s..e {
                        let xa: [f64; D] = std::array::from_fn(|k| self.sorted[a * D + k]);
                        let cand = &mut cand[..];
                        let mut kept = 0;
                        for (slots, shift) in &stencil {
                            // Only slots after `a`: each unordered pair is met once.
                            let (sb, eb) = (slots.start.max(a + 1), slots.end);
                            // x_b + shift − x_a = x_b − base, with `base` in registers.
                            let base: [f64; D] = std::array::from_fn(|k| xa[k] - shift[k]);
                            let run = self.sorted[sb * D..eb.max(sb) * D].chunks_exact(D);
                            for (b, xb) in (sb..).zip(run) {
                                let dx: [f64; D] = std::array::from_fn(|k| xb[k] - base[k]);
                                let r2: f64 = dx.iter().map(|v| v * v).sum();
                                cand[kept] = Candidate { slot: b as u32, dx };
                                kept += usize::from(r2 < r2max);
                            }
                        }
                        if let Some(inert) = inert.filter(|v| v[a]) {
                            // An inert particle keeps its pairs with the others, in order.
                            let mut w = 0;
                            for r in 0..kept {
                                if !inert[cand[r].slot as usize] {
                                    cand[w] = cand[r];
                                    w += 1;
                                }
                            }
                            kept = w;
                        }
                        f(a, &cand[..kept]);
                    }
                }
            }
        }
    }

    /// Calls `f(slots, shift)` for the sorted slots of the `(2m + 1)^d` cells
    /// around `c`, one run of x-consecutive cells at a time (their slots are
    /// contiguous); `shift` is the periodic image offset to add to the run's
    /// positions (see `AxisStencil`).
    #[inline]
    fn for_each_stencil_run(&self, c: [usize; 3], mut f: impl FnMut(std::ops::Range<usize>, [f64; 3])) {
        for &(z0, z1, sz) in &self.stencil[2].runs[c[2]] {
            for z in z0..z1 {
                for &(y0, y1, sy) in &self.stencil[1].runs[c[1]] {
                    for y in y0..y1 {
                        for &(x0, x1, sx) in &self.stencil[0].runs[c[0]] {
                            f(self.slots(x0, x1 - 1, y, z), [sx, sy, sz]);
                        }
                    }
                }
            }
        }
    }

    /// Sorted slots of cells `x0..=x1` of row `(y, z)`.
    #[inline]
    fn slots(&self, x0: usize, x1: usize, y: usize, z: usize) -> std::ops::Range<usize> {
        self.cell_start[self.flat([x0, y, z])] as usize..self.cell_start[self.flat([x1, y, z]) + 1] as usize
    }

    /// `x` with periodic coordinates wrapped into `[lo, hi)` and z zeroed in 2D.
    #[inline]
    fn wrapped(&self, x: &Vec3) -> [f64; 3] {
        let mut p = [x.x, x.y, 0.0];
        if self.dim == Dim::Three {
            p[2] = x.z;
        }
        // `periodic` is false beyond `d`, so z stays 0 in 2D.
        for (k, c) in p.iter_mut().enumerate() {
            if self.periodic[k] {
                let t = *c - self.lo[k];
                // Most particles are already inside: skip the costly fmod for them.
                if !(0.0..self.length[k]).contains(&t) {
                    *c = self.lo[k] + t.rem_euclid(self.length[k]);
                }
            }
        }
        p
    }

    /// Cell coordinates, clamped to the grid: clamping is 1-Lipschitz, so points
    /// closer than `radius` still land in the same or adjacent cells.
    #[inline]
    fn cell_coords(&self, p: &[f64; 3]) -> [usize; 3] {
        let mut c = [0usize; 3];
        for k in 0..self.dim.d() {
            let t = ((p[k] - self.lo[k]) * self.inv_cell[k]).floor();
            c[k] = t.clamp(0.0, (self.nc[k] - 1) as f64) as usize;
        }
        c
    }

    #[inline]
    fn cell_index(&self, p: &[f64; 3]) -> usize {
        self.flat(self.cell_coords(p))
    }

    #[inline]
    fn flat(&self, c: [usize; 3]) -> usize {
        c[0] + self.nc[0] * (c[1] + self.nc[1] * c[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::particle_sets::SplitMix64;

    fn brute_force(domain: &Domain, x: &[Vec3], radius: f64) -> Vec<Pair> {
        let mut out = Vec::new();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                let mut dx = domain.delta(&x[i], &x[j]);
                if domain.dim == Dim::Two {
                    dx.z = 0.0;
                }
                let r = dx.norm();
                if r < radius {
                    out.push(Pair {
                        i: i as u32,
                        j: j as u32,
                        dx,
                    });
                }
            }
        }
        out
    }

    fn random_points(domain: &Domain, n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = SplitMix64::new(seed);
        let d = domain.dim.d();
        (0..n)
            .map(|_| {
                let mut p = Vec3::zeros();
                for k in 0..d {
                    p[k] = domain.lo[k] + rng.uniform() * (domain.hi[k] - domain.lo[k]);
                }
                p
            })
            .collect()
    }

    fn check_against_brute_force(domain: &Domain, x: &[Vec3], radius: f64) {
        let mut cells = CellList::new(domain, radius).unwrap();
        let mut got = Vec::new();
        cells.pairs(x, &mut got).unwrap();
        let mut want = brute_force(domain, x, radius);
        let key = |p: &Pair| (p.i, p.j);
        got.sort_by_key(key);
        want.sort_by_key(key);
        assert_eq!(got.len(), want.len(), "pair count for {domain:?}, radius {radius}");
        assert!(!want.is_empty());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(key(g), key(w));
            // Same separation up to the rounding of one wrap (a few ulps of the box length).
            assert!((g.dx - w.dx).norm() <= 1e-13, "{g:?} vs {w:?}");
            assert!((g.r() - w.r()).abs() <= 1e-13);
        }
    }

    #[test]
    fn equals_brute_force_2d() {
        let lo = Vec3::new(-0.3, 0.1, 0.0);
        let hi = Vec3::new(0.7, 0.9, 0.0);
        for periodic in [[false, false, false], [true, true, false], [true, false, false]] {
            let domain = Domain::new(Dim::Two, lo, hi, periodic);
            let x = random_points(&domain, 1500, 7);
            for radius in [0.031, 0.1, 0.26, 0.4] {
                check_against_brute_force(&domain, &x, radius);
            }
        }
    }

    #[test]
    fn equals_brute_force_3d() {
        let lo = Vec3::new(0.0, 0.0, 0.0);
        let hi = Vec3::new(1.0, 0.8, 0.6);
        for periodic in [[false, false, false], [true, true, true], [false, true, true]] {
            let domain = Domain::new(Dim::Three, lo, hi, periodic);
            let x = random_points(&domain, 1500, 11);
            for radius in [0.08, 0.17, 0.3] {
                check_against_brute_force(&domain, &x, radius);
            }
        }
    }

    #[test]
    fn particles_outside_box_and_unwrapped_are_found() {
        // Non-periodic x with points beyond both ends, periodic y with unwrapped coordinates.
        let domain = Domain::new(Dim::Two, Vec3::zeros(), Vec3::new(1.0, 1.0, 0.0), [false, true, false]);
        let mut rng = SplitMix64::new(3);
        let x: Vec<Vec3> = (0..800)
            .map(|_| Vec3::new(3.0 * rng.uniform() - 1.0, 5.0 * rng.uniform() - 2.0, 0.0))
            .collect();
        check_against_brute_force(&domain, &x, 0.12);
    }

    #[test]
    fn small_periodic_box_is_handled_or_refused() {
        let domain = Domain::new(Dim::Two, Vec3::zeros(), Vec3::new(1.0, 1.0, 0.0), [true, true, false]);
        let x = random_points(&domain, 300, 5);
        // Two cells per direction: one neighbour cell reached through two images.
        check_against_brute_force(&domain, &x, 0.45);
        check_against_brute_force(&domain, &x, 0.5);
        assert_eq!(
            CellList::new(&domain, 0.51).unwrap_err(),
            NeighbourError::BoxTooSmall {
                axis: 0,
                length: 1.0,
                radius: 0.51
            }
        );
        assert!(matches!(CellList::new(&domain, 0.0), Err(NeighbourError::BadRadius(_))));
    }

    #[test]
    fn a_count_near_is_the_count_of_for_each_near_up_to_its_limit() {
        let domain = Domain::new(Dim::Two, Vec3::zeros(), Vec3::new(1.0, 1.0, 0.0), [true, false, false]);
        let x = random_points(&domain, 3000, 23);
        let radius = 0.03;
        let mut fine = CellList::new(&domain, radius).unwrap();
        fine.rebuild(&x).unwrap();
        // The coarse list (a quarter of the cells in 2D) counts the same.
        let mut coarse = CellList::coarse(&domain, radius).unwrap();
        coarse.rebuild(&x).unwrap();
        for (i, p) in x.iter().enumerate() {
            let mut all = 0;
            fine.for_each_near(p, |j, _, r| all += u32::from(j != i && r < radius));
            for limit in [0, 1, 4, u32::MAX] {
                for (cells, which) in [(&fine, "fine"), (&coarse, "coarse")] {
                    assert_eq!(
                        cells.count_near(p, i, limit),
                        all.min(limit),
                        "particle {i}, limit {limit}, the {which} list"
                    );
                }
            }
        }
    }

    /// A query over the cells with marked particles meets the marked ones
    /// as the whole query does (the same `dx` and `r`, to the bit, in its
    /// order), in 2D and 3D, across a periodic seam, with marked particles
    /// in a corner of the box only (so that whole runs of cells are passed over).
    #[test]
    fn a_query_of_the_marked_cells_meets_the_marked_particles_as_the_whole_query() {
        for (dim, hi, periodic, radius) in [
            (Dim::Two, Vec3::new(1.0, 1.0, 0.0), [true, false, false], 0.03),
            (Dim::Three, Vec3::new(1.0, 1.0, 1.0), [false, true, false], 0.12),
        ] {
            let domain = Domain::new(dim, Vec3::zeros(), hi, periodic);
            let x = random_points(&domain, 3000, 29);
            let mark = |j: usize| x[j].x < 0.3 && x[j].y < 0.5;
            let mut cells = CellList::new(&domain, radius).unwrap();
            cells.rebuild(&x).unwrap();
            let mut counts = Vec::new();
            cells.count_marked_slots(mark, &mut counts);
            let (mut met, mut empty) = (0, 0);
            for point in random_points(&domain, 300, 31) {
                let bits = |(j, dx, r): (usize, Vec3, f64)| (j, dx.map(f64::to_bits), r.to_bits());
                let (mut whole, mut marked) = (Vec::new(), Vec::new());
                cells.for_each_near(&point, |j, dx, r| {
                    if mark(j) {
                        whole.push(bits((j, dx, r)));
                    }
                });
                cells.for_each_near_marked(&point, &counts, |j, dx, r| {
                    if mark(j) {
                        marked.push(bits((j, dx, r)));
                    }
                });
                assert_eq!(marked, whole, "{dim:?}: at {point:?}");
                met += whole.len();
                empty += usize::from(whole.is_empty());
            }
            assert!(met > 100 && empty > 100, "{dim:?}: {met} met, {empty} empty queries");
        }
    }

    #[test]
    fn query_at_points_equals_brute_force() {
        let domain = Domain::new(Dim::Three, Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0), [true, false, true]);
        let x = random_points(&domain, 2000, 17);
        let radius = 0.15;
        let mut cells = CellList::new(&domain, radius).unwrap();
        cells.rebuild(&x).unwrap();
        for point in random_points(&domain, 50, 19) {
            let mut got = Vec::new();
            cells.for_each_near(&point, |j, dx, r| got.push((j, dx, r)));
            got.sort_by_key(|g| g.0);
            let want: Vec<usize> = (0..x.len())
                .filter(|&j| domain.delta(&point, &x[j]).norm() < radius)
                .collect();
            assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), want);
            for (j, dx, r) in got {
                assert!((dx - domain.delta(&point, &x[j])).norm() <= 1e-13);
                assert!((r - dx.norm()).abs() <= 1e-15);
            }
        }
    }

    #[test]
    fn offset_gives_the_query_offset_again_bit_for_bit_across_periodic_boundaries() {
        // Points unwrapped beyond the periodic box too: both are wrapped alike.
        let domain = Domain::new(Dim::Three, Vec3::zeros(), Vec3::new(1.0, 0.8, 0.6), [true, false, true]);
        let mut x = random_points(&domain, 3000, 29);
        for (k, p) in x.iter_mut().enumerate().filter(|(k, _)| k % 7 == 0) {
            p.x += if k % 2 == 0 { 1.0 } else { -2.0 };
        }
        let mut cells = CellList::new(&domain, 0.15).unwrap();
        cells.rebuild(&x).unwrap();
        let (mut hits, mut across) = (0, 0);
        for point in random_points(&domain, 200, 31) {
            cells.for_each_near_across(&point, |j, dx, r, lengths| {
                let again = cells.offset(&point, &x[j], lengths);
                for k in 0..3 {
                    assert_eq!(again[k].to_bits(), dx[k].to_bits(), "particle {j}, axis {k}");
                }
                assert_eq!(again.norm_squared().sqrt().to_bits(), r.to_bits());
                assert_eq!(lengths[1], 0, "no shift along the walled axis");
                hits += 1;
                across += usize::from(lengths != [0; 3]);
            });
        }
        assert!(hits > 1000 && across > 20, "{hits} hits, {across} across the box");
    }

    #[test]
    fn rebuild_reuses_buffers() {
        let domain = Domain::new(Dim::Two, Vec3::zeros(), Vec3::new(1.0, 1.0, 0.0), [true, true, false]);
        let x = random_points(&domain, 1000, 23);
        let mut cells = CellList::new(&domain, 0.05).unwrap();
        let mut out = Vec::new();
        cells.pairs(&x, &mut out).unwrap();
        let (cap, first) = (out.capacity(), out.clone());
        cells.pairs(&x, &mut out).unwrap();
        assert_eq!(out, first);
        assert_eq!(out.capacity(), cap);
        let mut seen: Vec<u32> = cells.order().to_vec();
        seen.sort();
        assert_eq!(seen, (0..1000).collect::<Vec<u32>>());
    }
}
