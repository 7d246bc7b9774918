//! The pressure Poisson equation as a PETSc AIJ matrix (paper eqs. 8, 12,
//! 16, 31), solved by KSP (default CG + BoomerAMG).
//!
//! Unknowns are the fluid and wall particles that are not free-surface
//! (those have `P = 0`, a Dirichlet condition). With the Laplacian written
//! as pair coefficients `⟨∇²P⟩_i = Σ_j L_ij (P_j − P_i)`, the matrix is
//! `A = −∇²_h + c I` (an M-matrix, symmetric when `L_ij = L_ji`), with `c`
//! the optional compressibility term, and `b = −source`.
//!
//! Across steps the KSP is kept, the initial guess is the last pressure, and
//! the AMG hierarchy is reused while the size is unchanged and the iteration
//! count stays near the one just after the last setup.

use super::mirror::{Images, MirrorEntry};
use crate::geometry::Vec3;
use crate::neighbours::Pair;
use crate::operators::{add_divergence_terms, Factors, PairCoefficients};
use crate::pair_list::{as_atomic_f64, as_atomic_i32, PairView, Radial, MIN_PARTICLES_PER_TASK};
use crate::parallel::Halo;
use crate::petsc::{
    ArrayBin, Ksp, KspConfig, Matrix, NullSpace, RowsWithRoom, Session, SolveStats, StarForest, Vector,
};
use crate::workspace::Workspace;
use anyhow::{Context, Result};
use rayon::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};

/// In a row's recorded order: a slot that holds no entry.
const NO_ENTRY: u8 = u8::MAX;

/// A particle's row while the matrix is built: its entries counted, then
/// its next slot; `Σ L_ij` plus the compressibility term, `Σ L_ij φ_j` over
/// known neighbours, and whether it has one. 32 bytes, as before the
/// divergence joined: the count and the slot share a word.
#[derive(Clone, Copy, Debug, Default)]
struct RowSums {
    /// Entries counted; from the layout on, the next slot.
    slot: i32,
    diag: f64,
    known: f64,
    /// `⟨∇·u⟩_i`'s pair sums, where the source is made from it (`PpeSource::Divergence`).
    div: f64,
    touches: bool,
    /// A pair joins this unknown to a known value (whatever its `L_ij`).
    mixed: bool,
}

// The row sums are lent for every particle and its spills: a word more
// would be 16 bytes a particle at the step's peak.
const _: () = assert!(std::mem::size_of::<RowSums>() == 32);

/// When to rebuild the preconditioner.
#[derive(Clone, Copy, Debug)]
pub struct ReusePolicy {
    /// Rebuild at least every this many solves (1 = every solve).
    pub max_age: usize,
    /// Rebuild when iterations exceed `growth ×` those right after the last setup (+2).
    pub growth: f64,
    /// Once the hierarchy was rebuilt for `aggressive.0` of the last
    /// `aggressive.1` solves (≤ 32), build it with aggressive coarsening.
    pub aggressive: (u32, u32),
}

impl Default for ReusePolicy {
    fn default() -> Self {
        ReusePolicy {
            max_age: 100,
            growth: 1.5,
            aggressive: (6, 8),
        }
    }
}

/// What the reuse policy has seen of the last solves, and what it chose:
/// carried across a restart (`Checkpoint`), so that the restarted run builds
/// its hierarchies as the unbroken one does.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PcHistory {
    /// The last solves, one bit each (the latest lowest): hierarchy rebuilt.
    pub rebuilt_bits: u32,
    /// Solves so far (saturating): one a step.
    pub solves: u32,
    /// Hierarchies are built with aggressive coarsening after this many
    /// solves (0: not), i.e. from step `aggressive_after + 1` on.
    pub aggressive_after: u32,
}

impl PcHistory {
    /// Records a solve (whether it rebuilt the hierarchy); true when, by
    /// `policy` (`ReusePolicy::aggressive`), hierarchies should coarsen
    /// aggressively from now on and do not yet.
    fn record(&mut self, rebuilt: bool, (k, of): (u32, u32)) -> bool {
        self.rebuilt_bits = (self.rebuilt_bits << 1) | u32::from(rebuilt);
        self.solves = self.solves.saturating_add(1);
        let window = if of >= 32 { u32::MAX } else { (1u32 << of) - 1 };
        self.aggressive_after == 0 && self.solves >= of && (self.rebuilt_bits & window).count_ones() >= k
    }
}

/// What one PPE solve did.
#[derive(Clone, Debug)]
pub struct PpeReport {
    pub unknowns: usize,
    /// Unknowns of groups no known value reached, pinned to `P = 0`.
    pub floating: usize,
    pub stats: SolveStats,
    /// Whether the AMG hierarchy was rebuilt for this solve.
    pub pc_rebuilt: bool,
    /// Seconds spent building the CSR arrays and the PETSc matrix.
    pub assembly_seconds: f64,
    /// Rows whose entries came in the order of the last matrix's row of the
    /// same number: merged through its recorded order, without a sort.
    pub rows_in_recorded_order: usize,
}

/// One pressure Poisson system: `⟨∇²φ⟩_i = s_i` for the unknown particles,
/// `φ_j` given for the others.
pub struct PpeSystem<'a> {
    /// The pairs of the Laplacian.
    pub pairs: PairView<'a>,
    /// Images in mirror walls: `i` sees the image of `a`, whose `φ` is `φ_a`.
    pub mirror: Images<'a>,
    /// `unknown[i]`: `i` has a row (else `φ_i = known[i]`, a Dirichlet value).
    pub unknown: &'a [bool],
    /// `φ` of the particles without a row.
    pub known: &'a [f64],
    /// `s_i`, or how it is made.
    pub source: PpeSource<'a>,
    /// The compressibility term `c ≥ 0` of `A = −∇²_h + c I`.
    pub diag: f64,
    /// The particles' ids (the preconditioner is kept while the rows are the same particles).
    pub ids: &'a [u32],
    /// Particles divided among ranks: the first `halo.owned` are this rank's,
    /// the rest its halo. Without one, every rank holds every particle.
    pub halo: Option<&'a Halo<'a>>,
    /// Where the rows' sums are kept while the matrix is built.
    pub work: &'a mut Workspace,
}

/// The right-hand side `s_i` of a [`PpeSystem`].
pub enum PpeSource<'a> {
    /// Given.
    Given(&'a [f64]),
    /// Made from `⟨∇·u⟩_i = Σ_j G_ij (u_j − u_i)·(x_j − x_i)` over the
    /// system's pairs and images: its pair terms are summed in the pass that
    /// fills the matrix (one pass over the pairs where there were two), with
    /// the bits of `operators::divergence` and `Images::add_divergence`, into
    /// `out` (a value per particle); then `finish(out)` turns it into `s_i`
    /// in place before the right-hand side is read.
    Divergence {
        u: &'a [Vec3],
        out: &'a mut [f64],
        finish: &'a mut (dyn FnMut(&mut [f64]) + 'a),
    },
}

