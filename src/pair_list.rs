//! The pair list that the operators loop over, cut into strips of the cell
//! grid so that a pair loop runs on every core and gives the same bits
//! whatever the thread count.
//!
//! A pair loop scatters: pair `(i, j)` adds a term to `out[i]` and one to
//! `out[j]`. The cell list emits pairs strip by strip along the last axis
//! (y in 2D, z in 3D), each strip at least `m` cell rows high, a pair from
//! its lower slot, whose neighbours lie at most `m` rows ahead: a pair of
//! strip `k` touches strips `k` and `k + 1` only, and, across a periodic
//! boundary, strip 0 also touches the last. So every strip runs at once,
//! each in list order, writing a particle of its own strip in `out`, one of
//! the next strip in a first spill array and one of the last strip (from
//! strip 0) in a second: each element has one writer. Then each particle
//! combines `out`, its first spill and its second, in that order. Every sum
//! is then in an order fixed by the grid alone, never by the threads, and a
//! single thread walks the pairs in list order, with the locality of a
//! serial loop. Floating-point addition is not associative; this is what
//! makes a run's bits independent of `--threads`.

use crate::geometry::Vec3;
use crate::kernels::BATCH;
use crate::neighbours::Pair;
use crate::operators::PairCoefficients;
use rayon::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicI32, AtomicU64};

/// Particles per rayon task in per-particle loops: large enough that the
/// task overhead (about a microsecond) stays below 1 % of the work.
pub const MIN_PARTICLES_PER_TASK: usize = 1024;

/// A pair as the list keeps it: its particles, and how to find `dx` again
/// from the positions the search saw, bit for bit (9 bytes, packed: a
/// [`Pair`] is 32, and a list holds 15 a particle in 2D, 60 in 3D, so the
/// padding of an aligned key, 3 bytes, was 45 and 180 bytes a particle).
/// Its fields are read by value (a packed field has no reference).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(C, packed)]
pub struct PairKey {
    pub i: u32,
    pub j: u32,
    /// Bits `2k, 2k + 1`: the periodic image along axis `k` of the search's
    /// second particle (0: none, 1: `+L_k`, 2: `−L_k`); bit 7: that
    /// particle is `i` (the search met `j` first).
    code: u8,
}

/// `PairKey::code`: the search met `j` first.
const FLIPPED: u8 = 0x80;

impl PairKey {
    /// The key of the pair the search found from particle `a` (met first)
    /// to `b` at `dx_ab = x_b − (x_a − s)`, `s` the image shift of `b`
    /// (each component 0 or ±`L_k`) given as `image[k]` ∈ {−1, 0, 1}.
    pub(crate) fn new(a: u32, b: u32, image: [i8; 3]) -> PairKey {
        let mut code = if a < b { 0 } else { FLIPPED };
        for (k, &m) in image.iter().enumerate() {
            code |= match m {
                1 => 1,
                -1 => 2,
                _ => 0,
            } << (2 * k);
        }
        PairKey {
            i: a.min(b),
            j: a.max(b),
            code,
        }
    }
}

/// The pairs of a list.
#[derive(Clone, Debug)]
enum Store {
    /// As given (tests and serial tools).
    Explicit(Vec<Pair>),
    /// As the cell list found them: keys, and the positions it saw (wrapped
    /// into the box), by particle.
    Compact {
        keys: Vec<PairKey>,
        /// `d` numbers a particle (16 bytes in 2D, not a `Vec3`'s 24).
        pos: Vec<f64>,
        /// The image shift of each `code & 63` (a table: no branch a pair).
        shifts: Vec<[f64; 3]>,
        d: usize,
    },
}

impl Default for Store {
    fn default() -> Store {
        Store::Explicit(Vec::new())
    }
}

impl Store {
    fn len(&self) -> usize {
        match self {
            Store::Explicit(p) => p.len(),
            Store::Compact { keys, .. } => keys.len(),
        }
    }

    /// Pair `x` of the list, `dx` computed as the search did (the same bits).
    #[inline]
    fn get(&self, x: usize) -> Pair {
        match self {
            Store::Explicit(p) => p[x],
            Store::Compact { keys, pos, shifts, d } => match d {
                2 => resolve::<2>(&keys[x], pos, shifts),
                _ => resolve::<3>(&keys[x], pos, shifts),
            },
        }
    }

    /// The indices of the pairs of `range` that `keys` keeps, from its start
    /// until `BATCH` are kept, into `xs`: how many, and where the scan stopped.
    #[inline]
    fn kept<K: Keys>(&self, range: Range<usize>, keys: &K, xs: &mut [usize; BATCH]) -> (usize, usize) {
        let (mut m, mut x) = (0, range.start);
        while x < range.end && m < BATCH {
            let (i, j) = self.particles(x);
            if keys.keep(i, j) {
                xs[m] = x;
                m += 1;
            }
            x += 1;
        }
        (m, x)
    }

    /// The pairs `xs` (at most `BATCH`) made in `buf`, as [`Store::batch`] makes them.
    #[inline]
    fn gather<'s>(&self, xs: &[usize], buf: &'s mut [Pair; BATCH], with_dx: bool) -> &'s [Pair] {
        for (out, &x) in buf.iter_mut().zip(xs) {
            *out = if with_dx {
                self.get(x)
            } else {
                let (i, j) = self.particles(x);
                Pair { i, j, ..NO_PAIR }
            };
        }
        &buf[..xs.len()]
    }

    /// The particles `(i, j)` of pair `x`.
    #[inline]
    fn particles(&self, x: usize) -> (u32, u32) {
        match self {
            Store::Explicit(p) => (p[x].i, p[x].j),
            Store::Compact { keys, .. } => (keys[x].i, keys[x].j),
        }
    }

    /// The pairs `range` (at most `BATCH`): the list's own slice, or made in
    /// `buf`, with `dx` zero unless `with_dx` (loops that read only `i, j`).
    #[inline]
    fn batch<'s>(&'s self, range: Range<usize>, buf: &'s mut [Pair; BATCH], with_dx: bool) -> &'s [Pair] {
        match self {
            Store::Explicit(p) => &p[range],
            Store::Compact { keys, pos, shifts, d } => {
                let n = range.len();
                let keys = &keys[range];
                match (with_dx, d) {
                    (false, _) => buf
                        .iter_mut()
                        .zip(keys)
                        .for_each(|(out, k)| (out.i, out.j) = (k.i, k.j)),
                    (true, 2) => fill::<2>(keys, pos, shifts, buf),
                    (true, _) => fill::<3>(keys, pos, shifts, buf),
                }
                &buf[..n]
            }
        }
    }
}

/// The pair of key `k`: `dx = x_j − x_i` as the search computed it, from
/// the particle it met first, `dx_ab = x_b − (x_a − s)`, negated when that
/// was `j` (an exact negation).
#[inline(always)]
fn resolve<const D: usize>(k: &PairKey, pos: &[f64], shifts: &[[f64; 3]]) -> Pair {
    let flipped = k.code & FLIPPED != 0;
    let (a, b) = if flipped { (k.j, k.i) } else { (k.i, k.j) };
    // × ±1 is exact: the negation of the search's `dx`, bit for bit.
    let sign = if flipped { -1.0 } else { 1.0 };
    let (a, b) = (a as usize * D, b as usize * D);
    let (xa, xb, s) = (&pos[a..a + D], &pos[b..b + D], &shifts[(k.code & 63) as usize]);
    let mut dx = Vec3::zeros();
    for c in 0..D {
        dx[c] = sign * (xb[c] - (xa[c] - s[c]));
    }
    Pair { i: k.i, j: k.j, dx }
}

