//! Memory that the stages of a step borrow one after another.
//!
//! A stage's per-particle scratch (`∇·u*`, the PPE's row sums, `∇P` and
//! the moment matrices, shifting's `∇C`, `δr` and `(δr·∇)u`, the explicit
//! viscous Laplacian) is dead outside the stage. Kept as arrays of their
//! own, each stage's scratch stayed resident for the whole run, all of them
//! at once: 24 to 96 bytes a particle each in 2D (issue 10). Lent from one
//! [`Workspace`], they share the memory of the largest.

use crate::pair_list::MIN_PARTICLES_PER_TASK;
use rayon::prelude::*;
use std::mem::{align_of, size_of, MaybeUninit};

/// Words lent as typed slices, to one borrower at a time (`&mut`). The
/// words are `MaybeUninit`: a lent type's padding leaves bytes that were
/// never written, which no `u64` may hold.
#[derive(Default)]
pub struct Workspace {
    words: Vec<MaybeUninit<u64>>,
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Workspace({} bytes)", self.bytes())
    }
}

impl Workspace {
    /// `K` slices of `lens[k]` values of `T`, each value set to `init`.
    pub fn lend<T: Copy + Send + Sync, const K: usize>(&mut self, lens: [usize; K], init: T) -> [&mut [T]; K] {
        let n = total(&lens);
        let words = self.grown(&[words_for::<T>(n)]);
        split(carve(words, n, init).0, lens)
    }

    /// `na` values of `A` set to `a`, then `K` slices of `lens[k]` values
    /// of `B` set to `b`, side by side in the same words.
    pub fn lend_two<A: Copy + Send + Sync, B: Copy + Send + Sync, const K: usize>(
        &mut self,
        (na, a): (usize, A),
        (lens, b): ([usize; K], B),
    ) -> (&mut [A], [&mut [B]; K]) {
        let (_, _, a, b) = self.lend_four((0, ()), (0, ()), (na, a), (lens, b));
        (a, b)
    }

    /// As [`Workspace::lend_two`], with `nb` values of a third type between.
    pub fn lend_three<A: Copy + Send + Sync, B: Copy + Send + Sync, C: Copy + Send + Sync, const K: usize>(
        &mut self,
        (na, a): (usize, A),
        (nb, b): (usize, B),
        (lens, c): ([usize; K], C),
    ) -> (&mut [A], &mut [B], [&mut [C]; K]) {
        let (_, a, b, c) = self.lend_four((0, ()), (na, a), (nb, b), (lens, c));
        (a, b, c)
    }