pub struct PressureSolver<'s> {
    session: &'s Session,
    ksp: Ksp<'s>,
    symmetric: bool,
    three_d: bool,
    rtol: f64,
    policy: ReusePolicy,
    /// Particle → its global row (−1: `P = 0` or not in the PPE).
    row_of: Vec<i32>,
    /// This rank's rows → particle.
    particle_of: Vec<u32>,
    /// The rows' entries before they are merged, then closed up and moved
    /// into the step's matrix (empty between solves); taken from `bin`,
    /// where the matrix before last left its arrays.
    entry_cols: Vec<i32>,
    entry_vals: Vec<f64>,
    bin: ArrayBin,
    /// Per owned row: it has a known neighbour.
    touches_known: Vec<bool>,
    /// The last matrix's rows as sorted (issue 10): for each slot of a row,
    /// its place among the row's merged entries (`NO_ENTRY`: none), and
    /// where each row's slots begin. A row of the next matrix whose slots
    /// this order merges into strictly increasing columns is merged by it
    /// instead of sorted (the same entries, summed in the same order).
    order: Vec<u8>,
    order_ptr: Vec<i32>,
    /// Each particle's row in the record (−1: none): a row's record is its
    /// particle's, which keeps its place when a free-surface particle coming
    /// or going renumbers the rows after it (renumbering keeps the columns'
    /// order: rows are numbered in particle order).
    order_row_of: Vec<i32>,
    /// Record and use the rows' order (else every row is sorted afresh).
    pub reuse_row_order: bool,
    age: usize,
    its_after_setup: usize,
    history: PcHistory,
    /// The ids of this rank's rows, and the global row count, of the matrix
    /// the hierarchy was last used with.
    last_unknowns: (Vec<u32>, usize),
    /// Rebuild the hierarchy at the next solve whatever the policy says.
    rebuild_next: bool,
    /// Where to write the system of a failed solve (issue 5).
    pub dump_dir: Option<PathBuf>,
}

impl<'s> PressureSolver<'s> {
    pub fn new(session: &'s Session, symmetric: bool, three_d: bool, rtol: f64, policy: ReusePolicy) -> Result<Self> {
        let mut config = KspConfig::pressure(symmetric, three_d);
        config.rtol = rtol;
        let mut ksp = Ksp::new(session, config)?;
        ksp.set_initial_guess_nonzero(true)?;
        Ok(PressureSolver {
            session,
            ksp,
            symmetric,
            three_d,
            rtol,
            policy,
            row_of: Vec::new(),
            particle_of: Vec::new(),
            entry_cols: Vec::new(),
            entry_vals: Vec::new(),
            bin: ArrayBin::default(),
            touches_known: Vec::new(),
            order: Vec::new(),
            order_ptr: Vec::new(),
            order_row_of: Vec::new(),
            reuse_row_order: true,
            age: 0,
            its_after_setup: 0,
            history: PcHistory::default(),
            last_unknowns: (Vec::new(), 0),
            rebuild_next: false,
            dump_dir: None,
        })
    }

