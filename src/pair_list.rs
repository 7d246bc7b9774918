//! The pair list that the operators loop over, cut into strips of the cell
//! grid so that a pair loop runs on every core and gives the same bits
//! whatever the thread count.
//!
//! A pair loop scatters: pair `(i, j)` adds a term to `out[i]` and one to
//! `out[j]`. The cell list emits pairs strip by strip along the last axis
//! (y in 2D, z in 3D), each strip at least `m` cell rows high, a pair from
//! its lower slot, whose neighbours lie at most `m` rows ahead: a pair of
//! strip `k` touches strips `k` and `k + 1` only, and, across a periodic
//! boundary, strip 0 also touches the last. With the strips coloured
//! `k mod 3` and their count a multiple of three, strips of one colour
//! touch disjoint particles: the three colours run one after the other, the
//! strips of a colour in parallel, each strip's pairs in list order. Every
//! `out[i]` is then a sum in an order fixed by the grid alone (colour, then
//! list order), never by the threads. Floating-point addition is not
//! associative; this is what makes a run's bits independent of `--threads`.

use crate::neighbours::Pair;
use crate::operators::PairCoefficients;
use rayon::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicI32, AtomicU64};

/// Particles per rayon task in per-particle loops: large enough that the
/// task overhead (about a microsecond) stays below 1 % of the work.
pub const MIN_PARTICLES_PER_TASK: usize = 1024;
/// Pairs per rayon task in loops over independent pairs.
const PAIRS_PER_TASK: usize = 8192;
/// Colours of the strips: a strip and its two neighbours differ.
pub const COLOURS: usize = 3;

/// Pairs with the strips they were emitted in.
#[derive(Clone, Debug, Default)]
pub struct PairList {
    pub pairs: Vec<Pair>,
    /// Strip `k` holds `pairs[strips[k]..strips[k + 1]]`; fewer than
    /// `COLOURS + 1` bounds: one serial strip.
    strips: Vec<usize>,
    /// `(g(r), l(r))` of each pair for the operators `radial_of` (see `cache_radial`).
    radial: Vec<(f64, f64)>,
    radial_of: usize,
}

/// Which radial function of the pair coefficients an operator reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Radial {
    /// `g(r)`, of the gradient and divergence.
    Grad,
    /// `l(r)`, of the Laplacian.
    Lap,
}

/// The identity of an operator set, for the radial cache.
fn identity<C: PairCoefficients + ?Sized>(c: &C) -> usize {
    c as *const C as *const () as usize
}

/// A raw view of `out` for the colour-by-colour scatter.
struct Shared<T>(*mut T, usize);
// SAFETY: `for_each_pair` hands out `&mut` to elements that no other task
// touches at the same time (the strip colouring); the pointer is only a way
// to give those disjoint elements to tasks the borrow checker cannot see apart.
unsafe impl<T: Send> Sync for Shared<T> {}
unsafe impl<T: Send> Send for Shared<T> {}

impl PairList {
    /// One serial strip of `pairs`: a list for tests and serial tools.
    pub fn new(pairs: Vec<Pair>) -> PairList {
        let mut list = PairList {
            pairs,
            ..PairList::default()
        };
        list.set_strips(&[]);
        list
    }

    /// Clears the pairs and everything derived from them.
    pub fn clear(&mut self) {
        self.pairs.clear();
        self.strips.clear();
        self.radial_of = 0;
    }

    /// Sets the strip bounds (first pair of each strip after the first, in
    /// order). Called by the cell list, which guarantees the colouring
    /// property (module comment); anything else should pass none.
    pub(crate) fn set_strips(&mut self, starts: &[usize]) {
        self.strips.clear();
        self.strips.push(0);
        self.strips.extend_from_slice(starts);
        self.strips.push(self.pairs.len());
        if self.strips.len() - 1 < COLOURS || (self.strips.len() - 1) % COLOURS != 0 {
            self.strips = vec![0, self.pairs.len()];
        }
        self.radial_of = 0;
    }

    /// Strips (1 when the loops run serially).
    pub fn strip_count(&self) -> usize {
        self.strips.len().saturating_sub(1).max(1)
    }

    /// The pairs of `from` that `keep` accepts, in the same strips.
    pub fn filter_from(&mut self, from: &PairList, keep: impl Fn(&Pair) -> bool) {
        self.pairs.clear();
        let mut starts = Vec::with_capacity(from.strips.len());
        for (k, r) in from.strip_ranges().enumerate() {
            if k > 0 {
                starts.push(self.pairs.len());
            }
            self.pairs.extend(from.pairs[r].iter().filter(|p| keep(p)));
        }
        if from.strips.len() > 2 {
            self.set_strips(&starts);
        } else {
            self.set_strips(&[]);
        }
    }