/// `resolve` for a batch of keys into `buf`.
fn fill<const D: usize>(keys: &[PairKey], pos: &[f64], shifts: &[[f64; 3]], buf: &mut [Pair; BATCH]) {
    for (out, k) in buf.iter_mut().zip(keys) {
        *out = resolve::<D>(k, pos, shifts);
    }
}

/// The image shift of every `PairKey::code & 63`, for box lengths `lengths`.
fn shift_table(lengths: &[f64; 3]) -> Vec<[f64; 3]> {
    (0..64u8)
        .map(|code| {
            std::array::from_fn(|c| match (code >> (2 * c)) & 3 {
                1 => lengths[c],
                2 => -lengths[c],
                _ => 0.0,
            })
        })
        .collect()
}

/// A zero pair, to fill batch buffers.
const NO_PAIR: Pair = Pair {
    i: 0,
    j: 0,
    dx: Vec3::new(0.0, 0.0, 0.0),
};

/// Which pairs a loop visits, told by their particles before anything else
/// of the pair is read.
trait Keys: Sync {
    /// Every pair: the batches are the list's own ranges.
    const ALL: bool;
    fn keep(&self, i: u32, j: u32) -> bool;
}

/// Every pair.
struct AllKeys;

impl Keys for AllKeys {
    const ALL: bool = true;
    #[inline(always)]
    fn keep(&self, _: u32, _: u32) -> bool {
        true
    }
}

/// The pairs `(i, j)` where the function is true.
struct KeysWhere<F>(F);

impl<F: Fn(u32, u32) -> bool + Sync> Keys for KeysWhere<F> {
    const ALL: bool = false;
    #[inline(always)]
    fn keep(&self, i: u32, j: u32) -> bool {
        (self.0)(i, j)
    }
}

/// Pairs with the strips they were emitted in.
#[derive(Clone, Debug, Default)]
pub struct PairList {
    store: Store,
    /// Strip `k` holds `pairs[strips[k]..strips[k + 1]]`.
    strips: Vec<usize>,
    /// Strip `k`'s leading part is `pairs[strips[k]..leads[k]]` (empty: the
    /// whole strip): the pairs of [`PairList::leading`], in the same list.
    leads: Vec<usize>,
    /// The strip of each particle (empty: one strip).
    strip_of: Vec<u32>,
    /// Strip 0 reaches the last strip (periodic along the strip axis): the
    /// loops need the second spill.
    wraps: bool,
    /// Where it wraps, each particle's place in the second spill, which
    /// holds the last strip's particles only (`NO_WRAP`: another strip's).
    wrap_slot: Vec<u32>,
    /// The last strip's particles.
    wrap_len: usize,
    /// Room for the spills of `for_each_pair`, reused across calls.
    scratch: Scratch,
}

/// Words for the spills of `for_each_pair` (any `T` up to 8-byte alignment).
#[derive(Default)]
struct Scratch(std::sync::Mutex<Vec<u64>>);

impl Clone for Scratch {
    fn clone(&self) -> Scratch {
        Scratch::default()
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Scratch")
    }
}

/// Where a pair of strip `k` writes one of its particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    /// The particle is in strip `k`: `out`.
    Own,
    /// In strip `k + 1`: the first spill.
    Next,
    /// In the last strip, from strip 0 across a periodic boundary: the second spill.
    Wrap,
}

/// `wrap_slot` of a particle outside the last strip.
const NO_WRAP: u32 = u32::MAX;

/// Which radial function of the pair coefficients an operator reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Radial {
    /// `g(r)`, of the gradient and divergence.
    Grad,
    /// `l(r)`, of the Laplacian.
    Lap,
}

impl Radial {
    /// `g(r)` or `l(r)` of `c`.
    #[inline]
    pub fn of<C: PairCoefficients + ?Sized>(self, c: &C, r: f64) -> f64 {
        match self {
            Radial::Grad => c.grad_radial(r),
            Radial::Lap => c.lap_radial(r),
        }
    }

    /// `g` or `l` of `c` at each distance of `r`, into `out` (as long): one
    /// call through `c` for a batch.
    #[inline]
    pub fn of_distances<C: PairCoefficients + ?Sized>(self, c: &C, r: &[f64], out: &mut [f64]) {
        match self {
            Radial::Grad => c.grad_radial_batch(r, out),
            Radial::Lap => c.lap_radial_batch(r, out),
        }
    }
}

/// The identity and the combination of a sum, for `for_each_pair`.
pub fn adding<T: Default + std::ops::AddAssign>() -> (T, fn(&mut T, T)) {
    (T::default(), |o, s| *o += s)
}

/// A raw view of one accumulator array (`out` or a spill) for the strips' tasks.
struct Shared<T>(*mut T);
// SAFETY: `for_each_pair_split` hands out `&mut` to elements that no other
// task touches at the same time (one writer per element, module comment);
// the pointer only gives those disjoint elements to tasks the borrow checker
// cannot see apart.
unsafe impl<T: Send> Sync for Shared<T> {}
unsafe impl<T: Send> Send for Shared<T> {}

impl PairList {
    /// One serial strip of `pairs`: a list for tests and serial tools.
    pub fn new(pairs: Vec<Pair>) -> PairList {
        let mut list = PairList {
            store: Store::Explicit(pairs),
            ..PairList::default()
        };
        list.set_strips(&[], Vec::new(), false);
        list
    }