    /// Solves `system` for `p`, which holds the initial guess on entry and on
    /// return the solution at the unknowns and the known values elsewhere.
    /// A problem without Dirichlet rows and `c = 0` is singular: the constant
    /// null space is attached and the right-hand side made consistent.
    pub fn solve<C: PairCoefficients + ?Sized>(
        &mut self,
        system: PpeSystem<'_>,
        ops: &C,
        p: &mut [f64],
    ) -> Result<PpeReport> {
        let PpeSystem {
            pairs,
            mirror,
            unknown,
            known,
            source,
            diag,
            ids,
            halo,
            work,
        } = system;
        let t0 = std::time::Instant::now();
        // The pair loops' spills are idle until the correction (the PPE's
        // loops spill into its own sums): freed for the assembly and the
        // solve, the step's peak (24 bytes a particle in 2D; mapped again after).
        pairs.release_scratch();
        // The stages' scratch lived in the last matrix's values array since
        // the last solve (`lend_idle_values`): back to the bin for this
        // matrix's slots; the row sums below get words of their own.
        self.bin.return_values(work.surrender());
        let n = unknown.len();
        let (rank, size) = (self.session.rank(), self.session.size());
        self.row_of.clear();
        self.particle_of.clear();
        let (m, first, local) = match halo {
            None => {
                // Every rank holds every particle: the unknowns in particle
                // order, in equal blocks of rows.
                let mut m = 0usize;
                for &u in unknown {
                    self.row_of.push(if u { m as i32 } else { -1 });
                    m += usize::from(u);
                }
                let local = m / size + usize::from(rank < m % size);
                let first = rank * (m / size) + rank.min(m % size);
                self.particle_of.extend(
                    (0..n as u32)
                        .filter(|&i| (first as i32..(first + local) as i32).contains(&self.row_of[i as usize])),
                );
                (m, first, local)
            }
            Some(h) => {
                // Rows of the owned unknowns, rank after rank; the halo's
                // rows from their owners.
                self.particle_of
                    .extend((0..h.owned as u32).filter(|&i| unknown[i as usize]));
                let (m, first) = h.number_rows(self.session, &self.particle_of, &mut self.row_of)?;
                (m, first, self.particle_of.len())
            }
        };
        if m == 0 {
            // `m` counts every rank's rows: every rank stops here together.
            return Err(crate::parallel::Collective::error(
                "the pressure Poisson equation has no unknowns (every particle is free-surface)",
            ));
        }
        let owned = first as i32..(first + local) as i32;

        // Rows of the owned unknowns as CSR: count, offset, fill (pairs strip
        // by strip in parallel, images by row), then each row sorted by
        // column with repeats summed, rows in parallel. A particle's sums come
        // in three parts, from its own strip, the strip before and strip 0
        // (`PairList`); each part fills its own stretch of the row.
        let row_of = &self.row_of;
        let own = |r: i32| owned.contains(&r);
        let parts = if pairs.strip_count() > 1 { n } else { 0 };
        let wraps = if parts > 0 { pairs.wrap_len() } else { 0 };
        let [mine, next, wrap] = work.lend([n, parts, wraps], RowSums::default());
        // Entries per row, and whether any pair joins an unknown and a known value.
        pairs.for_each_key_split(mine, [next, wrap], |i, j, si: &mut RowSums, sj| {
            let (ri, rj) = (row_of[i as usize], row_of[j as usize]);
            if ri >= 0 && rj >= 0 {
                si.slot += 1;
                sj.slot += 1;
            } else if ri >= 0 {
                si.mixed = true;
            } else if rj >= 0 {
                sj.mixed = true;
            }
        });
        let dirichlet_pair = [&*mine, &*next, &*wrap]
            .iter()
            .any(|part| part.par_iter().with_min_len(MIN_PARTICLES_PER_TASK).any(|s| s.mixed));
        let mut dirichlet_neighbour = dirichlet_pair && halo.is_none();
        if halo.is_some() {
            // Pairs of the owned rows only (the halo's own rows are another rank's).
            dirichlet_neighbour = (0..n).any(|i| {
                let s = mine[i].mixed || pairs.spilled(i, next, wrap).any(|s| s.mixed);
                s && own(row_of[i])
            });
        }
        // An image entry (i sees the image of a) is one-sided: row i only.
        let own_row = |e: &MirrorEntry| e.i != e.a && row_of[e.i as usize] >= 0 && own(row_of[e.i as usize]);
        dirichlet_neighbour |= mirror
            .entries
            .par_iter()
            .with_min_len(MIN_PARTICLES_PER_TASK)
            .any(|e| own_row(e) && row_of[e.a as usize] < 0);
        mirror.by_row(mine, |e, s| {
            if own_row(e) && row_of[e.a as usize] >= 0 {
                s.slot += 1;
            }
        });
        // Each owned row: the diagonal in its first slot, then the stretches of
        // its three parts (unused slots, of pairs beyond the Laplacian's radius,
        // keep column −1).
        let mut row_ptr = Vec::with_capacity(local + 1);
        let mut acc = 0i32;
        for k in 0..local {
            let i = self.particle_of[k] as usize;
            row_ptr.push(acc);
            acc += 1;
            mine[i].diag = diag;
            let last = pairs.wrap_index(i).map(|w| &mut wrap[w]);
            for s in [Some(&mut mine[i]), next.get_mut(i), last].into_iter().flatten() {
                let count = s.slot;
                s.slot = acc;
                acc += count;
            }
        }
        row_ptr.push(acc);
        // The arrays of the matrix before last (mapped already), grown if need
        // be to the slots and 1/32 more: the matrix keeps them, so doubling
        // would cost up to 12 bytes a slot.
        (self.entry_cols, self.entry_vals) = self.bin.take();
        let slots = acc as usize;
        if self.entry_cols.capacity() < slots {
            self.entry_cols.reserve_exact(slots + slots / 32);
            self.entry_vals.reserve_exact(slots + slots / 32);
        }
        // Every slot unused (column −1) to start with, written on every core:
        // 12 bytes a slot, the largest fill of the step. (An unused slot's
        // value is never read; it is set only because a Vec's must be.)
        self.entry_cols.par_extend(rayon::iter::repeat_n(-1, slots));
        self.entry_vals.par_extend(rayon::iter::repeat_n(0.0, slots));
        {
            let fill = PairFill {
                row_of,
                owned: owned.clone(),
                s: Factors::of(ops),
                known,
                cols: as_atomic_i32(&mut self.entry_cols),
                vals: as_atomic_f64(&mut self.entry_vals),
            };
            let (fill, s) = (&fill, &fill.s);
            match &source {
                PpeSource::Given(_) => {
                    pairs.for_each_weighted_pair_split((ops, Radial::Lap), mine, [next, wrap], |p, l, si, sj| {
                        fill.pair(p, l, si, sj)
                    });
                }
                PpeSource::Divergence { u, .. } => {
                    // Each sum skips the pairs whose own coefficient is zero, as its own loop does.
                    pairs.for_each_lap_grad_pair_split(ops, mine, [next, wrap], |p, (l, g), si, sj| {
                        if g != 0.0 {
                            add_divergence_terms(p, g, u, s, &mut si.div, &mut sj.div);
                        }
                        if l != 0.0 {
                            fill.pair(p, l, si, sj);
                        }
                    });
                }
            }
            mirror.by_row_seen(mine, |e, seen, s| {
                let l = ops.lap_radial(seen.r);
                if !own_row(e) || l == 0.0 {
                    return;
                }
                let a = e.a as usize;
                fill.term(s, (row_of[a], a), l * ops.factor(a));
            });
        }
        // Each row's parts combined (own, the strip before, strip 0, in that
        // order): its diagonal, right-hand side, guess and known flag; then the
        // row sorted by column, repeats summed in the order they came.
        let particle_of = &self.particle_of[..];
        let (mine, next, wrap) = (&*mine, &*next, &*wrap);
        let whole = |i: usize| {
            let mut s = mine[i];
            for o in pairs.spilled(i, next, wrap) {
                s.diag += o.diag;
                s.known += o.known;
                s.div += o.div;
                s.touches |= o.touches;
            }
            s
        };
        let source: &[f64] = match source {
            PpeSource::Given(s) => s,
            PpeSource::Divergence { u, out, finish } => {
                // Each particle's parts summed in the order of the divergence's own loop.
                out.par_iter_mut()
                    .enumerate()
                    .with_min_len(MIN_PARTICLES_PER_TASK)
                    .for_each(|(i, o)| *o = whole(i).div);
                mirror.add_divergence(u, ops, out);
                finish(out);
                out
            }
        };
        // The right-hand side straight into PETSc's vector, the diagonal
        // into its slot (with its column, the row's own).
        let mut b = Vector::new(self.session, local)?;
        self.touches_known.clear();
        self.touches_known.resize(local, false);
        let start_guess: &[f64] = p;
        {
            let cols = as_atomic_i32(&mut self.entry_cols);
            let vals = as_atomic_f64(&mut self.entry_vals);
            let touches = &mut self.touches_known[..];
            let row_ptr = &row_ptr[..];
            b.write(|rhs| {
                rhs.par_iter_mut()
                    .zip(touches.par_iter_mut())
                    .enumerate()
                    .with_min_len(MIN_PARTICLES_PER_TASK)
                    .for_each(|(k, (b, t))| {
                        let i = particle_of[k] as usize;
                        let s = whole(i);
                        // A particle with no neighbour in the Laplacian's support: its known value.
                        let d;
                        (d, *b) = if s.diag <= 0.0 {
                            (1.0, known[i])
                        } else {
                            (s.diag, -source[i] + s.known)
                        };
                        let a = row_ptr[k] as usize;
                        cols[a].store((first + k) as i32, Ordering::Relaxed);
                        vals[a].store(d.to_bits(), Ordering::Relaxed);
                        *t = s.touches;
                    })
            })?;
        }
        // The row sums are dead, and the stages' scratch idle until the
        // correction: freed before the merge, the AMG setup and the solve.
        work.release();
        // The guess after them (not beside them: 8 bytes a row off the peak).
        let mut x = Vector::new(self.session, local)?;
        x.write(|guess| {
            guess
                .par_iter_mut()
                .enumerate()
                .with_min_len(MIN_PARTICLES_PER_TASK)
                .for_each(|(k, g)| *g = start_guess[particle_of[k] as usize])
        })?;
        // Row lengths after merging repeats, then the compact arrays. A row
        // whose slots hold what the last matrix's row of the same number held
        // (a step's neighbours are mostly the last step's, in the same order)
        // is merged by that row's recorded order; any other row is sorted.
        let mut lengths = vec![0i32; local];
        let reuse = self.reuse_row_order;
        // Mapped for this merge: between solves only the last record is kept.
        let mut order = Vec::new();
        order.par_extend(rayon::iter::repeat_n(NO_ENTRY, if reuse { acc as usize } else { 0 }));
        let (last_order, last_ptr, last_row_of) = (&self.order[..], &self.order_ptr[..], &self.order_row_of[..]);
        let recorded = |k: usize, slots: usize| -> Option<&[u8]> {
            let last = usize::try_from(*last_row_of.get(particle_of[k] as usize)?).ok()?;
            let (a, e) = (*last_ptr.get(last)? as usize, *last_ptr.get(last + 1)? as usize);
            (reuse && e - a == slots).then(|| &last_order[a..e])
        };
        let reused = {
            let (cols, vals, order) = (
                RowStretches::new(&mut self.entry_cols),
                RowStretches::new(&mut self.entry_vals),
                RowStretches::new(&mut order),
            );
            lengths
                .par_iter_mut()
                .enumerate()
                .with_min_len(MIN_PARTICLES_PER_TASK)
                .map_init(
                    || (Vec::<u64>::new(), Merged::default()),
                    |(keys, merged), (k, len)| {
                        let (a, e) = (row_ptr[k] as usize, row_ptr[k + 1] as usize);
                        // SAFETY: the rows' stretches `row_ptr[k]..row_ptr[k + 1]`
                        // are disjoint, and row k's is touched by this task only.
                        let (cols, vals) = unsafe { (cols.get(a..e), vals.get(a..e)) };
                        let record = recorded(k, e - a);
                        let by_record = record.is_some_and(|o| merge_in_order(o, cols, vals, merged));
                        // SAFETY: as above (the new record is empty without reuse).
                        let order = unsafe { order.get(if reuse { a..e } else { 0..0 }) };
                        if let (true, Some(o)) = (by_record, record) {
                            order.copy_from_slice(o);
                        } else {
                            keys.clear();
                            keys.extend(
                                (0..e - a)
                                    .filter(|&x| cols[x] >= 0)
                                    .map(|x| ((cols[x] as u64) << 32) | x as u64),
                            );
                            keys.sort_unstable();
                            merged.clear();
                            for key in keys.iter() {
                                let x = (key & 0xffff_ffff) as usize;
                                let (c, v) = ((key >> 32) as i32, vals[x]);
                                match merged.cols.last() {
                                    Some(&last) if last == c => {
                                        *merged.vals.last_mut().expect("one value a column") += v
                                    }
                                    _ => {
                                        merged.cols.push(c);
                                        merged.vals.push(v);
                                    }
                                }
                                // A row of 255 slots or more is not recorded (sorted next time).
                                if reuse && e - a < NO_ENTRY as usize {
                                    order[x] = (merged.cols.len() - 1) as u8;
                                }
                            }
                        }
                        let m = merged.cols.len();
                        cols[..m].copy_from_slice(&merged.cols);
                        vals[..m].copy_from_slice(&merged.vals);
                        *len = m as i32;
                        usize::from(by_record)
                    },
                )
                .sum::<usize>()
        };
        if reuse {
            self.order = order;
            self.order_ptr.clone_from(&row_ptr);
            self.order_row_of.clear();
            self.order_row_of.resize(n, -1);
            for (k, &i) in self.particle_of.iter().enumerate() {
                self.order_row_of[i as usize] = k as i32;
            }
        }
        // The rows as they are, each the first `lengths[k]` of its slots: the
        // matrix closes them up as it takes them (no second copy).
        let (cols, mut vals) = (
            std::mem::take(&mut self.entry_cols),
            std::mem::take(&mut self.entry_vals),
        );
        if size > 1 {
            // Every rank's rows: one known value anywhere makes the matrix regular.
            let mut any = [f64::from(u8::from(dirichlet_neighbour))];
            self.session.allreduce_max(&mut any)?;
            dirichlet_neighbour = any[0] > 0.0;
        }
        let floating = if dirichlet_neighbour && diag == 0.0 {
            // Groups of unknowns no known value reaches, on any rank: pinned.
            let pinned: Vec<f64> = self.particle_of.iter().map(|&i| known[i as usize]).collect();
            let rows = Rows {
                start: &row_ptr,
                len: Some(&lengths),
                cols: &cols,
            };
            let reached = if size == 1 {
                reached_rows(rows, 0, &self.touches_known)
            } else {
                reached_across(self.session, first, rows, &self.touches_known)?
            };
            let here = b.write(|rhs| pin_unreached((rows, &mut vals), first, &reached, &pinned, rhs))?;
            let mut all = [here as f64];
            if size > 1 {
                self.session.allreduce_sum(&mut all)?;
            }
            all[0] as usize
        } else {
            0
        };
        let singular = !dirichlet_neighbour && diag == 0.0;
        // The slots' capacity is kept: the arrays come back through the bin
        // for the slots of a later step (more than the merged entries).
        let rows = RowsWithRoom {
            start: row_ptr,
            len: lengths,
            cols,
            vals,
        };
        let mut a = Matrix::from_rows_recycled(self.session, rows, &self.bin)?;
        a.set_symmetric(self.symmetric)?;
        let ns = if singular {
            let ns = NullSpace::constant(self.session)?;
            a.set_null_space(&ns, true)?;
            ns.remove_from(&mut b)?;
            Some(ns)
        } else {
            None
        };
        let assembly_seconds = t0.elapsed().as_secs_f64();

        // Rows are the unknowns in particle order: a hierarchy built for another
        // set of unknowns (even of the same size) belongs to another matrix.
        let mut same_unknowns = self.last_unknowns.1 == m
            && self
                .last_unknowns
                .0
                .iter()
                .eq(self.particle_of.iter().map(|&i| &ids[i as usize]));
        if size > 1 {
            // The same on every rank, or the ranks would disagree on rebuilding.
            let mut differ = [f64::from(u8::from(!same_unknowns))];
            self.session.allreduce_max(&mut differ)?;
            same_unknowns = differ[0] == 0.0;
        }
        let mut rebuild = std::mem::take(&mut self.rebuild_next)
            || !same_unknowns
            || self.age >= self.policy.max_age
            || self
                .ksp
                .last_stats()
                .is_some_and(|s| s.iterations as f64 > self.policy.growth * self.its_after_setup as f64 + 2.0);
        if !same_unknowns {
            self.last_unknowns.0.clear();
            self.last_unknowns
                .0
                .extend(self.particle_of.iter().map(|&i| ids[i as usize]));
            self.last_unknowns.1 = m;
        }
        self.ksp.set_reuse_preconditioner(!rebuild)?;
        self.ksp.set_operators(&a)?;
        let mut result = self.ksp.solve(&b, &mut x);
        if result.is_err() {
            // A reused hierarchy that no longer fits, or a warm start far from the
            // answer: one more try, with a fresh hierarchy and from zero.
            rebuild = true;
            x.fill(0.0)?;
            self.ksp.set_reuse_preconditioner(false)?;
            self.ksp.set_operators(&a)?;
            result = self.ksp.solve(&b, &mut x);
        }
        // The matrix serves this solve only: released, it is freed with `a`
        // below and its arrays wait in the bin for the next step's slots, so
        // one matrix's arrays are alive at a time, not two (issue 10).
        self.ksp.release_operators()?;
        let stats = match result {
            Ok(s) => s,
            Err(e) => {
                let saved = self.dump(&a, &b, singular);
                return Err(anyhow::Error::new(e).context(saved));
            }
        };
        if rebuild {
            self.age = 0;
            self.its_after_setup = stats.iterations;
        }
        self.age += 1;
        // A hierarchy rebuilt nearly every solve costs more to build than to
        // use: built cheaper from the next one on (the same on every rank:
        // the decisions to rebuild are).
        if self.history.record(rebuild, self.policy.aggressive) && self.ksp.coarsen_aggressively()? {
            self.history.aggressive_after = self.history.solves;
        }
        if let Some(ns) = &ns {
            ns.remove_from(&mut x)?;
        }
        match halo {
            None => {
                let all = x.gather_all()?;
                for i in 0..n {
                    let r = self.row_of[i];
                    p[i] = if r >= 0 { all[r as usize] } else { known[i] };
                }
            }
            Some(h) => {
                let mine = x.to_local_vec()?;
                p.copy_from_slice(known);
                for (k, &i) in self.particle_of.iter().enumerate() {
                    p[i as usize] = mine[k];
                }
                h.update(p)?;
            }
        }
        Ok(PpeReport {
            unknowns: m,
            floating,
            stats,
            pc_rebuilt: rebuild,
            assembly_seconds,
            rows_in_recorded_order: reused,
        })
    }

