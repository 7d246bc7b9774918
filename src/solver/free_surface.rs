//! Free-surface particles, where the PPE imposes `P = 0`.
//!
//! A separate piece from the operators: its own radius (Koshizuka & Oka's
//! 2.1 `l0` by default, whatever the operators' support, which would mark
//! rows below the surface) and the scene's density shape there. Walls and
//! dummies count as material, so a fluid particle beside a wall is inside.
//!
//! A fluid particle is a candidate when its number density is low,
//! `n_i < β n0` (Koshizuka & Oka 1996), or when it has few neighbours,
//! `N_i < r_N N0` (Tanaka & Masunaga 2010). A candidate whose neighbourhood
//! is nevertheless balanced, `|σ_i| < a l0` with the centroid offset
//! `σ_i = Σ_j ω_ij (x_j − x_i) / Σ_j ω_ij` (`ω = (1 − r/r_s)²`, smooth
//! whatever the density shape) and more than four fluid neighbours, stays
//! inside (Wang et al. 2016, IJNMF 80: the neighbour particles' centroid
//! deviation): the gaps that disorder opens inside a splash are symmetric on
//! average, a surface is not. A wall particle is free-surface (dry, above the
//! water) when no fluid particle is within `r_s` (the default) or, as a fluid
//! particle, when `n_i < β n0` (Koshizuka & Oka): under a thin or rarefied
//! flow a wall's `n_i`, two thirds of it wall and dummies, falls below
//! `β n0` with fluid right above it.

use super::discretisation::DensityTerm;
use crate::geometry::{Dim, Vec3};
use crate::kernels::{lattice_neighbours, MpsConstants, SelfTerm, Weight};
use crate::neighbours::Pair;
use crate::pair_list::{par_for_each, PairView, MIN_PARTICLES_PER_TASK};
use crate::particles::Kind;
use crate::scene::{DryWall, FreeSurface};
use crate::workspace::Workspace;
use rayon::prelude::*;
use std::sync::Arc;

/// The criterion of one run.
pub struct SurfaceDetector {
    weight: Arc<dyn Weight>,
    /// The radius `r_s` of the sums.
    pub radius: f64,
    self_w: f64,
    /// `n0` of the lattice at `r_s`.
    n0: f64,
    /// Neighbours of a lattice particle within `r_s`.
    count0: usize,
    beta: f64,
    neighbour_ratio: f64,
    /// The centroid-offset threshold `a l0` (0: no asymmetry test).
    asymmetry: f64,
    dry_wall: DryWall,
    dim: Dim,
}

/// What the detector found, for the time series.
#[derive(Clone, Copy, Debug, Default)]
pub struct SurfaceCounts {
    /// Fluid and wall particles marked free-surface.
    pub marked: usize,
    /// Fluid candidates kept inside by the asymmetry test.
    pub kept_inside: usize,
}

impl SurfaceDetector {
    /// The detector for `fs` with the density shape `weight` on a lattice of spacing `l0`.
    pub fn new(weight: Arc<dyn Weight>, fs: &FreeSurface, dim: Dim, l0: f64) -> SurfaceDetector {
        let radius = fs.radius * l0;
        let self_w = if SelfTerm::paper(weight.as_ref()) == SelfTerm::Include {
            weight.w(0.0)
        } else {
            0.0
        };
        let n0 = MpsConstants::lattice(weight.as_ref(), dim, radius, l0).n0;
        SurfaceDetector {
            weight,
            radius,
            self_w,
            n0,
            count0: lattice_neighbours(dim, fs.radius),
            beta: fs.beta,
            neighbour_ratio: fs.neighbour_ratio,
            asymmetry: fs.asymmetry * l0,
            dry_wall: fs.dry_wall,
            dim,
        }
    }

    /// Marks `out[i]` for the free-surface particles among `kind` (dummies
    /// never are), its sums in `work`; counts them among the first `owned`
    /// (on several ranks the rest are other ranks', counted there).
    pub fn detect(
        &self,
        pairs: PairView<'_>,
        kind: (&[Kind], usize),
        out: &mut [bool],
        work: &mut Workspace,
    ) -> SurfaceCounts {
        self.detect_in_dim(pairs, kind, out, work, None)
    }