    /// How many pairs.
    pub fn len(&self) -> usize {
        self.store.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The key and position buffers of the last compact list (emptied), to
    /// be refilled by the cell list and passed back to `set_compact`.
    pub(crate) fn take_compact(&mut self) -> (Vec<PairKey>, Vec<f64>) {
        match std::mem::take(&mut self.store) {
            Store::Compact { mut keys, pos, .. } => {
                keys.clear();
                (keys, pos)
            }
            Store::Explicit(_) => (Vec::new(), Vec::new()),
        }
    }

    /// The pairs as keys into `pos` (the search's wrapped positions, by
    /// particle, `d` numbers each) with the box lengths of its periodic images.
    pub(crate) fn set_compact(&mut self, keys: Vec<PairKey>, pos: Vec<f64>, lengths: [f64; 3], d: usize) {
        self.store = Store::Compact {
            keys,
            pos,
            shifts: shift_table(&lengths),
            d,
        };
    }

    /// Clears the pairs and everything derived from them.
    pub fn clear(&mut self) {
        match &mut self.store {
            Store::Explicit(p) => p.clear(),
            Store::Compact { keys, .. } => keys.clear(),
        }
        self.strips.clear();
        self.leads.clear();
        self.strip_of.clear();
    }

    /// Sets the strip bounds (first pair of each strip after the first, in
    /// order) and each particle's strip. Called by the cell list, which
    /// guarantees the property of the module comment; anything else should
    /// pass none (one strip). `wraps`: strip 0 reaches the last strip.
    pub(crate) fn set_strips(&mut self, starts: &[usize], strip_of: Vec<u32>, wraps: bool) {
        self.strips.clear();
        self.strips.push(0);
        self.strips.extend_from_slice(starts);
        self.strips.push(self.len());
        self.strip_of = strip_of;
        self.wraps = wraps;
        self.leads.clear();
        self.wrap_slot.clear();
        self.wrap_len = 0;
        if self.strips.len() < 3 || self.strip_of.is_empty() {
            self.strips = vec![0, self.len()];
            self.strip_of.clear();
            self.wraps = false;
        }
        if self.wraps {
            let last = (self.strip_count() - 1) as u32;
            let mut w = 0u32;
            self.wrap_slot.extend(self.strip_of.iter().map(|&s| {
                if s == last {
                    w += 1;
                    w - 1
                } else {
                    NO_WRAP
                }
            }));
            self.wrap_len = w as usize;
        }
    }

    /// The strip buffer of `pair_list`, to be refilled and passed back.
    pub(crate) fn take_strip_of(&mut self) -> Vec<u32> {
        std::mem::take(&mut self.strip_of)
    }

    /// Strips (1 when the loops run serially).
    pub fn strip_count(&self) -> usize {
        self.strips.len().saturating_sub(1).max(1)
    }

    /// Marks the first `ends[k] − start` pairs of each strip `k` as its
    /// leading part (`ends`: one a strip, in order). Called by the cell list,
    /// which puts them there.
    pub(crate) fn set_leads(&mut self, ends: &[usize]) {
        assert_eq!(ends.len(), self.strip_count(), "one leading end a strip");
        for (k, &e) in ends.iter().enumerate() {
            assert!(
                (self.strips[k]..=self.strips[k + 1]).contains(&e),
                "strip {k}: leading end {e} outside {}..{}",
                self.strips[k],
                self.strips[k + 1]
            );
        }
        self.leads.clear();
        self.leads.extend_from_slice(ends);
    }

    /// Moves the pairs `(i, j)` that `drop` accepts out of the leading part
    /// of their strip, to just after it, in place and on every core: the
    /// leading part keeps the others in their order, and the whole list holds
    /// the same pairs (in another order within a strip).
    pub fn demote(&mut self, drop: impl Fn(u32, u32) -> bool + Sync) {
        if self.leads.is_empty() {
            self.leads = self.strips[1..].to_vec();
        }
        let kept = match &mut self.store {
            Store::Explicit(p) => demote_in(p, &self.strips, &self.leads, |p| drop(p.i, p.j)),
            Store::Compact { keys, .. } => demote_in(keys, &self.strips, &self.leads, |k| drop(k.i, k.j)),
        };
        for (k, kept) in kept.into_iter().enumerate() {
            self.leads[k] = self.strips[k] + kept;
        }
    }

    /// Every pair, for the loops.
    pub fn all(&self) -> PairView<'_> {
        PairView {
            list: self,
            leading: false,
        }
    }

    /// The leading part of every strip (all pairs if none was set): the
    /// pressure's pairs, without the dummy particles', in the same list.
    pub fn leading(&self) -> PairView<'_> {
        PairView {
            list: self,
            leading: !self.leads.is_empty(),
        }
    }

    #[cfg(test)]
    fn strip_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        self.strips.windows(2).map(|w| w[0]..w[1])
    }

    #[cfg(test)]
    fn pairs_in(&self, range: Range<usize>) -> Vec<Pair> {
        range.map(|x| self.store.get(x)).collect()
    }

    #[cfg(test)]
    fn target(&self, k: usize, i: usize) -> Target {
        self.all().target(k, i)
    }
}

/// Pairs of a [`PairList`] to loop over: all of them, or the leading part
/// of each strip. Every loop runs on every core with the bits of one thread
/// (module comment).
#[derive(Clone, Copy, Debug)]
pub struct PairView<'a> {
    list: &'a PairList,
    leading: bool,
}

impl<'a> PairView<'a> {
    /// Frees the list's room for spills (grown again by the next loop that
    /// spills): for a stretch of the step with no pair loop and much else
    /// alive, the PPE's solve.
    pub fn release_scratch(&self) {
        *self.list.scratch.0.lock().unwrap_or_else(|e| e.into_inner()) = Vec::new();
    }

    /// Strips (1 when the loops run serially).
    pub fn strip_count(&self) -> usize {
        self.list.strip_count()
    }

    /// Strip 0 reaches the last strip: a loop needs its second spill.
    pub fn wraps(&self) -> bool {
        self.list.wraps
    }

    /// The length of the second spill: the last strip's particles where the
    /// list wraps, else none.
    pub fn wrap_len(&self) -> usize {
        self.list.wrap_len
    }