    /// Reads the PETSc options as the first solve will ([`Ksp::check_options`]).
    pub fn check_options(&self) -> anyhow::Result<()> {
        Ok(self.ksp.check_options()?)
    }

    /// The last matrix's values array, idle from this solve to the next
    /// assembly (which takes it back from the `Workspace` it is lent to):
    /// the stages between use its memory instead of mapping their own.
    pub fn lend_idle_values(&self) -> Option<Vec<f64>> {
        self.bin.lend_values()
    }

    /// Frees what a solve keeps for the next: the last matrix's arrays and
    /// the rows' recorded merge order (420 bytes a row in 2D). A later solve
    /// allocates again and sorts every row, with the same result.
    pub fn release_buffers(&mut self) {
        self.bin = ArrayBin::default();
        self.order = Vec::new();
        self.order_ptr = Vec::new();
        self.order_row_of = Vec::new();
    }

    /// The reuse policy's history, for a checkpoint.
    pub fn history(&self) -> PcHistory {
        self.history
    }

    /// Continues from `history` (a restart): the same choices from here on.
    pub fn restore_history(&mut self, history: PcHistory) -> Result<()> {
        self.history = history;
        if history.aggressive_after > 0 {
            self.ksp.coarsen_aggressively()?;
        }
        Ok(())
    }