    /// `nd` values of `D`, `na` of `A` and `nb` of `B`, each set to its
    /// initial value, then `K` slices of `lens[k]` values of `C` set to `c`,
    /// side by side in the same words (the other lends are this one's, with
    /// empty first parts).
    pub fn lend_four<
        D: Copy + Send + Sync,
        A: Copy + Send + Sync,
        B: Copy + Send + Sync,
        C: Copy + Send + Sync,
        const K: usize,
    >(
        &mut self,
        (nd, d): (usize, D),
        (na, a): (usize, A),
        (nb, b): (usize, B),
        (lens, c): ([usize; K], C),
    ) -> FourLent<'_, D, A, B, C, K> {
        let nc = total(&lens);
        let parts = [
            words_for::<D>(nd),
            words_for::<A>(na),
            words_for::<B>(nb),
            words_for::<C>(nc),
        ];
        let words = self.grown(&parts);
        let (zeroth, rest) = carve(words, nd, d);
        let (first, rest) = carve(rest, na, a);
        let (second, rest) = carve(rest, nb, b);
        (zeroth, first, second, split(carve(rest, nc, c).0, lens))
    }

    /// Frees the words (the next `lend` allocates again): for a stretch of
    /// the step with no stage scratch and much else alive, the PPE's solve.
    pub fn release(&mut self) {
        self.words = Vec::new();
    }

    /// Its words, as an empty `Vec<f64>` of their capacity, for an owner
    /// that keeps such an array idle between uses; it holds none after.
    pub fn surrender(&mut self) -> Vec<f64> {
        let mut words = std::mem::ManuallyDrop::new(std::mem::take(&mut self.words));
        // SAFETY: `MaybeUninit<u64>` and `f64` have the same size and
        // alignment, so the allocation is an `f64` array's of the same
        // capacity; the length is 0, so no value is read.
        unsafe { Vec::from_raw_parts(words.as_mut_ptr().cast::<f64>(), 0, words.capacity()) }
    }

    /// Takes `idle`'s memory (its capacity, not its values) as its words
    /// instead of mapping words of its own, freeing those it held: memory
    /// another owner keeps idle for a while, given back by
    /// [`Workspace::surrender`].
    pub fn adopt(&mut self, idle: Vec<f64>) {
        let mut idle = std::mem::ManuallyDrop::new(idle);
        // SAFETY: as in `surrender`, the other way.
        self.words = unsafe { Vec::from_raw_parts(idle.as_mut_ptr().cast::<MaybeUninit<u64>>(), 0, idle.capacity()) };
    }

    /// The bytes it holds (its high-water mark since the last release).
    pub fn bytes(&self) -> usize {
        self.words.len() * 8
    }

    /// The words, at least the sum of `parts`. Grown exactly: doubling
    /// would keep up to twice the largest stage's need for the rest of the
    /// run. New words are not written here: the slices' values are, on
    /// every core (`init_all`), and that touches the fresh pages there.
    fn grown(&mut self, parts: &[usize]) -> &mut [MaybeUninit<u64>] {
        let words = total(parts);
        if self.words.len() < words {
            self.words.reserve_exact(words - self.words.len());
            // SAFETY: within capacity (reserved above), and a `MaybeUninit`
            // needs no initialisation.
            unsafe { self.words.set_len(words) };
        }
        &mut self.words[..]
    }
}

/// What [`Workspace::lend_four`] lends: a slice of each of three types,
/// then `K` slices of a fourth.
pub type FourLent<'a, D, A, B, C, const K: usize> = (&'a mut [D], &'a mut [A], &'a mut [B], [&'a mut [C]; K]);

/// The values of all the slices.
fn total(lens: &[usize]) -> usize {
    lens.iter()
        .try_fold(0usize, |a, &b| a.checked_add(b))
        .expect("a workspace larger than the address space")
}

/// Words that hold `n` values of `T` (each slice starts on a word).
fn words_for<T>(n: usize) -> usize {
    n.checked_mul(size_of::<T>())
        .expect("a workspace larger than the address space")
        .div_ceil(8)
}

/// The first `n` values of `T` in `words`, each set to `init`, and the words after them.
fn carve<T: Copy + Send + Sync>(
    words: &mut [MaybeUninit<u64>],
    n: usize,
    init: T,
) -> (&mut [T], &mut [MaybeUninit<u64>]) {
    let (mine, rest) = words.split_at_mut(words_for::<T>(n));
    (init_all(as_uninit::<T>(mine, n), init), rest)
}

/// `all` cut into slices of `lens[k]` values.
fn split<T, const K: usize>(all: &mut [T], lens: [usize; K]) -> [&mut [T]; K] {
    let mut rest = all;
    lens.map(|n| {
        let (a, b) = std::mem::take(&mut rest).split_at_mut(n);
        rest = b;
        a
    })
}

/// The first `n` values of `T` that fit in `words`, as uninitialised.
fn as_uninit<T>(words: &mut [MaybeUninit<u64>], n: usize) -> &mut [MaybeUninit<T>] {
    assert!(align_of::<T>() <= align_of::<u64>() && words_for::<T>(n) <= words.len());
    // SAFETY: the words hold n values of T (asserted), aligned for T (a u64's
    // alignment suffices, asserted), borrowed exclusively for the result's
    // lifetime; as MaybeUninit nothing is assumed of their bytes.
    unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<MaybeUninit<T>>(), n) }
}