    /// Particle `i`'s entries in the spills of a split loop (`next` as long
    /// as the particles or empty, `wrap` `wrap_len()` long), in the order
    /// they are combined.
    pub fn spilled<'s, T>(&self, i: usize, next: &'s [T], wrap: &'s [T]) -> impl Iterator<Item = &'s T> + 's {
        next.get(i).into_iter().chain(self.wrap_index(i).map(|w| &wrap[w]))
    }

    /// Particle `i`'s place in the second spill, if it has one.
    #[inline]
    pub fn wrap_index(&self, i: usize) -> Option<usize> {
        match self.list.wrap_slot.get(i) {
            Some(&w) if w != NO_WRAP => Some(w as usize),
            _ => None,
        }
    }

    /// The pairs, strip after strip.
    pub fn iter(&self) -> PairIter<'a> {
        PairIter {
            view: *self,
            strip: 0,
            inner: 0..0,
        }
    }

    /// How many pairs.
    pub fn len(&self) -> usize {
        (0..self.list.strips.len().saturating_sub(1))
            .map(|k| Self::range(self.list, self.leading, k).len())
            .sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The pairs that `keep` accepts, in list order, found on every core.
    pub fn par_filter(&self, keep: impl Fn(&Pair) -> bool + Sync + Send) -> Vec<Pair> {
        let ranges: Vec<Range<usize>> = self.strip_ranges().collect();
        let store = &self.list.store;
        ranges
            .into_par_iter()
            .flat_map_iter(|r| r.map(|x| store.get(x)).filter(|p| keep(p)).collect::<Vec<_>>())
            .collect()
    }

    fn range(list: &PairList, leading: bool, k: usize) -> Range<usize> {
        let end = if leading { list.leads[k] } else { list.strips[k + 1] };
        list.strips[k]..end
    }

    fn strip_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        (0..self.list.strips.len().saturating_sub(1)).map(|k| Self::range(self.list, self.leading, k))
    }

    /// Where a pair of strip `k` writes particle `i`.
    #[inline]
    fn target(&self, k: usize, i: usize) -> Target {
        if self.list.strip_of.is_empty() {
            return Target::Own;
        }
        let s = self.list.strip_of[i] as usize;
        if s == k {
            Target::Own
        } else if s == k + 1 {
            Target::Next
        } else {
            // Only strip 0 reaches past its successor: across the periodic
            // boundary, into the last strip. Anything else breaks the one-writer
            // rule, so it stops here rather than race.
            assert!(
                k == 0 && s + 1 == self.list.strip_count() && self.list.wraps,
                "pair of strip {k} reaches particle {i} of strip {s}"
            );
            Target::Wrap
        }
    }

    /// [`PairView::target`] as the accumulator it names (0: `out`, 1: the
    /// first spill, 2: the second) and the element in it, with no branch
    /// between the first two: 41 % of the pairs cross into the next strip,
    /// in no order a branch predictor follows.
    #[inline(always)]
    fn place(&self, k: usize, i: usize) -> (usize, usize) {
        if self.list.strip_of.is_empty() {
            return (0, i);
        }
        let d = (self.list.strip_of[i] as usize).wrapping_sub(k);
        if d > 1 {
            // Checked as `target` checks it (it stops on anything but a wrap).
            let _ = self.target(k, i);
            return (2, self.list.wrap_slot[i] as usize);
        }
        (d, i)
    }

    /// Calls `f(pair, a, b)` for every pair, where `a` and `b` are
    /// the accumulators of its particles `i` and `j`: an element of `out`
    /// or of a spill (module comment), the spills starting at `identity`;
    /// then `combine(&mut out[i], spill)` for the first spill and the second.
    pub fn for_each_pair<T: Send + Sync + Copy>(
        &self,
        out: &mut [T],
        identity: T,
        combine: impl Fn(&mut T, T) + Sync,
        f: impl Fn(&Pair, &mut T, &mut T) + Sync,
    ) {
        self.for_each_pair_with(out, identity, combine, |_, _| {}, |p, _, a, b| f(p, a, b));
    }

    /// As `for_each_pair`, `f` also given a number per pair that `pre` puts
    /// in `k[x]` for each batch of at most `BATCH` pairs beforehand (a
    /// weight or kernel asked once a batch at the batch's distances, see
    /// [`Radial::of_distances`]).
    pub fn for_each_pair_with<T: Send + Sync + Copy>(
        &self,
        out: &mut [T],
        identity: T,
        combine: impl Fn(&mut T, T) + Sync,
        pre: impl Fn(&[f64], &mut [f64]) + Sync,
        f: impl Fn(&Pair, f64, &mut T, &mut T) + Sync,
    ) {
        self.combined_loop(out, (identity, combine), pre, move |p, v, _, a, b| f(p, v, a, b));
    }

    /// `for_each_pair_with` for an `f` also told whether the pair is in
    /// the list's leading part.
    fn combined_loop<T: Send + Sync + Copy>(
        &self,
        out: &mut [T],
        sum: (T, impl Fn(&mut T, T) + Sync),
        pre: impl Fn(&[f64], &mut [f64]) + Sync,
        f: impl Fn(&Pair, f64, bool, &mut T, &mut T) + Sync,
    ) {
        self.combined_loop_of(&AllKeys, true, out, sum, pre, f);
    }

    /// `combined_loop` over the pairs that `keys` keeps, their `dx` zero
    /// unless `with_dx`.
    fn combined_loop_of<K: Keys, T: Send + Sync + Copy>(
        &self,
        keys: &K,
        with_dx: bool,
        out: &mut [T],
        (identity, combine): (T, impl Fn(&mut T, T) + Sync),
        pre: impl Fn(&[f64], &mut [f64]) + Sync,
        f: impl Fn(&Pair, f64, bool, &mut T, &mut T) + Sync,
    ) {
        if self.list.strip_of.is_empty() {
            self.split_loop_of(keys, with_dx, out, [&mut [], &mut []], pre, f);
            return;
        }
        let n = out.len();
        // The spills in the list's scratch (no allocation once it has grown),
        // or in a fresh buffer if a loop runs inside another.
        let mut fresh = Vec::new();
        let mut guard = self.list.scratch.0.try_lock().ok();
        // The second spill only for the last strip, where strip 0 reaches it.
        let slots_len = n + self.wrap_len();
        let words = (slots_len * std::mem::size_of::<T>()).div_ceil(8);
        let buffer: &mut Vec<u64> = guard.as_deref_mut().unwrap_or(&mut fresh);
        if buffer.len() < words {
            // Exactly: doubling would hold up to twice the largest loop's need.
            buffer.reserve_exact(words - buffer.len());
            buffer.resize(words, 0);
        }
        assert!(std::mem::align_of::<T>() <= std::mem::align_of::<u64>());
        // SAFETY: the buffer has room for `slots_len` values of T, suitably
        // aligned (asserted); it is borrowed exclusively here; as MaybeUninit
        // nothing is read before it is written just below.
        let slots =
            unsafe { std::slice::from_raw_parts_mut(buffer.as_mut_ptr() as *mut std::mem::MaybeUninit<T>, slots_len) };
        slots.par_iter_mut().with_min_len(MIN_PARTICLES_PER_TASK).for_each(|s| {
            s.write(identity);
        });
        // SAFETY: every slot now holds a T; T is Copy, so nothing is dropped.
        let slots = unsafe { std::slice::from_raw_parts_mut(slots.as_mut_ptr() as *mut T, slots_len) };
        let (next, wrap) = slots.split_at_mut(n);
        self.split_loop_of(keys, with_dx, out, [next, wrap], pre, f);
        let (next, wrap) = (&*next, &*wrap);
        par_for_each(out, |i, o| {
            for s in self.spilled(i, next, wrap) {
                combine(o, *s);
            }
        });
    }

    /// `for_each_pair` over the pairs where `c`'s radial function `which` is
    /// not zero, handing `f` its value `k(r)`: the loop of every pair
    /// operator. `k` is asked a batch of pairs at a time ([`Radial::of_distances`]).
    pub fn for_each_weighted_pair<T: Send + Sync + Copy, C: PairCoefficients + ?Sized>(
        &self,
        (c, which): (&C, Radial),
        out: &mut [T],
        (identity, combine): (T, impl Fn(&mut T, T) + Sync),
        f: impl Fn(&Pair, f64, &mut T, &mut T) + Sync,
    ) {
        let f = nonzero(move |p, k, _, a, b| f(p, k, a, b));
        self.combined_loop(out, (identity, combine), batch_of(c, which), f);
    }

    /// As `for_each_weighted_pair`, over the pairs `(i, j)` where `keep(i, j)`:
    /// the others are passed over before their positions are read (a sum
    /// wanted at a few particles). A particle all of whose pairs are kept gets
    /// the bits of `for_each_weighted_pair`.
    pub fn for_each_weighted_pair_where<T: Send + Sync + Copy, C: PairCoefficients + ?Sized>(
        &self,
        (c, which): (&C, Radial),
        keep: impl Fn(u32, u32) -> bool + Sync,
        out: &mut [T],
        (identity, combine): (T, impl Fn(&mut T, T) + Sync),
        f: impl Fn(&Pair, f64, &mut T, &mut T) + Sync,
    ) {
        let f = nonzero(move |p, k, _, a, b| f(p, k, a, b));
        self.combined_loop_of(&KeysWhere(keep), true, out, (identity, combine), batch_of(c, which), f);
    }

    /// As `for_each_pair`, for a loop that reads only the particles `i, j`
    /// of each pair, over the pairs where `keep(i, j)` (the others are passed
    /// over): `f(i, j, a, b)`.
    pub fn for_each_key_where<T: Send + Sync + Copy>(
        &self,
        keep: impl Fn(u32, u32) -> bool + Sync,
        out: &mut [T],
        (identity, combine): (T, impl Fn(&mut T, T) + Sync),
        f: impl Fn(u32, u32, &mut T, &mut T) + Sync,
    ) {
        let pre = |_: &[f64], _: &mut [f64]| {};
        let f = move |p: &Pair, _, _, a: &mut T, b: &mut T| f(p.i, p.j, a, b);
        self.combined_loop_of(&KeysWhere(keep), false, out, (identity, combine), pre, f);
    }

    /// As `for_each_weighted_pair`, `f(pair, k, leads, a, b)` also told
    /// whether the pair is in the list's leading part ([`PairList::leading`]):
    /// one pass for a sum over every pair and one over the leading pairs,
    /// each in the order of its own loop (a pair outside the leading part
    /// comes after the leading pairs of its strip).
    pub fn for_each_weighted_pair_marked<T: Send + Sync + Copy, C: PairCoefficients + ?Sized>(
        &self,
        (c, which): (&C, Radial),
        out: &mut [T],
        (identity, combine): (T, impl Fn(&mut T, T) + Sync),
        f: impl Fn(&Pair, f64, bool, &mut T, &mut T) + Sync,
    ) {
        self.combined_loop(out, (identity, combine), batch_of(c, which), nonzero(f));
    }

    /// As `for_each_weighted_pair`, leaving the spills uncombined (see
    /// `for_each_pair_split`).
    pub fn for_each_weighted_pair_split<T: Send, C: PairCoefficients + ?Sized>(
        &self,
        (c, which): (&C, Radial),
        out: &mut [T],
        spills: [&mut [T]; 2],
        f: impl Fn(&Pair, f64, &mut T, &mut T) + Sync,
    ) {
        let f = nonzero(move |p, k, _, a, b| f(p, k, a, b));
        self.split_loop(out, spills, batch_of(c, which), f);
    }

    /// As `for_each_weighted_pair_split`, `f` given both radial functions of
    /// `c`, `(l(r), g(r))`, at the pairs where either is not zero: a loop that
    /// sums a Laplacian's terms and a gradient's (or a divergence's) at once,
    /// each with the bits of its own loop where it skips the pairs whose own
    /// coefficient is zero.
    pub fn for_each_lap_grad_pair_split<T: Send, C: PairCoefficients + ?Sized>(
        &self,
        c: &C,
        out: &mut [T],
        spills: [&mut [T]; 2],
        f: impl Fn(&Pair, (f64, f64), &mut T, &mut T) + Sync,
    ) {
        // A batch is at most BATCH pairs: `r` once, both functions at it.
        let pre = |r: &[f64], k: &mut [(f64, f64)]| {
            let (mut l, mut g) = ([0.0; BATCH], [0.0; BATCH]);
            let m = r.len();
            c.lap_radial_batch(r, &mut l[..m]);
            c.grad_radial_batch(r, &mut g[..m]);
            for ((k, &l), &g) in k.iter_mut().zip(&l[..m]).zip(&g[..m]) {
                *k = (l, g);
            }
        };
        self.split_loop(out, spills, pre, move |p, (l, g), _, a, b| {
            if l != 0.0 || g != 0.0 {
                f(p, (l, g), a, b);
            }
        });
    }

    /// As `for_each_pair`, leaving the spills uncombined (when there are
    /// strips the first as long as `out` and the second `wrap_len()` long,
    /// particle `i` at `wrap_index(i)`; both empty otherwise).
    pub fn for_each_pair_split<T: Send>(
        &self,
        out: &mut [T],
        spills: [&mut [T]; 2],
        f: impl Fn(&Pair, &mut T, &mut T) + Sync,
    ) {
        self.split_loop(out, spills, |_: &[f64], _: &mut [()]| {}, |p, _, _, a, b| f(p, a, b));
    }

    /// As `for_each_pair_split`, for a loop that reads only the particles
    /// `i, j` of each pair: `dx` is not found again (it costs two position
    /// reads a pair).
    pub fn for_each_key_split<T: Send>(
        &self,
        out: &mut [T],
        spills: [&mut [T]; 2],
        f: impl Fn(u32, u32, &mut T, &mut T) + Sync,
    ) {
        self.split_loop_as(
            false,
            out,
            spills,
            |_: &[f64], _: &mut [()]| {},
            |p, _, _, a, b| f(p.i, p.j, a, b),
        );
    }

    /// The loop under every other: each strip's pairs in order, a batch of
    /// at most `BATCH` at a time, `pre` filling a number per pair of the
    /// batch, then `f` per pair (told whether the pair leads).
    fn split_loop<T: Send, V: Copy + Default>(
        &self,
        out: &mut [T],
        spills: [&mut [T]; 2],
        pre: impl Fn(&[f64], &mut [V]) + Sync,
        f: impl Fn(&Pair, V, bool, &mut T, &mut T) + Sync,
    ) {
        self.split_loop_as(true, out, spills, pre, f);
    }

    /// `split_loop`, the pairs' `dx` zero unless `with_dx`; `V` is what
    /// `pre` finds for each pair (one radial function, or two).
    fn split_loop_as<T: Send, V: Copy + Default>(
        &self,
        with_dx: bool,
        out: &mut [T],
        spills: [&mut [T]; 2],
        pre: impl Fn(&[f64], &mut [V]) + Sync,
        f: impl Fn(&Pair, V, bool, &mut T, &mut T) + Sync,
    ) {
        self.split_loop_of(&AllKeys, with_dx, out, spills, pre, f);
    }

    /// `split_loop_as` over the pairs that `keys` keeps: each batch is the
    /// next `BATCH` kept pairs of the strip, in list order.
    fn split_loop_of<K: Keys, T: Send, V: Copy + Default>(
        &self,
        keys: &K,
        with_dx: bool,
        out: &mut [T],
        spills: [&mut [T]; 2],
        pre: impl Fn(&[f64], &mut [V]) + Sync,
        f: impl Fn(&Pair, V, bool, &mut T, &mut T) + Sync,
    ) {
        let len = out.len();
        let [next, wrap] = spills;
        let wrap_len = self.wrap_len();
        assert!(
            self.list.strip_of.is_empty()
                || (next.len() == len && wrap.len() == wrap_len && self.list.strip_of.len() >= len),
            "spills of {} and {} for {len} particles",
            next.len(),
            wrap.len()
        );
        let views = [
            Shared(out.as_mut_ptr()),
            Shared(next.as_mut_ptr()),
            Shared(wrap.as_mut_ptr()),
        ];
        let run = |k: usize, range: Range<usize>| {
            let views = &views;
            // The strip's leading pairs end here (all of a leading view's do).
            let lead_end = if self.list.leads.is_empty() {
                range.end
            } else {
                self.list.leads[k]
            };
            let visit = |p: &Pair, v: V, x: usize| {
                let (i, j) = (p.i as usize, p.j as usize);
                assert!(i != j && i < len && j < len, "pair ({i}, {j}) of {len} particles");
                let ((vi, xi), (vj, xj)) = (self.place(k, i), self.place(k, j));
                // SAFETY: i ≠ j, both in bounds of their arrays (asserted; a `Wrap`
                // target is in the last strip, which has its slot of the second
                // spill); no other task writes the same element of the same array
                // (module comment, checked by `target`).
                let (a, b) = unsafe { (&mut *views[vi].0.add(xi), &mut *views[vj].0.add(xj)) };
                f(p, v, x < lead_end, a, b);
            };
            let mut values = [V::default(); BATCH];
            let mut buf = [NO_PAIR; BATCH];
            let store = &self.list.store;
            // Each batch's distances, for a `pre` that reads them.
            let wants_r = with_dx && std::mem::size_of::<V>() > 0;
            let mut r = [0.0; BATCH];
            let distances = |batch: &[Pair], r: &mut [f64; BATCH]| {
                if wants_r {
                    for (r, p) in r.iter_mut().zip(batch) {
                        *r = p.r();
                    }
                }
            };
            if K::ALL {
                for start in range.clone().step_by(BATCH) {
                    let batch = store.batch(start..(start + BATCH).min(range.end), &mut buf, with_dx);
                    let values = &mut values[..batch.len()];
                    distances(batch, &mut r);
                    pre(&r[..batch.len()], values);
                    for ((p, &v), x) in batch.iter().zip(values.iter()).zip(start..) {
                        visit(p, v, x);
                    }
                }
            } else {
                let (mut xs, mut from) = ([0usize; BATCH], range.start);
                while from < range.end {
                    let (m, end) = store.kept(from..range.end, keys, &mut xs);
                    let batch = store.gather(&xs[..m], &mut buf, with_dx);
                    let values = &mut values[..m];
                    distances(batch, &mut r);
                    pre(&r[..m], values);
                    for ((p, &v), &x) in batch.iter().zip(values.iter()).zip(&xs[..m]) {
                        visit(p, v, x);
                    }
                    from = end;
                }
            }
        };
        if self.list.strip_of.is_empty() {
            for (k, range) in self.strip_ranges().enumerate() {
                run(k, range);
            }
            return;
        }
        // One task a strip: strips differ in work (a tank's rows above the
        // water hold no pairs), and rayon's halving alone left one thread
        // with twice the other's pairs in the tank.
        let ranges: Vec<Range<usize>> = self.strip_ranges().collect();
        ranges
            .into_par_iter()
            .with_max_len(1)
            .enumerate()
            .for_each(|(k, range)| run(k, range));
    }
}