    /// Makes the next solve rebuild the AMG hierarchy. Called after every
    /// checkpoint, so that the run after a checkpoint and a run restarted
    /// from it (a fresh hierarchy) take the same iterates: the reuse policy's
    /// state (`age`, `its_after_setup`) is reset by the rebuild.
    pub fn force_rebuild(&mut self) {
        self.rebuild_next = true;
    }

    /// "cg + hypre" after options.
    pub fn describe(&self) -> String {
        self.ksp.describe().unwrap_or_default()
    }

    /// Writes the failed system for study apart from mpsph; says where, and
    /// the `mpsph resolve` command that re-solves it with this run's defaults
    /// and options.
    fn dump(&self, a: &Matrix<'s>, b: &crate::petsc::Vector<'s>, singular: bool) -> String {
        let Some(dir) = &self.dump_dir else {
            return "the pressure solve failed".into();
        };
        let (ma, vb) = (dir.join("ppe_failed_A.bin"), dir.join("ppe_failed_b.bin"));
        let r = std::fs::create_dir_all(dir)
            .context("create dump folder")
            .and_then(|_| a.save_binary(&ma).context("write A"))
            .and_then(|_| b.save_binary(self.session, &vb).context("write b"));
        match r {
            Ok(()) => {
                let mut cmd = vec![
                    "mpsph".to_string(),
                    "resolve".into(),
                    "--matrix".into(),
                    ma.display().to_string(),
                    "--rhs".into(),
                    vb.display().to_string(),
                    "--rtol".into(),
                    format!("{:e}", self.rtol),
                    "--dim".into(),
                    if self.three_d { "3" } else { "2" }.into(),
                ];
                if !self.symmetric {
                    cmd.push("--nonsymmetric".into());
                }
                if singular {
                    cmd.push("--null-space".into());
                }
                cmd.push("--".into());
                cmd.extend(self.session.command_line_options());
                let cmd: Vec<String> = cmd.iter().map(|w| shell_word(w)).collect();
                format!(
                    "the pressure solve failed; its system is in {} and {} (re-solve with: {})",
                    ma.display(),
                    vb.display(),
                    cmd.join(" ")
                )
            }
            Err(e) => format!("the pressure solve failed (and writing its system failed too: {e:#})"),
        }
    }
}

/// A pattern's rows: row `k`'s columns are `cols[start[k]..start[k] + len[k]]`,
/// or up to `start[k + 1]` without lengths (a CSR).
#[derive(Clone, Copy)]
struct Rows<'a> {
    start: &'a [i32],
    len: Option<&'a [i32]>,
    cols: &'a [i32],
}

impl Rows<'_> {
    fn count(&self) -> usize {
        self.start.len() - 1
    }

    /// Where row `k`'s entries are.
    fn at(&self, k: usize) -> std::ops::Range<usize> {
        let a = self.start[k] as usize;
        a..self.len.map_or(self.start[k + 1] as usize, |l| a + l[k] as usize)
    }

    fn row(&self, k: usize) -> &[i32] {
        &self.cols[self.at(k)]
    }
}

/// Rows of a connected group of unknowns that no known value reaches (a
/// drop the free-surface criterion left without a surface particle) make
/// the matrix singular: each such group is pinned to its rows' `pinned`
/// values (`P = 0`, a spray drop), its rows the identity. `touches[k]`: row
/// `k` has a known neighbour. Returns how many rows were pinned.
#[cfg(test)]
fn pin_floating_groups(
    (ptr, cols, vals): (&[i32], &[i32], &mut [f64]),
    touches: &[bool],
    pinned: &[f64],
    rhs: &mut [f64],
) -> usize {
    let rows = Rows {
        start: ptr,
        len: None,
        cols,
    };
    let reached = reached_rows(rows, 0, touches);
    pin_unreached((rows, vals), 0, &reached, pinned, rhs)
}

/// The rows of this rank (numbered from `first`) that a known value
/// reaches through the pattern, within this rank's rows: from the rows
/// that touch one (`touches`), each reached row's columns among this
/// rank's rows, and theirs (another rank's columns are left to
/// [`reached_across`]). What is reached is a set, the same whatever the
/// order of the search, on every core.
///
/// Two sweeps over the rows in their order, backward then forward, first
/// reach each row that has a reached column by then: rows read in the
/// order they are stored, where a search jumps from row to row (in the dam
/// break at 1.1·10⁵ they reach every row, in under a third of the search's
/// time). Then each row left with a reached column is claimed, and the
/// search goes on from those: a claimed row is held by an atomic flag, and
/// a search whose stack grows past [`SEARCH_SHARE`] hands rows to another
/// task. Nothing is missed: a row left out at the end with a reached
/// column `c` would have been claimed if the sweeps reached `c`, and
/// otherwise the search read `c`'s row, which holds it (the pattern is
/// symmetric).
fn reached_rows(rows: Rows<'_>, first: usize, touches: &[bool]) -> Vec<bool> {
    let mut reached = touches.to_vec();
    let flags = as_atomic_bool(&mut reached);
    let here = Here { first, flags };
    let joins = |k: usize| !here.seen_row(k) && rows.row(k).iter().any(|&c| here.seen(c));
    let sweep = |k: usize| {
        if joins(k) {
            flags[k].store(true, Ordering::Relaxed);
        }
    };
    let all = 0..rows.count();
    all.clone()
        .into_par_iter()
        .rev()
        .with_min_len(MIN_PARTICLES_PER_TASK)
        .for_each(sweep);
    all.clone()
        .into_par_iter()
        .with_min_len(MIN_PARTICLES_PER_TASK)
        .for_each(sweep);
    let claimed: Vec<usize> = all
        .into_par_iter()
        .with_min_len(MIN_PARTICLES_PER_TASK)
        .filter(|&k| joins(k))
        .collect();
    for &k in &claimed {
        flags[k].store(true, Ordering::Relaxed);
    }
    rayon::scope(|s| {
        for chunk in claimed.chunks(SEARCH_SHARE) {
            let stack = chunk.to_vec();
            s.spawn(move |s| search_task(s, rows, here, stack));
        }
    });
    reached
}

/// This rank's rows' flags in a search (the first row numbered `first`).
#[derive(Clone, Copy)]
struct Here<'a> {
    first: usize,
    flags: &'a [AtomicBool],
}