    /// Keeps the pairs that `keep` accepts, in their strips.
    pub fn retain(&mut self, keep: impl Fn(&Pair) -> bool) {
        let from = std::mem::take(self);
        self.filter_from(&from, keep);
        // Reuse the old buffer next time rather than the new one's.
        self.radial = from.radial;
    }

    fn strip_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        self.strips.windows(2).map(|w| w[0]..w[1])
    }

    /// Evaluates `g(r)` and `l(r)` of `c` once per pair, in parallel: the
    /// operators called with this same `c` (the same object) then read them
    /// instead of calling `c` per pair and per operator; any other `c` is
    /// evaluated afresh. Cleared when the pairs change.
    pub fn cache_radial<C: PairCoefficients + ?Sized>(&mut self, c: &C) {
        self.radial.clear();
        self.radial.resize(self.pairs.len(), (0.0, 0.0));
        let pairs = &self.pairs;
        self.radial
            .par_iter_mut()
            .with_min_len(PAIRS_PER_TASK)
            .enumerate()
            .for_each(|(q, v)| *v = (c.grad_radial(pairs[q].r), c.lap_radial(pairs[q].r)));
        self.radial_of = identity(c);
    }

    /// `g(r)` or `l(r)` of pair `q` for `c`: the cached value when `c` is the cached set.
    #[inline]
    pub fn radial<C: PairCoefficients + ?Sized>(&self, q: usize, c: &C, which: Radial) -> f64 {
        if self.radial_of != 0 && self.radial_of == identity(c) {
            match which {
                Radial::Grad => self.radial[q].0,
                Radial::Lap => self.radial[q].1,
            }
        } else {
            match which {
                Radial::Grad => c.grad_radial(self.pairs[q].r),
                Radial::Lap => c.lap_radial(self.pairs[q].r),
            }
        }
    }

    /// Calls `f(q, pair, &mut out[i], &mut out[j])` for every pair `q`,
    /// colour by colour, the strips of a colour in parallel (module comment).
    pub fn for_each_pair<T: Send>(&self, out: &mut [T], f: impl Fn(usize, &Pair, &mut T, &mut T) + Sync) {
        let len = out.len();
        let shared = Shared(out.as_mut_ptr(), len);
        let run = |range: Range<usize>| {
            let shared = &shared;
            for q in range {
                let p = &self.pairs[q];
                let (i, j) = (p.i as usize, p.j as usize);
                assert!(
                    i != j && i < shared.1 && j < shared.1,
                    "pair ({i}, {j}) of {len} particles"
                );
                // SAFETY: i ≠ j, both in bounds; no other task holds them (colouring).
                let (a, b) = unsafe { (&mut *shared.0.add(i), &mut *shared.0.add(j)) };
                f(q, p, a, b);
            }
        };
        if self.strips.len() <= 2 {
            run(0..self.pairs.len());
            return;
        }
        let ranges: Vec<Range<usize>> = self.strip_ranges().collect();
        for colour in 0..COLOURS {
            ranges
                .par_iter()
                .skip(colour)
                .step_by(COLOURS)
                .for_each(|r| run(r.clone()));
        }
    }
}

/// `&mut [i32]` as atomics: parallel stores at computed, disjoint places.
pub fn as_atomic_i32(v: &mut [i32]) -> &[AtomicI32] {
    // SAFETY: AtomicI32 has the size and alignment of i32, and the exclusive
    // borrow keeps every other access out while the view lives.
    unsafe { &*(v as *mut [i32] as *const [AtomicI32]) }
}

/// `&mut [f64]` as atomic bit patterns (`f64::to_bits`), as `as_atomic_i32`.
pub fn as_atomic_f64(v: &mut [f64]) -> &[AtomicU64] {
    // SAFETY: AtomicU64 has the size of f64 and, on the 64-bit targets this
    // builds for, its alignment; the exclusive borrow as above.
    const _: () = assert!(std::mem::align_of::<AtomicU64>() == std::mem::align_of::<f64>());
    unsafe { &*(v as *mut [f64] as *const [AtomicU64]) }
}