/// The pairs of a [`PairView`], strip after strip.
pub struct PairIter<'a> {
    view: PairView<'a>,
    strip: usize,
    inner: Range<usize>,
}

impl Iterator for PairIter<'_> {
    type Item = Pair;

    fn next(&mut self) -> Option<Pair> {
        loop {
            if let Some(x) = self.inner.next() {
                return Some(self.view.list.store.get(x));
            }
            let list = self.view.list;
            if self.strip + 1 >= list.strips.len() {
                return None;
            }
            self.inner = PairView::range(list, self.view.leading, self.strip);
            self.strip += 1;
        }
    }
}

impl<'a> IntoIterator for PairView<'a> {
    type Item = Pair;
    type IntoIter = PairIter<'a>;

    fn into_iter(self) -> PairIter<'a> {
        self.iter()
    }
}

/// `PairList::demote` on the items of either store: how many each strip's
/// leading part keeps.
fn demote_in<T: Copy + Send + Sync>(
    items: &mut [T],
    strips: &[usize],
    leads: &[usize],
    drop: impl Fn(&T) -> bool + Sync,
) -> Vec<usize> {
    let mut rest = items;
    let mut parts = Vec::with_capacity(leads.len());
    for (k, &end) in leads.iter().enumerate() {
        let (strip, tail) = rest.split_at_mut(strips[k + 1] - strips[k]);
        parts.push(&mut strip[..end - strips[k]]);
        rest = tail;
    }
    parts
        .into_par_iter()
        .with_max_len(1)
        .map(|lead| {
            let mut dropped = Vec::new();
            let mut w = 0;
            for x in 0..lead.len() {
                let p = lead[x];
                if drop(&p) {
                    dropped.push(p);
                } else {
                    lead[w] = p;
                    w += 1;
                }
            }
            lead[w..].copy_from_slice(&dropped);
            w
        })
        .collect()
}