impl Here<'_> {
    /// The flag of column `c`, if it is one of this rank's rows.
    #[inline]
    fn flag(&self, c: i32) -> Option<&AtomicBool> {
        (c as usize).checked_sub(self.first).and_then(|l| self.flags.get(l))
    }

    /// Whether column `c` is one of this rank's rows, reached.
    #[inline]
    fn seen(&self, c: i32) -> bool {
        self.flag(c).is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// Whether this rank's row `k` is reached.
    #[inline]
    fn seen_row(&self, k: usize) -> bool {
        self.flags[k].load(Ordering::Relaxed)
    }
}

/// Rows a search task hands on at a time (and starts with).
const SEARCH_SHARE: usize = 1024;

/// One task of [`reached_rows`]: searches on from `stack`, whose rows are
/// claimed already; claims each column of theirs among this rank's rows
/// not yet reached.
fn search_task<'a>(s: &rayon::Scope<'a>, rows: Rows<'a>, here: Here<'a>, mut stack: Vec<usize>) {
    while let Some(k) = stack.pop() {
        for &c in rows.row(k) {
            if let Some(flag) = here.flag(c) {
                if !flag.load(Ordering::Relaxed) && !flag.swap(true, Ordering::Relaxed) {
                    stack.push(c as usize - here.first);
                }
            }
        }
        if stack.len() >= 2 * SEARCH_SHARE {
            let share: Vec<usize> = stack.drain(..SEARCH_SHARE).collect();
            s.spawn(move |s| search_task(s, rows, here, share));
        }
    }
}

/// Searches on from the rows on `stack` (marked in `reached`): each row's
/// columns among this rank's rows (numbered from `first`) are reached in
/// turn, and `other(c)` is told each column `c` of another rank's row.
fn search_on(rows: Rows<'_>, first: usize, reached: &mut [bool], stack: &mut Vec<usize>, mut other: impl FnMut(i32)) {
    let own = first as i32..(first + reached.len()) as i32;
    while let Some(k) = stack.pop() {
        for &c in rows.row(k) {
            if own.contains(&c) {
                let l = (c - first as i32) as usize;
                if !reached[l] {
                    reached[l] = true;
                    stack.push(l);
                }
            } else {
                other(c);
            }
        }
    }
}

/// [`reached_rows`] on several ranks: this rank's rows (global columns,
/// the first numbered `first`; rows numbered rank after rank) that
/// a known value on any rank reaches.
///
/// Each rank searches its own rows. A rank whose search leaves some rows
/// searches on at once, as if the other ranks' rows next to its own were
/// reached; that holds when every rank owning such a row reached all its
/// own (the pattern is symmetric: a pair gives both rows their entry, and a
/// mirror image's entry comes with its pair's, the image lying farther
/// than the particle). Then one reduction settles it, with no rank waiting
/// for another's search. Otherwise the other ranks' rows each rank reaches
/// go to their owners through a star forest (`MPI_MAX` of a flag), which
/// search on from them, until no rank reaches a new row: a group of
/// unknowns crosses the cuts a few times at most, so a few rounds.
fn reached_across(session: &Session, first: usize, rows: Rows<'_>, touches: &[bool]) -> Result<Vec<bool>> {
    let m = rows.count();
    let (rank, size) = (session.rank(), session.size());
    let own = first as i32..(first + m) as i32;
    let mut reached = reached_rows(rows, first, touches);
    let whole = reached.iter().all(|&r| r);
    // A row next to another rank's: its columns are sorted, so its first or
    // its last is another rank's.
    let next_to_other = |k: usize| {
        let row = rows.row(k);
        row.first()
            .zip(row.last())
            .is_some_and(|(a, e)| !(own.contains(a) && own.contains(e)))
    };
    // The other ranks' rows next to the reached ones wait in `pending` for the rounds.
    let pending: Vec<i32> = (0..m)
        .filter(|&k| reached[k] && next_to_other(k))
        .flat_map(|k| rows.row(k).iter().copied().filter(|c| !own.contains(c)))
        .collect();
    let mut stack = Vec::new();
    let assumed = (!whole).then(|| {
        let seeds: Vec<bool> = (0..m).map(|k| reached[k] || next_to_other(k)).collect();
        reached_rows(rows, first, &seeds)
    });
    // One reduction: each rank's row count, and whether its own search
    // reached all its rows.
    let mut counts = vec![0.0; 2 * size];
    counts[rank] = m as f64;
    counts[size + rank] = f64::from(u8::from(whole));
    session.allreduce_sum(&mut counts)?;
    let (counts, whole_on) = counts.split_at(size);
    if whole_on.iter().all(|&w| w > 0.0) {
        return Ok(reached);
    }
    let mut start = vec![0usize];
    for c in counts {
        start.push(start.last().copied().unwrap_or(0) + *c as usize);
    }
    let owner = |g: i32| start.partition_point(|&s| s <= g as usize) - 1;
    let settled = whole
        || assumed.as_ref().is_some_and(|a| a.iter().all(|&r| r))
            && (0..m).filter(|&k| next_to_other(k)).all(|k| {
                rows.row(k)
                    .iter()
                    .all(|&c| own.contains(&c) || whole_on[owner(c)] > 0.0)
            });
    let mut unsettled = [f64::from(u8::from(!settled))];
    session.allreduce_max(&mut unsettled)?;
    if unsettled[0] == 0.0 {
        return Ok(assumed.unwrap_or(reached));
    }
    // Other ranks' rows among the columns, and where each lives.
    let mut ghosts: Vec<i32> = (0..m)
        .flat_map(|k| rows.row(k).iter().copied().filter(|c| !own.contains(c)))
        .collect();
    ghosts.sort_unstable();
    ghosts.dedup();
    let remote: Vec<(usize, usize)> = ghosts
        .iter()
        .map(|&g| {
            let r = owner(g);
            (r, g as usize - start[r])
        })
        .collect();
    let sf = StarForest::new(session, m, &remote)?;
    let mut ghost_reached = vec![0.0; ghosts.len()];
    // Flags the other rank's row `c` as reached.
    let mark = |ghost_reached: &mut [f64], c: i32| {
        if let Ok(g) = ghosts.binary_search(&c) {
            ghost_reached[g] = 1.0;
        }
    };
    for c in pending {
        mark(&mut ghost_reached, c);
    }
    let mut incoming = vec![0.0; m];
    loop {
        search_on(rows, first, &mut reached, &mut stack, |c| mark(&mut ghost_reached, c));
        incoming.fill(0.0);
        sf.reduce_max(&ghost_reached, &mut incoming)?;
        stack.extend((0..m).filter(|&k| incoming[k] > 0.0 && !reached[k]));
        for &k in &stack {
            reached[k] = true;
        }
        let mut more = [stack.len() as f64];
        session.allreduce_max(&mut more)?;
        if more[0] == 0.0 {
            return Ok(reached);
        }
    }
}