/// `f(i, &mut out[i])` for every `i`, in parallel.
pub fn par_for_each<T: Send>(out: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
    out.par_iter_mut()
        .with_min_len(MIN_PARTICLES_PER_TASK)
        .enumerate()
        .for_each(|(i, o)| f(i, o));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Dim, Domain, Vec3};
    use crate::neighbours::CellList;
    use crate::operators::particle_sets::SplitMix64;

    fn random_set(dim: Dim, periodic: [bool; 3], n: usize, seed: u64) -> (Domain, Vec<Vec3>) {
        let hi = Vec3::new(1.0, 1.3, if dim == Dim::Three { 0.9 } else { 0.0 });
        let domain = Domain::new(dim, Vec3::zeros(), hi, periodic);
        let mut rng = SplitMix64::new(seed);
        let x = (0..n)
            .map(|_| {
                let mut p = Vec3::zeros();
                for k in 0..dim.d() {
                    p[k] = rng.uniform() * hi[k];
                }
                p
            })
            .collect();
        (domain, x)
    }

    /// The colouring property itself: within a colour, no particle is touched
    /// by two strips, on periodic and walled boxes, 2D and 3D.
    #[test]
    fn strips_of_one_colour_touch_disjoint_particles() {
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, false, false], 20_000, 0.031),
            (Dim::Two, [false, true, false], 5_000, 0.09),
            (Dim::Three, [true, true, true], 20_000, 0.08),
            (Dim::Three, [false, false, false], 20_000, 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, n, 3);
            let mut cells = CellList::new(&domain, r).unwrap();
            let mut list = PairList::default();
            cells.pair_list(&x, &mut list).unwrap();
            assert!(
                list.strip_count() >= 3,
                "{dim:?} {periodic:?}: {} strips",
                list.strip_count()
            );
            for colour in 0..COLOURS {
                let mut owner = vec![usize::MAX; n];
                for (k, range) in list.strip_ranges().enumerate().skip(colour).step_by(COLOURS) {
                    for p in &list.pairs[range] {
                        for i in [p.i as usize, p.j as usize] {
                            assert!(
                                owner[i] == usize::MAX || owner[i] == k,
                                "{dim:?} {periodic:?}: particle {i} in strips {} and {k}",
                                owner[i]
                            );
                            owner[i] = k;
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_parallel_emission_is_the_serial_pair_list() {
        for (dim, periodic, r) in [
            (Dim::Two, [true, true, false], 0.031),
            (Dim::Three, [false, false, false], 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, 20_000, 5);
            let mut cells = CellList::new(&domain, r).unwrap();
            let mut serial = Vec::new();
            cells.pairs(&x, &mut serial).unwrap();
            let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
            let mut list = PairList::default();
            pool.install(|| cells.pair_list(&x, &mut list).unwrap());
            assert_eq!(list.pairs, serial, "{dim:?}");
        }
    }

    #[test]
    fn a_scatter_has_the_same_bits_on_one_two_and_three_threads() {
        let (domain, x) = random_set(Dim::Two, [true, true, false], 30_000, 9);
        let mut cells = CellList::new(&domain, 0.021).unwrap();
        let mut list = PairList::default();
        cells.pair_list(&x, &mut list).unwrap();
        // Terms of very different sizes: any change of order changes the sums.
        let term = |p: &Pair| p.r * 10f64.powi((p.i % 29) as i32 - 14);
        let sums: Vec<Vec<f64>> = [1, 2, 3]
            .iter()
            .map(|&threads| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut out = vec![0.0; x.len()];
                pool.install(|| {
                    list.for_each_pair(&mut out, |_, p, a, b| {
                        *a += term(p);
                        *b -= 0.5 * term(p);
                    })
                });
                out
            })
            .collect();
        let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&sums[0]), bits(&sums[1]));
        assert_eq!(bits(&sums[0]), bits(&sums[2]));
        // And it is the sum: against a serial loop, within the round-off of
        // a reordered sum of k terms, k ε Σ|terms|.
        let (mut serial, mut size, mut k) = (vec![0.0; x.len()], vec![0.0; x.len()], vec![0.0; x.len()]);
        for p in &list.pairs {
            let (i, j) = (p.i as usize, p.j as usize);
            serial[i] += term(p);
            serial[j] -= 0.5 * term(p);
            size[i] += term(p).abs();
            size[j] += 0.5 * term(p).abs();
            k[i] += 1.0;
            k[j] += 1.0;
        }
        for i in 0..x.len() {
            let bound = k[i] * f64::EPSILON * size[i];
            assert!(
                (sums[0][i] - serial[i]).abs() <= bound,
                "{} vs {}",
                sums[0][i],
                serial[i]
            );
        }
        assert!(list.strip_count() >= 3, "the test needs strips");
    }
}