/// The `pre` of a weighted loop: `c`'s `which` at a batch of distances.
fn batch_of<C: PairCoefficients + ?Sized>(c: &C, which: Radial) -> impl Fn(&[f64], &mut [f64]) + Sync + '_ {
    move |r, k| which.of_distances(c, r, k)
}

/// `f` of a weighted loop, called only where the coefficient is not zero.
fn nonzero<T>(f: impl Fn(&Pair, f64, bool, &mut T, &mut T) + Sync) -> impl Fn(&Pair, f64, bool, &mut T, &mut T) + Sync {
    move |p, k, lead, a, b| {
        if k != 0.0 {
            f(p, k, lead, a, b);
        }
    }
}

/// `list` emptied, with room for the `counts` pairs of its strips, and the
/// room cut into one chunk a strip, to be written on every core (then
/// `set_len` to the total); `starts` gets the first pair of each strip after
/// the first. The list grows to what it holds and 1/32 more, not to the next
/// power of two: lists are long and kept across steps.
pub(crate) fn strip_chunks<'a, T>(
    list: &'a mut Vec<T>,
    counts: &[usize],
    starts: &mut Vec<usize>,
) -> Vec<&'a mut [std::mem::MaybeUninit<T>]> {
    let total: usize = counts.iter().sum();
    list.clear();
    if total > list.capacity() {
        list.reserve_exact(total + total / 32);
    }
    let mut rest = &mut list.spare_capacity_mut()[..total];
    let mut chunks = Vec::with_capacity(counts.len());
    for (k, &n) in counts.iter().enumerate() {
        if k > 0 {
            starts.push(total - rest.len());
        }
        let (chunk, tail) = rest.split_at_mut(n);
        chunks.push(chunk);
        rest = tail;
    }
    chunks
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

    /// MPS operators of Koshizuka's weight, the gradient's support `r` and
    /// the Laplacian's `r_lap`, on a lattice of `r / 3.1`.
    fn koshizuka_ops(dim: Dim, r: f64, r_lap: f64) -> crate::operators::MpsOperators<crate::kernels::Koshizuka> {
        use crate::operators::{MpsOperators, Normalisation};
        let weight = std::sync::Arc::new(crate::kernels::Koshizuka);
        MpsOperators::with_normalisation(weight, dim, r, r_lap, r / 3.1, Normalisation::Lattice)
    }

    /// The one-writer property itself: every pair of strip `k` has its
    /// particles in strip `k`, `k + 1`, or (from strip 0 only) the last
    /// strip, on periodic and walled boxes, 2D and 3D (`target` panics
    /// otherwise), and the strips are many enough to share among threads.
    #[test]
    fn a_pair_reaches_only_its_strip_the_next_and_from_strip_0_the_last() {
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
                list.strip_count() >= 4,
                "{dim:?} {periodic:?}: {} strips",
                list.strip_count()
            );
            let mut wraps = 0;
            let view = list.all();
            for (k, range) in list.strip_ranges().enumerate() {
                for p in &list.pairs_in(range) {
                    for i in [p.i as usize, p.j as usize] {
                        let t = list.target(k, i);
                        wraps += usize::from(t == Target::Wrap);
                        // The loops' index of the array and element: `target`'s.
                        let placed = match t {
                            Target::Own => (0, i),
                            Target::Next => (1, i),
                            Target::Wrap => (2, list.wrap_slot[i] as usize),
                        };
                        assert_eq!(view.place(k, i), placed, "strip {k}, particle {i}");
                    }
                }
            }
            // A particle two strips ahead, or one behind, stops the loop.
            for (k, s) in [(0, 2), (2, 1), (list.strip_count() - 1, 0)] {
                let i = list.strip_of.iter().position(|&t| t as usize == s).unwrap();
                let place = std::panic::AssertUnwindSafe(|| view.place(k, i));
                let stopped = std::panic::catch_unwind(place).is_err();
                assert!(
                    stopped,
                    "{dim:?} {periodic:?}: strip {k} wrote particle {i} of strip {s}"
                );
            }
            // Pairs across the periodic seam of the strip axis, and only there.
            assert_eq!(
                wraps > 0,
                periodic[dim.d() - 1],
                "{dim:?} {periodic:?}: {wraps} wrapped"
            );
        }
    }

    /// A list keeps 9-byte keys and finds each pair's `dx` again from the
    /// positions: the very pairs of the search, bit for bit, in its order,
    /// across periodic seams too (2D and 3D, periodic or walled).
    #[test]
    fn the_kept_keys_give_the_search_s_own_pairs_bit_for_bit() {
        assert_eq!(std::mem::size_of::<PairKey>(), 9);
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, true, false], 5_000, 0.09),
            (Dim::Three, [true, true, true], 20_000, 0.08),
            (Dim::Three, [false, false, false], 20_000, 0.08),
        ] {
            let (domain, mut x) = random_set(dim, periodic, n, 8);
            // Some particles just outside a periodic box: wrapped by the search.
            for p in x.iter_mut().step_by(97) {
                for k in 0..dim.d() {
                    if periodic[k] {
                        p[k] += if p[k] > 0.5 { 1e-3 } else { -1e-3 };
                    }
                }
            }
            let mut cells = CellList::new(&domain, r).unwrap();
            let mut explicit = Vec::new();
            cells.pairs(&x, &mut explicit).unwrap();
            let mut list = PairList::default();
            cells.pair_list(&x, &mut list).unwrap();
            let got: Vec<Pair> = list.all().iter().collect();
            assert_eq!(got.len(), explicit.len(), "{dim:?} {periodic:?}");
            let bits = |p: &Pair| (p.i, p.j, p.dx.map(f64::to_bits));
            for (a, b) in got.iter().zip(&explicit) {
                assert_eq!(bits(a), bits(b), "{dim:?} {periodic:?}");
            }
        }
    }

    /// One pass with both radial functions sums a Laplacian's terms and a
    /// gradient's with the bits of each one's own loop (each skipping the
    /// pairs whose own coefficient is zero), its spills combined in the
    /// list's order; the Laplacian's support is the smaller, so that some
    /// pairs carry only a gradient term.
    #[test]
    fn the_lap_grad_loop_sums_each_radial_with_the_bits_of_its_own_loop() {
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, false, false], 500, 0.7), // one strip: the serial path
            (Dim::Three, [false, false, false], 20_000, 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, n, 11);
            let mut cells = CellList::new(&domain, r).unwrap();
            let mut list = PairList::default();
            cells.pair_list(&x, &mut list).unwrap();
            let ops = koshizuka_ops(dim, r, 0.7 * r);
            let view = list.all();
            // Terms of very different sizes: any change of order changes the sums.
            let term = |p: &Pair| p.r() * 10f64.powi((p.i % 29) as i32 - 14);
            let own = |which: Radial| {
                let mut out = vec![0.0; n];
                view.for_each_weighted_pair((&ops, which), &mut out, adding(), |p, k, a, b| {
                    *a += term(p) * k;
                    *b -= term(p) * k;
                });
                out
            };
            let (lap, grad) = (own(Radial::Lap), own(Radial::Grad));
            let parts = if view.strip_count() > 1 { n } else { 0 };
            let wraps = if parts > 0 { view.wrap_len() } else { 0 };
            let (mut mine, mut next, mut wrap) =
                (vec![(0.0, 0.0); n], vec![(0.0, 0.0); parts], vec![(0.0, 0.0); wraps]);
            view.for_each_lap_grad_pair_split(&ops, &mut mine, [&mut next, &mut wrap], |p, (l, g), a, b| {
                if l != 0.0 {
                    a.0 += term(p) * l;
                    b.0 -= term(p) * l;
                }
                if g != 0.0 {
                    a.1 += term(p) * g;
                    b.1 -= term(p) * g;
                }
            });
            let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
            for i in 0..n {
                let (mut l, mut g) = mine[i];
                for s in view.spilled(i, &next, &wrap) {
                    l += s.0;
                    g += s.1;
                }
                assert!(same(l, lap[i]) && same(g, grad[i]), "{dim:?}: particle {i}");
            }
            let only_grad = view
                .iter()
                .filter(|p| ops.lap_radial(p.r()) == 0.0 && ops.grad_radial(p.r()) != 0.0)
                .count();
            assert!(only_grad > 0, "{dim:?}: no pair outside the Laplacian's support");
        }
    }

    /// A loop over the pairs that a predicate keeps gives every particle all
    /// of whose pairs it keeps the bits of the loop over every pair (the
    /// spills too, and with the leading part's flag), and reaches no pair it
    /// drops; the key loop likewise, with the pairs' particles alone.
    #[test]
    fn a_loop_over_kept_pairs_gives_their_particles_the_bits_of_the_whole_loop() {
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, false, false], 500, 0.7), // one strip: the serial path
            (Dim::Three, [true, true, true], 20_000, 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, n, 13);
            let mut cells = CellList::new(&domain, r).unwrap();
            let mut list = PairList::default();
            cells
                .pair_list_leading(&x, &mut list, |i| i % 5 != 2, |_| false)
                .unwrap();
            let ops = koshizuka_ops(dim, r, r);
            // A few particles, as a free surface is of a flow.
            let at = |i: u32| i % 37 == 0;
            let keep = |i: u32, j: u32| at(i) || at(j);
            for view in [list.all(), list.leading()] {
                let term = |p: &Pair| p.r() * 10f64.powi((p.j % 29) as i32 - 14);
                let mut whole = vec![0.0; n];
                view.for_each_weighted_pair((&ops, Radial::Grad), &mut whole, adding(), |p, k, a, b| {
                    *a += term(p) * k;
                    *b -= term(p) * k;
                });
                let mut kept = vec![0.0; n];
                let dropped = std::sync::atomic::AtomicUsize::new(0);
                view.for_each_weighted_pair_where((&ops, Radial::Grad), keep, &mut kept, adding(), |p, k, a, b| {
                    if !keep(p.i, p.j) {
                        dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    *a += term(p) * k;
                    *b -= term(p) * k;
                });
                assert_eq!(dropped.into_inner(), 0, "{dim:?}: a dropped pair was visited");
                let mut checked = 0;
                for i in (0..n as u32).filter(|&i| at(i)) {
                    let i = i as usize;
                    assert_eq!(kept[i].to_bits(), whole[i].to_bits(), "{dim:?}: particle {i}");
                    checked += usize::from(whole[i] != 0.0);
                }
                assert!(checked > 10, "{dim:?}: {checked} particles with pairs");
                // The key loop: who has a neighbour among the particles `at`.
                let mut near = vec![false; n];
                view.for_each_key_where(keep, &mut near, (false, |a, b| *a |= b), |i, j, a, b| {
                    *a |= at(j);
                    *b |= at(i);
                });
                let mut want = vec![false; n];
                for p in view.iter() {
                    want[p.i as usize] |= at(p.j);
                    want[p.j as usize] |= at(p.i);
                }
                assert_eq!(near, want, "{dim:?}");
            }
        }
    }

    /// Inert particles (dummies) lose only their pairs with each other: the
    /// list with them is the list without, those pairs left out and every
    /// other pair in its place and order, bit for bit, its leading part too.
    #[test]
    fn a_list_leaves_out_the_pairs_of_two_inert_particles_and_nothing_else() {
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, false, false], 500, 0.7), // one strip: the serial path
            (Dim::Three, [false, false, false], 20_000, 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, n, 7);
            let lead = |i: usize| i % 7 != 3;
            let inert = |i: usize| i % 3 == 0 || x[i].y < 0.2;
            let mut cells = CellList::new(&domain, r).unwrap();
            let (mut every, mut active) = (PairList::default(), PairList::default());
            cells.pair_list_leading(&x, &mut every, lead, |_| false).unwrap();
            cells.pair_list_leading(&x, &mut active, lead, inert).unwrap();
            let kept = |p: &Pair| !(inert(p.i as usize) && inert(p.j as usize));
            let bits = |p: Pair| (p.i, p.j, p.dx.map(f64::to_bits));
            for (which, a, b) in [
                ("all", every.all(), active.all()),
                ("leading", every.leading(), active.leading()),
            ] {
                let want: Vec<_> = a.iter().filter(kept).map(bits).collect();
                let got: Vec<_> = b.iter().map(bits).collect();
                assert!(want.len() < a.len(), "{dim:?} {which}: no pair left out");
                assert_eq!(got, want, "{dim:?}: the {which} pairs");
            }
            assert_eq!(active.strip_count(), every.strip_count());
        }
    }

    /// The leading part of each strip is the pairs of two leading particles,
    /// in the order `pair_list` gives them; the whole list holds the same
    /// pairs as `pair_list`'s, strip by strip; `demote` moves pairs out of
    /// the leading part and nothing else.
    #[test]
    fn the_leading_part_is_the_pairs_of_leading_particles_in_list_order() {
        for (dim, periodic, n, r) in [
            (Dim::Two, [true, true, false], 20_000, 0.031),
            (Dim::Two, [false, false, false], 3_000, 0.2),
            (Dim::Two, [false, false, false], 500, 0.7), // one strip: the serial path
            (Dim::Three, [false, false, false], 20_000, 0.08),
        ] {
            let (domain, x) = random_set(dim, periodic, n, 5);
            let lead = |i: usize| i % 7 != 3 && x[i].x > 0.1;
            let mut cells = CellList::new(&domain, r).unwrap();
            let (mut plain, mut split) = (PairList::default(), PairList::default());
            cells.pair_list(&x, &mut plain).unwrap();
            cells.pair_list_leading(&x, &mut split, lead, |_| false).unwrap();
            let both = |p: &Pair| lead(p.i as usize) && lead(p.j as usize);
            let want: Vec<Pair> = plain.all().iter().filter(both).collect();
            let got: Vec<Pair> = split.leading().iter().collect();
            assert_eq!(got, want, "{dim:?}: the leading pairs");
            assert_eq!(split.strip_count(), plain.strip_count());
            let key = |p: &Pair| (p.i, p.j);
            for (a, b) in plain.strip_ranges().zip(split.strip_ranges()) {
                let mut a: Vec<_> = plain.pairs_in(a).iter().map(key).collect();
                let mut b: Vec<_> = split.pairs_in(b).iter().map(key).collect();
                a.sort_unstable();
                b.sort_unstable();
                assert_eq!(a, b, "{dim:?}: a strip's pairs");
            }
            let total = split.len();
            let drop = |i: u32, _: u32| i % 5 == 0;
            split.demote(drop);
            let want: Vec<Pair> = want.into_iter().filter(|p| !drop(p.i, p.j)).collect();
            let got: Vec<Pair> = split.leading().iter().collect();
            assert_eq!(got, want, "{dim:?}: the leading pairs after demote");
            assert_eq!(split.len(), total);
            assert_eq!(split.all().len(), total);
            // One loop over every pair, told which lead, sums the leading
            // pairs with the bits of a loop over the leading part, and every
            // pair with those of a loop over all. (Terms of very different
            // sizes: any change of order changes the sums.)
            let term = |p: &Pair| p.r() * 10f64.powi((p.i % 29) as i32 - 14);
            let sum = |view: PairView<'_>| {
                let mut out = vec![0.0; x.len()];
                view.for_each_pair(
                    &mut out,
                    0.0,
                    |o, s| *o += s,
                    |p, a, b| {
                        *a += term(p);
                        *b -= term(p);
                    },
                );
                out
            };
            let (leading, all) = (sum(split.leading()), sum(split.all()));
            let mut marked = vec![(0.0, 0.0); x.len()];
            let combine = |o: &mut (f64, f64), s: (f64, f64)| {
                o.0 += s.0;
                o.1 += s.1;
            };
            split.all().combined_loop(
                &mut marked,
                ((0.0, 0.0), combine),
                |_, _| {},
                |p, _, leads, a, b| {
                    if leads {
                        a.0 += term(p);
                        b.0 -= term(p);
                    }
                    a.1 += term(p);
                    b.1 -= term(p);
                },
            );
            let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
            assert!(
                marked
                    .iter()
                    .zip(leading.iter().zip(&all))
                    .all(|(m, (l, a))| same(m.0, *l) && same(m.1, *a)),
                "{dim:?}: the marked loop's sums"
            );
            assert!(
                leading.iter().zip(&all).any(|(l, a)| !same(*l, *a)),
                "{dim:?}: no pair outside the leading part"
            );
        }
    }

    #[test]
    fn a_scatter_has_the_same_bits_on_one_two_and_three_threads() {
        let (domain, x) = random_set(Dim::Two, [true, true, false], 30_000, 9);
        let mut cells = CellList::new(&domain, 0.021).unwrap();
        let mut list = PairList::default();
        cells.pair_list(&x, &mut list).unwrap();
        // Terms of very different sizes: any change of order changes the sums.
        let term = |p: &Pair| p.r() * 10f64.powi((p.i % 29) as i32 - 14);
        let sums: Vec<Vec<f64>> = [1, 2, 3]
            .iter()
            .map(|&threads| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut out = vec![0.0; x.len()];
                pool.install(|| {
                    list.all().for_each_pair(
                        &mut out,
                        0.0,
                        |o, s| *o += s,
                        |p, a, b| {
                            *a += term(p);
                            *b -= 0.5 * term(p);
                        },
                    )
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
        for p in &list.all().iter().collect::<Vec<_>>() {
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