/// Pins the rows that are not `reached` (this rank's, the first numbered
/// `first`): the identity, the right-hand side their `pinned` values.
/// Returns how many.
fn pin_unreached(
    (rows, vals): (Rows<'_>, &mut [f64]),
    first: usize,
    reached: &[bool],
    pinned: &[f64],
    rhs: &mut [f64],
) -> usize {
    let mut count = 0;
    for k in (0..rows.count()).filter(|&k| !reached[k]) {
        for e in rows.at(k) {
            vals[e] = if rows.cols[e] as usize == first + k { 1.0 } else { 0.0 };
        }
        rhs[k] = pinned[k];
        count += 1;
    }
    count
}

/// The fill pass's terms of one pair in the PPE rows of its two particles,
/// into the rows' slots and sums. A method the pair loops inline (as a
/// closure given to two loops it was a call a pair, with its registers saved
/// and restored each time).
struct PairFill<'a, C: ?Sized> {
    row_of: &'a [i32],
    /// The rows this rank owns.
    owned: std::ops::Range<i32>,
    s: Factors<'a, C>,
    known: &'a [f64],
    cols: &'a [AtomicI32],
    vals: &'a [AtomicU64],
}

impl<C: PairCoefficients + ?Sized> PairFill<'_, C> {
    /// `(c, v)` into the slot `at`, and `at` on to the next.
    #[inline(always)]
    fn put(&self, at: &mut i32, c: i32, v: f64) {
        self.cols[*at as usize].store(c, Ordering::Relaxed);
        self.vals[*at as usize].store(v.to_bits(), Ordering::Relaxed);
        *at += 1;
    }

    /// Pair `p`, `l` its Laplacian coefficient: each owned unknown's row
    /// gets the other's entry, or the other's known value on its right.
    #[inline(always)]
    fn pair(&self, p: &Pair, l: f64, si: &mut RowSums, sj: &mut RowSums) {
        let (i, j) = (p.i as usize, p.j as usize);
        let (ri, rj) = (self.row_of[i], self.row_of[j]);
        if ri < 0 && rj < 0 {
            return;
        }
        let (lij, lji) = (l * self.s.get(j), l * self.s.get(i));
        if ri >= 0 && self.owned.contains(&ri) {
            self.term(si, (rj, j), lij);
        }
        if rj >= 0 && self.owned.contains(&rj) {
            self.term(sj, (ri, i), lji);
        }
    }

    /// A row's term `l` of particle `other` (its row `r`, or −1 where its
    /// value is known): on the diagonal, and as the entry of column `r` or
    /// on the right-hand side.
    #[inline(always)]
    fn term(&self, s: &mut RowSums, (r, other): (i32, usize), l: f64) {
        s.diag += l;
        if r >= 0 {
            self.put(&mut s.slot, r, -l);
        } else {
            s.known += l * self.known[other];
            s.touches = true;
        }
    }
}

/// A row's entries after merging: its columns, strictly increasing, and
/// their values (two arrays, copied into the row's slots in two runs).
#[derive(Default)]
struct Merged {
    cols: Vec<i32>,
    vals: Vec<f64>,
}

impl Merged {
    fn clear(&mut self) {
        self.cols.clear();
        self.vals.clear();
    }
}

/// Merges the slots of a row (columns `cols`, −1 for an unused slot, values
/// `vals`) into `merged` by a recorded `order`, if
/// that order fits them: every used slot has a place, the slots of a place
/// share its column, every place is filled and the places' columns strictly
/// increase. Then `merged` is what sorting the slots by column and summing
/// repeats in slot order gives, to the bit (`0 + v = v`: no entry is −0).
fn merge_in_order(order: &[u8], cols: &[i32], vals: &[f64], merged: &mut Merged) -> bool {
    // Room for a place a slot (a row has no more places than slots), unfilled.
    merged.clear();
    merged.cols.resize(cols.len(), -1);
    merged.vals.resize(cols.len(), 0.0);
    let mut places = 0;
    for ((&c, &v), &o) in cols.iter().zip(vals).zip(order) {
        match (c >= 0, o == NO_ENTRY) {
            (false, true) => continue,
            (true, false) => {}
            _ => return false,
        }
        let o = o as usize;
        let Some(place) = merged.cols.get_mut(o) else {
            return false;
        };
        if *place >= 0 && *place != c {
            return false;
        }
        *place = c;
        merged.vals[o] += v;
        places = places.max(o + 1);
    }
    merged.cols.truncate(places);
    merged.vals.truncate(places);
    merged.cols.first().is_some_and(|&c| c >= 0) && merged.cols.windows(2).all(|w| w[1] > w[0])
}

/// An array lent to the rows' tasks, each its own stretch of it (the
/// merge's slots, by `row_ptr`), as `pair_list`'s `Shared` lends elements:
/// no slice a row is made (at 10⁶ rows, three arrays of them would be 48
/// bytes a particle).
struct RowStretches<'a, T> {
    start: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: the tasks take disjoint stretches (`get`'s contract), so no
// element is reached from two threads.
unsafe impl<T: Send> Sync for RowStretches<'_, T> {}

impl<T> Clone for RowStretches<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for RowStretches<'_, T> {}

impl<'a, T> RowStretches<'a, T> {
    fn new(v: &'a mut [T]) -> Self {
        RowStretches {
            start: v.as_mut_ptr(),
            len: v.len(),
            _borrow: std::marker::PhantomData,
        }
    }

    /// The stretch `r` of the array.
    ///
    /// # Safety
    /// No two stretches in use at the same time overlap.
    unsafe fn get(self, r: std::ops::Range<usize>) -> &'a mut [T] {
        assert!(r.start <= r.end && r.end <= self.len, "stretch {r:?} of {}", self.len);
        // SAFETY: in bounds (asserted) of the array borrowed for `'a`; disjoint
        // from every other stretch in use (the caller's contract).
        unsafe { std::slice::from_raw_parts_mut(self.start.add(r.start), r.len()) }
    }
}

/// `&mut [bool]` as atomics, as `crate::pair_list::as_atomic_i32`.
fn as_atomic_bool(v: &mut [bool]) -> &[AtomicBool] {
    // SAFETY: AtomicBool has the size and alignment of bool, and the
    // exclusive borrow keeps every other access out while the view lives.
    unsafe { &*(v as *mut [bool] as *const [AtomicBool]) }
}