/// Every value set to `init`, on every core; then the slice as `T`s.
fn init_all<T: Copy + Send + Sync>(s: &mut [MaybeUninit<T>], init: T) -> &mut [T] {
    s.par_iter_mut().with_min_len(MIN_PARTICLES_PER_TASK).for_each(|v| {
        v.write(init);
    });
    // SAFETY: every value was written just above; T is Copy (nothing to drop).
    unsafe { &mut *(s as *mut [MaybeUninit<T>] as *mut [T]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slices lent one after another share the words, start from their
    /// initial values whatever the last borrower left, and do not overlap.
    #[test]
    fn lent_slices_share_the_words_and_start_afresh() {
        let mut w = Workspace::default();
        {
            let [a, b] = w.lend([3, 5], 7.5f64);
            assert_eq!((a.len(), b.len()), (3, 5));
            a.fill(-1.0);
            assert!(b.iter().all(|&x| x == 7.5));
            b[4] = 9.0;
        }
        assert_eq!(w.bytes(), 64);
        {
            // A type with a bool: its bytes must be valid, whatever was there.
            let (a, [b, c]) = w.lend_two((3, (1.0f64, true)), ([2, 2], 0u32));
            assert!(a.iter().all(|&x| x == (1.0, true)));
            assert!(b.iter().chain(c.iter()).all(|&x| x == 0));
            c[1] = 4;
            assert_eq!((b[1], c[1]), (0, 4));
        }
        // 3 × 16 bytes, then 4 × 4: 8 words.
        assert_eq!(w.bytes(), 64);
        let [a] = w.lend([8], 0.0f64);
        assert!(a.iter().all(|&x| x == 0.0));
        // Three types: 1 × 24 bytes, 2 × 1 byte (a word), 3 × 8: 7 of its 8 words.
        let (a, b, [c]) = w.lend_three((1, [2.0f64; 3]), (2, true), ([3], -1i64));
        assert_eq!(
            (a, &*b, &*c),
            (&mut [[2.0; 3]][..], &[true, true][..], &[-1, -1, -1][..])
        );
        assert_eq!(w.bytes(), 64);
        // Four: 1 × 2 bytes (a word), 2 × 16 (4 words), 0 × 8, [1, 2] × 1 (a word): 6 words.
        let (a, b, c, [d, e]) = w.lend_four((1, [7u8; 2]), (2, (0.5f64, 1u64)), (0, 0.0f64), ([1, 2], false));
        assert_eq!(
            (&*a, &*b, c.len(), &*d, &*e),
            (
                &[[7, 7]][..],
                &[(0.5, 1), (0.5, 1)][..],
                0,
                &[false][..],
                &[false, false][..]
            )
        );
        assert_eq!(w.bytes(), 64);
        w.release();
        assert_eq!(w.bytes(), 0);
        assert_eq!(format!("{w:?}"), "Workspace(0 bytes)");
    }

    /// Adopted memory serves the slices in place while it is large enough
    /// (no words of its own), and goes back whole: the same allocation, its
    /// capacity, no values.
    #[test]
    fn adopted_memory_is_lent_in_place_and_given_back_whole() {
        let mut w = Workspace::default();
        let idle: Vec<f64> = Vec::with_capacity(100);
        let at = idle.as_ptr() as usize;
        w.adopt(idle);
        {
            let [a] = w.lend([30], [1.0f64; 3]);
            assert_eq!(a.as_ptr() as usize, at, "the adopted words were not used in place");
            assert!(a.iter().all(|&x| x == [1.0; 3]));
        }
        assert_eq!(w.bytes(), 720);
        let back = w.surrender();
        assert_eq!((back.as_ptr() as usize, back.len(), back.capacity()), (at, 0, 100));
        assert_eq!(w.bytes(), 0);
        // Grown past what it adopted, it gives back its larger words.
        w.adopt(back);
        let _ = w.lend([200], 0u64);
        assert!(w.surrender().capacity() >= 200);
    }

    /// A size past the address space is refused before anything is lent.
    #[test]
    #[should_panic(expected = "larger than the address space")]
    fn an_impossible_size_panics() {
        let mut w = Workspace::default();
        let _ = w.lend([usize::MAX / 8 + 2], 0u64);
    }
}