    /// As `detect`, the density ratio summed in the same pass over the
    /// pairs (one pass where there were two), each sum with the bits of its
    /// own pass: `ratio` as `Discretisation::density_ratio` gives it.
    pub fn detect_with_density(
        &self,
        pairs: PairView<'_>,
        kind: (&[Kind], usize),
        out: &mut [bool],
        work: &mut Workspace,
        with: (&DensityTerm<'_>, &mut [f64]),
    ) -> SurfaceCounts {
        self.detect_in_dim(pairs, kind, out, work, Some(with))
    }

    fn detect_in_dim(
        &self,
        pairs: PairView<'_>,
        kind: (&[Kind], usize),
        out: &mut [bool],
        work: &mut Workspace,
        with: Option<(&DensityTerm<'_>, &mut [f64])>,
    ) -> SurfaceCounts {
        match self.dim {
            Dim::Two => self.detect_in::<2>(pairs, kind, out, work, with),
            Dim::Three => self.detect_in::<3>(pairs, kind, out, work, with),
        }
    }

    fn detect_in<const D: usize>(
        &self,
        pairs: PairView<'_>,
        (kind, owned): (&[Kind], usize),
        out: &mut [bool],
        work: &mut Workspace,
        with: Option<(&DensityTerm<'_>, &mut [f64])>,
    ) -> SurfaceCounts {
        let Some((density, ratio)) = with else {
            let [acc] = work.lend([kind.len()], self.start::<D>());
            pairs.for_each_pair(acc, SurfaceSums::default(), SurfaceSums::add, |p, ai, aj| {
                self.add_pair(kind, p, ai, aj)
            });
            return self.classify(|i| &acc[i], (kind, owned), out);
        };
        let [acc] = work.lend([kind.len()], (density.self_w, self.start::<D>()));
        pairs.for_each_pair_with(
            acc,
            (0.0, SurfaceSums::default()),
            |a, b| {
                a.0 += b.0;
                a.1.add(b.1);
            },
            &density.shape,
            |p, w, ai, aj| {
                density.add(p, w, &mut ai.0, &mut aj.0);
                self.add_pair(kind, p, &mut ai.1, &mut aj.1);
            },
        );
        let acc = &*acc;
        par_for_each(ratio, |i, r| *r = acc[i].0 / density.scale);
        self.classify(|i| &acc[i].1, (kind, owned), out)
    }

    /// A particle's sums before its pairs: its own weight.
    fn start<const D: usize>(&self) -> SurfaceSums<D> {
        SurfaceSums {
            sum: self.self_w,
            ..SurfaceSums::default()
        }
    }

    /// One pair's terms in its particles' sums.
    #[inline]
    fn add_pair<const D: usize>(&self, kind: &[Kind], p: &Pair, ai: &mut SurfaceSums<D>, aj: &mut SurfaceSums<D>) {
        if p.r() >= self.radius {
            return;
        }
        let (i, j) = (p.i as usize, p.j as usize);
        let q = p.r() * (1.0 / self.radius);
        let w = self.weight.w(q);
        ai.sum += w;
        aj.sum += w;
        ai.count += 1;
        aj.count += 1;
        // The centroid's own weight is smooth whatever the density shape: a
        // singular weight would make it the nearest neighbour's position.
        let ws = (1.0 - q) * (1.0 - q);
        for k in 0..D {
            ai.offset[k] += ws * p.dx[k];
            aj.offset[k] -= ws * p.dx[k];
        }
        ai.smooth += ws;
        aj.smooth += ws;
        ai.fluid += u32::from(kind[j] == Kind::Fluid);
        aj.fluid += u32::from(kind[i] == Kind::Fluid);
    }

    /// The criteria on each particle's sums `acc(i)`.
    fn classify<'a, const D: usize>(
        &self,
        acc: impl Fn(usize) -> &'a SurfaceSums<D> + Sync,
        (kind, owned): (&[Kind], usize),
        out: &mut [bool],
    ) -> SurfaceCounts {
        let min_count = self.neighbour_ratio * self.count0 as f64;
        let (marked, kept_inside) = out
            .par_iter_mut()
            .with_min_len(MIN_PARTICLES_PER_TASK)
            .enumerate()
            .map(|(i, o)| {
                let a = acc(i);
                let low = a.sum < self.beta * self.n0;
                let mut kept = false;
                *o = match kind[i] {
                    Kind::Dummy => false,
                    Kind::Wall => match self.dry_wall {
                        DryWall::Density => low,
                        DryWall::NoFluid => a.fluid == 0,
                    },
                    Kind::Fluid => {
                        let candidate = low || (a.count as f64) < min_count;
                        let balanced = self.asymmetry > 0.0
                            && a.fluid > 4
                            && (a.offset_3d() / a.smooth.max(f64::MIN_POSITIVE)).norm() < self.asymmetry;
                        kept = candidate && balanced;
                        candidate && !balanced
                    }
                };
                let mine = i < owned;
                (usize::from(*o && mine), usize::from(kept && mine))
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        SurfaceCounts { marked, kept_inside }
    }
}

/// Per particle: `Σ w`, neighbour count, `Σ ω (x_j − x_i)` (its `D`
/// components: 40 bytes in 2D, where a third would always be 0), `Σ ω`,
/// fluid neighbours.
#[derive(Clone, Copy, Debug)]
struct SurfaceSums<const D: usize> {
    sum: f64,
    count: u32,
    offset: [f64; D],
    smooth: f64,
    fluid: u32,
}

impl<const D: usize> Default for SurfaceSums<D> {
    fn default() -> Self {
        SurfaceSums {
            sum: 0.0,
            count: 0,
            offset: [0.0; D],
            smooth: 0.0,
            fluid: 0,
        }
    }
}

impl<const D: usize> SurfaceSums<D> {
    fn add(&mut self, o: SurfaceSums<D>) {
        self.sum += o.sum;
        self.count += o.count;
        for k in 0..D {
            self.offset[k] += o.offset[k];
        }
        self.smooth += o.smooth;
        self.fluid += o.fluid;
    }

    /// The offset as a vector (0 along the third axis in 2D).
    fn offset_3d(&self) -> Vec3 {
        Vec3::from_fn(|k, _| if k < D { self.offset[k] } else { 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Domain;
    use crate::kernels::Koshizuka;
    use crate::neighbours::CellList;
    use crate::pair_list::PairList;

    /// A block of fluid `nx × ny` on the lattice of spacing 1, open on every side.
    fn block(nx: usize, ny: usize) -> (Vec<Vec3>, PairList) {
        let x: Vec<Vec3> = (0..nx * ny)
            .map(|k| Vec3::new((k % nx) as f64 + 0.5, (k / nx) as f64 + 0.5, 0.0))
            .collect();
        let d = Domain::new(
            Dim::Two,
            Vec3::new(-5.0, -5.0, 0.0),
            Vec3::new(nx as f64 + 5.0, ny as f64 + 5.0, 0.0),
            [false; 3],
        );
        let mut pairs = Vec::new();
        CellList::new(&d, 2.1).unwrap().pairs(&x, &mut pairs).unwrap();
        (x, PairList::new(pairs))
    }

    fn detector(asymmetry: f64) -> SurfaceDetector {
        let fs = FreeSurface {
            asymmetry,
            ..FreeSurface::default()
        };
        SurfaceDetector::new(Arc::new(Koshizuka), &fs, Dim::Two, 1.0)
    }

    #[test]
    fn the_outer_row_of_a_block_is_the_surface_and_nothing_inside_is() {
        let (x, pairs) = block(12, 10);
        let kind = vec![Kind::Fluid; x.len()];
        for a in [0.0, 0.2] {
            let mut fs = vec![false; x.len()];
            detector(a).detect(pairs.all(), (&kind, kind.len()), &mut fs, &mut Workspace::default());
            for (k, p) in x.iter().enumerate() {
                let edge = p.x < 1.0 || p.y < 1.0 || p.x > 11.0 || p.y > 9.0;
                assert_eq!(fs[k], edge, "asymmetry {a}: particle at {p:?}");
            }
        }
    }

    #[test]
    fn interior_particles_of_a_disordered_block_are_kept_inside_by_the_asymmetry_test() {
        // A block jittered by ±0.2 l0 (a fixed pseudo-random pattern): density
        // fluctuations push some interior particles below β n0, but their
        // neighbourhoods stay balanced.
        let (mut x, _) = block(20, 20);
        let mut s = 0x9e37_79b9_u64;
        let mut unit = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for p in x.iter_mut() {
            p.x += 0.4 * (unit() - 0.5);
            p.y += 0.4 * (unit() - 0.5);
        }
        let d = Domain::new(
            Dim::Two,
            Vec3::new(-5.0, -5.0, 0.0),
            Vec3::new(25.0, 25.0, 0.0),
            [false; 3],
        );
        let mut pairs = Vec::new();
        CellList::new(&d, 2.1).unwrap().pairs(&x, &mut pairs).unwrap();
        let pairs = PairList::new(pairs);
        let kind = vec![Kind::Fluid; x.len()];
        let deep = |p: &Vec3| p.x > 3.0 && p.y > 3.0 && p.x < 17.0 && p.y < 17.0;
        let mut plain = vec![false; x.len()];
        detector(0.0).detect(pairs.all(), (&kind, kind.len()), &mut plain, &mut Workspace::default());
        let plain_inside = (0..x.len()).filter(|&k| deep(&x[k]) && plain[k]).count();
        assert!(plain_inside > 0, "n < β n0 alone marks particles deep inside");
        let mut fs = vec![false; x.len()];
        let c = detector(0.2).detect(pairs.all(), (&kind, kind.len()), &mut fs, &mut Workspace::default());
        let inside = (0..x.len()).filter(|&k| deep(&x[k]) && fs[k]).count();
        assert_eq!(
            inside, 0,
            "the asymmetry test keeps every deep particle inside ({plain_inside} before)"
        );
        assert!(c.kept_inside >= plain_inside);
        // No particle of the outer row that n < β n0 marks is taken from the surface.
        let outer = (0..x.len()).filter(|&k| x[k].x < 1.0 || x[k].y < 1.0 || x[k].x > 19.0 || x[k].y > 19.0);
        assert!(outer.into_iter().all(|k| fs[k] || !plain[k]));
    }

    /// The density ratio summed in the criteria's pass has the bits of its
    /// own pass, and the marks are the criteria's own: MPS and ISPH, a
    /// jittered column with walls under it, a list of many strips.
    #[test]
    fn the_density_in_the_criteria_s_pass_has_the_bits_of_its_own() {
        use crate::scene::{IsphMethod, Method, MpsMethod};
        use crate::solver::Discretisation;
        let l0 = 0.01;
        let mut s = 0x2545_f491_u64;
        let mut unit = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut x, mut kind) = (Vec::new(), Vec::new());
        for row in 0..90 {
            for col in 0..40 {
                let wall = row < 3;
                let j = if wall { 0.0 } else { 0.3 * l0 };
                x.push(Vec3::new(
                    (col as f64 + 0.5) * l0 + j * (unit() - 0.5),
                    (row as f64 + 0.5) * l0 + j * (unit() - 0.5),
                    0.0,
                ));
                kind.push(match row {
                    0 => Kind::Dummy,
                    1 | 2 => Kind::Wall,
                    _ => Kind::Fluid,
                });
            }
        }
        let domain = Domain::new(
            Dim::Two,
            Vec3::new(-0.05, -0.05, 0.0),
            Vec3::new(0.45, 1.0, 0.0),
            [false; 3],
        );
        for method in [Method::Mps(MpsMethod::default()), Method::Isph(IsphMethod::default())] {
            let disc = Discretisation::new(&method, Dim::Two, l0).unwrap();
            let mut cells = CellList::new(&domain, disc.radius).unwrap();
            let mut list = PairList::default();
            cells.pair_list(&x, &mut list).unwrap();
            assert!(list.strip_count() >= 4, "{} strips", list.strip_count());
            let det = SurfaceDetector::new(disc.shape.clone(), &FreeSurface::default(), Dim::Two, l0);
            let n = x.len();
            let (mut fs, mut ratio) = (vec![false; n], vec![0.0; n]);
            let alone = det.detect(list.all(), (&kind, n), &mut fs, &mut Workspace::default());
            disc.density_ratio(list.all(), &mut ratio);
            let (mut fs2, mut ratio2) = (vec![true; n], vec![0.0; n]);
            let term = disc.density_term();
            let both = det.detect_with_density(
                list.all(),
                (&kind, n),
                &mut fs2,
                &mut Workspace::default(),
                (&term, &mut ratio2),
            );
            assert_eq!(fs, fs2);
            assert_eq!((alone.marked, alone.kept_inside), (both.marked, both.kept_inside));
            assert!(alone.marked >= 40, "{} marked", alone.marked);
            let differ = (0..n).filter(|&i| ratio[i].to_bits() != ratio2[i].to_bits()).count();
            assert_eq!(differ, 0, "{differ} density ratios of {n} differ");
        }
    }
}