/// `w` quoted for a POSIX shell when it holds anything but plain characters.
fn shell_word(w: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_.,/:=+@%".contains(c);
    if !w.is_empty() && w.chars().all(plain) {
        w.to_string()
    } else {
        format!("'{}'", w.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::{
        merge_in_order, pin_floating_groups, reached_rows, search_on, shell_word, Merged, PcHistory, ReusePolicy, Rows,
        NO_ENTRY,
    };

    /// The first solve (1-based) after which the rule says to coarsen
    /// aggressively, for rebuild flags `flags` (`1`: rebuilt), if any.
    fn switch_after(flags: &str, policy: (u32, u32)) -> Option<u32> {
        let mut h = PcHistory::default();
        for c in flags.chars() {
            if h.record(c == '1', policy) {
                return Some(h.solves);
            }
        }
        None
    }

    #[test]
    fn hierarchies_coarsen_aggressively_once_rebuilt_for_6_of_the_last_8_solves() {
        let policy = ReusePolicy::default().aggressive;
        assert_eq!(policy, (6, 8));
        // Rebuilt every solve: not before 8 solves are seen.
        assert_eq!(switch_after("1111111111", policy), Some(8));
        // The dam break's start (the second solve kept the hierarchy).
        assert_eq!(switch_after("1011111111", policy), Some(8));
        // Five of the first eight; the ninth rebuilds and the first (kept) leaves the window.
        assert_eq!(switch_after("011011011", policy), Some(9));
        // Every other solve (a growth rule that rebuilds in turn), or once a run: never.
        assert_eq!(switch_after(&"10".repeat(50), policy), None);
        assert_eq!(switch_after(&format!("1{}", "0".repeat(99)), policy), None);
        // Only the last 8 count: six rebuilds spread over twelve solves are not enough.
        assert_eq!(switch_after("110100110100", policy), None);
        // A window of 32 solves, the whole history.
        assert_eq!(switch_after(&"1".repeat(40), (32, 32)), Some(32));
    }

    /// Sort by column, repeats summed in slot order: what a fresh row gives.
    fn sorted(cols: &[i32], vals: &[f64]) -> Vec<(i32, f64)> {
        let mut keyed: Vec<(i32, usize)> = (0..cols.len())
            .filter(|&x| cols[x] >= 0)
            .map(|x| (cols[x], x))
            .collect();
        keyed.sort_unstable();
        let mut out: Vec<(i32, f64)> = Vec::new();
        for (c, x) in keyed {
            match out.last_mut() {
                Some((last, sum)) if *last == c => *sum += vals[x],
                _ => out.push((c, vals[x])),
            }
        }
        out
    }

    #[test]
    fn a_recorded_order_merges_only_the_rows_it_fits() {
        // Slots: the diagonal (column 5), 7, unused, 2, 7 again.
        let cols = [5, 7, -1, 2, 7];
        let vals = [4.0, -1.0, 9.0, -0.5, -0.25];
        let order = [1, 2, NO_ENTRY, 0, 2];
        let mut merged = Merged::default();
        let merge = |c: &[i32], o: &[u8], m: &mut Merged| merge_in_order(o, c, &vals, m);
        assert!(merge(&cols, &order, &mut merged));
        let pairs: Vec<(i32, f64)> = merged.cols.iter().copied().zip(merged.vals.iter().copied()).collect();
        assert_eq!(pairs, sorted(&cols, &vals));
        // Neighbours that swapped places, a slot used that was not, an unused
        // slot that was used, a repeat that is no longer one: sorted afresh.
        for other in [[5, 2, -1, 7, 7], [5, 7, 3, 2, 7], [5, -1, -1, 2, 7], [5, 7, -1, 2, 8]] {
            assert!(!merge(&other, &order, &mut merged), "{other:?} merged by {order:?}");
        }
        // Another row of the same columns in the same slots: merged alike.
        assert!(merge(&[5, 7, -1, 2, 7], &order, &mut merged));
    }

    #[test]
    fn a_group_no_known_value_reaches_is_pinned_and_the_rest_is_untouched() {
        // Rows 0–1–2 a chain touching a known value at 0; rows 3–4 a pair on their own.
        let ptr = [0, 2, 5, 7, 9, 11];
        let cols = [0, 1, 0, 1, 2, 1, 2, 3, 4, 3, 4];
        let mut vals = [2.0, -1.0, -1.0, 2.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0, 1.0];
        let before = vals;
        let touches = [true, false, false, false, false];
        let mut rhs = [1.0, 2.0, 3.0, 4.0, 5.0];
        let pinned = [10.0, 20.0, 30.0, 40.0, 50.0];
        let n = pin_floating_groups((&ptr, &cols, &mut vals), &touches, &pinned, &mut rhs);
        assert_eq!(n, 2);
        assert_eq!(vals[..7], before[..7]);
        assert_eq!(vals[7..], [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(rhs, [1.0, 2.0, 3.0, 40.0, 50.0]);
    }

    /// The rows of a symmetric pattern given by its edges (each row holds
    /// its diagonal), in CSR with sorted columns.
    fn pattern(m: usize, edges: &[(usize, usize)]) -> (Vec<i32>, Vec<i32>) {
        let mut rows: Vec<Vec<i32>> = (0..m).map(|k| vec![k as i32]).collect();
        for &(a, b) in edges {
            rows[a].push(b as i32);
            rows[b].push(a as i32);
        }
        let mut ptr = vec![0];
        let mut cols = Vec::new();
        for mut r in rows {
            r.sort_unstable();
            r.dedup();
            cols.extend(r);
            ptr.push(cols.len() as i32);
        }
        (ptr, cols)
    }

    /// What the plain search of one rank's rows ([`search_on`]) reaches from the touching rows.
    fn reached_by_search(ptr: &[i32], cols: &[i32], touches: &[bool]) -> Vec<bool> {
        let rows = Rows {
            start: ptr,
            len: None,
            cols,
        };
        let mut reached = touches.to_vec();
        let mut stack: Vec<usize> = (0..touches.len()).filter(|&k| touches[k]).collect();
        search_on(rows, 0, &mut reached, &mut stack, |_| {});
        reached
    }

    #[test]
    fn the_sweeps_and_the_search_reach_what_a_search_alone_does() {
        let reach = |ptr: &[i32], cols: &[i32], touches: &[bool]| {
            let rows = Rows {
                start: ptr,
                len: None,
                cols,
            };
            reached_rows(rows, 0, touches)
        };
        // A path 0–9–1–8–2–7–3–6–4–5 that turns back in the rows' order at
        // every step: the two sweeps reach 9, 1 and 8, the search the rest;
        // rows 10–11 a pair on their own.
        let path = [0, 9, 1, 8, 2, 7, 3, 6, 4, 5];
        let mut edges: Vec<(usize, usize)> = path.windows(2).map(|w| (w[0], w[1])).collect();
        edges.push((10, 11));
        let (ptr, cols) = pattern(12, &edges);
        let mut touches = [false; 12];
        touches[0] = true;
        let mut expect = [true; 12];
        expect[10..].fill(false);
        assert_eq!(reach(&ptr, &cols, &touches), expect);
        // Random sparse patterns (a seeded generator), groups of every size.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |n: usize| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 33) % n as u64) as usize
        };
        for round in 0..200 {
            let m = 1 + next(60);
            let edges: Vec<(usize, usize)> = (0..next(2 * m)).map(|_| (next(m), next(m))).collect();
            let touches: Vec<bool> = (0..m).map(|_| next(8) == 0).collect();
            let (ptr, cols) = pattern(m, &edges);
            let want = reached_by_search(&ptr, &cols, &touches);
            assert_eq!(
                reach(&ptr, &cols, &touches),
                want,
                "round {round}: {m} rows, edges {edges:?}"
            );
            // The same rows as one rank's, numbered from 7, with columns of
            // other ranks' rows around them (which the search leaves alone).
            let first = 7;
            let (mut ptr7, mut cols7) = (vec![0], Vec::new());
            for k in 0..m {
                let row = &cols[ptr[k] as usize..ptr[k + 1] as usize];
                cols7.push(next(first) as i32);
                cols7.extend(row.iter().map(|&c| c + first as i32));
                cols7.push((first + m + next(5)) as i32);
                ptr7.push(cols7.len() as i32);
            }
            let rows = Rows {
                start: &ptr7,
                len: None,
                cols: &cols7,
            };
            assert_eq!(
                reached_rows(rows, first, &touches),
                want,
                "round {round}, from row {first}"
            );
        }
    }

    #[test]
    fn shell_words_are_quoted_only_when_needed() {
        assert_eq!(shell_word("-ksp_type"), "-ksp_type");
        assert_eq!(shell_word("runs/a b/A.bin"), "'runs/a b/A.bin'");
        assert_eq!(shell_word("it's"), "'it'\\''s'");
        assert_eq!(shell_word(""), "''");
    }
}
