//! The viscous stage, `u* = u^n + Δt ν ∇²u` (paper eq. 7): its stability
//! limit when explicit, and the implicit solve that has none.
//!
//! Forward Euler on `du/dt = ν L u` is stable while `Δt ν λ_max(−L) ≤ 2`
//! (the amplification factor `1 − Δt ν λ` stays in [−1, 1]). On a regular
//! lattice `L` is diagonalised by Fourier modes: for
//! `⟨∇²u⟩_i = Σ_j L(r_ij)(u_j − u_i)` the symbol is
//! `σ(k) = Σ_j L(r_j)(1 − cos k·r_j)` over the lattice offsets `r_j`, so
//! `λ_max = max_k σ(k)` on `k ∈ [0, π/l0]^d` and the limit is
//! `Δt ≤ C l0²/ν` with `C = 2 / (l0² λ_max)`. For Koshizuka's weight this
//! gives the reference values C = 0.51, 1.00, 1.61 at r_e = 2.1, 3.1, 4.0 in
//! 2D (`cases/reference/explicit_viscosity_limit_C.csv`; a test checks them).

use crate::geometry::{Dim, Vec3};
use crate::operators::PairCoefficients;
use crate::pair_list::PairView;
use crate::parallel::Halo;
use crate::particles::Kind;
use crate::petsc::{Ksp, KspConfig, Matrix, Session, SolveStats};
use anyhow::{Context, Result};

/// `λ_max(−L)` of the pair-coefficient Laplacian on the regular lattice of
/// spacing `l0` (uniform factors `s_j`), by scanning the Fourier symbol.
pub fn lattice_lambda_max<C: PairCoefficients + ?Sized>(ops: &C, dim: Dim, l0: f64) -> f64 {
    let d = dim.d();
    let reach = (ops.lap_radius() / l0).ceil() as i64;
    let mut offsets: Vec<([f64; 3], f64)> = Vec::new();
    let kz = if d == 3 { reach } else { 0 };
    for a in -reach..=reach {
        for b in -reach..=reach {
            for c in -kz..=kz {
                if (a, b, c) == (0, 0, 0) {
                    continue;
                }
                let r = [a as f64 * l0, b as f64 * l0, c as f64 * l0];
                let l = ops.lap(r.iter().map(|x| x * x).sum::<f64>().sqrt(), 0);
                if l != 0.0 {
                    offsets.push((r, l));
                }
            }
        }
    }
    // The symbol is even in each component of k: scan [0, π/l0]^d.
    let m = if d == 3 { 24 } else { 96 };
    let step = std::f64::consts::PI / l0 / m as f64;
    let mz = if d == 3 { m } else { 0 };
    let mut best = 0.0f64;
    for i in 0..=m {
        for j in 0..=m {
            for k in 0..=mz {
                let kv = [i as f64 * step, j as f64 * step, k as f64 * step];
                let s: f64 = offsets
                    .iter()
                    .map(|(r, l)| l * (1.0 - (kv[0] * r[0] + kv[1] * r[1] + kv[2] * r[2]).cos()))
                    .sum();
                best = best.max(s);
            }
        }
    }
    best
}

/// The explicit viscous stability limit of one discretisation.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct ExplicitLimit {
    /// `C` in `Δt ≤ C l0²/ν`.
    pub c: f64,
    /// `C l0²/ν` [s].
    pub dt: f64,
}

impl ExplicitLimit {
    pub fn new<C: PairCoefficients + ?Sized>(ops: &C, dim: Dim, l0: f64, nu: f64) -> ExplicitLimit {
        let c = 2.0 / (l0 * l0 * lattice_lambda_max(ops, dim, l0));
        ExplicitLimit {
            c,
            dt: c * l0 * l0 / nu,
        }
    }
}

/// The implicit viscous stage, backward Euler `(I − Δt ν L) u* = u^n` (after
/// Cummins & Rudman 1999, who treat the viscous term implicitly within the
/// projection; the MPS Laplacian of Koshizuka & Oka 1996 as `L`). Rows are
/// the fluid particles; wall and dummy velocities (the mirrored no-slip
/// values) are known and move to the right-hand side. The matrix is an
/// M-matrix, symmetric for uniform factors, with a unit-plus diagonal: it has
/// no stability limit. Its own KSP has options prefix `viscous_`; one matrix
/// serves every velocity component.
pub struct ImplicitViscous<'s> {
    session: &'s Session,
    ksp: Ksp<'s>,
    row_of: Vec<i32>,
    particle_of: Vec<u32>,
    rows: Vec<Vec<(i32, f64)>>,
}

impl<'s> ImplicitViscous<'s> {
    pub fn new(session: &'s Session, three_d: bool) -> Result<ImplicitViscous<'s>> {
        let config = KspConfig {
            prefix: "viscous_".into(),
            rtol: 1e-10,
            ..KspConfig::pressure(true, three_d)
        };
        let mut ksp = Ksp::new(session, config)?;
        ksp.set_initial_guess_nonzero(true)?;
        Ok(ImplicitViscous {
            session,
            ksp,
            row_of: Vec::new(),
            particle_of: Vec::new(),
            rows: Vec::new(),
        })
    }

    /// Reads the PETSc options (prefix `viscous_`) as the first solve will.
    pub fn check_options(&self) -> anyhow::Result<()> {
        Ok(self.ksp.check_options()?)
    }

    /// Replaces the fluid velocities `u` (`u^n` on entry, walls holding their
    /// mirrored values) by `u*`, with `nu_dt = ν Δt`. Returns the solves' stats
    /// (iterations summed over the components). With a `halo` (particles
    /// divided among ranks: the first `halo.owned` are this rank's) the rows
    /// are the owned fluid particles, rank after rank, the halo's columns
    /// numbered by their owners, and the halo's `u*` comes from its owners
    /// after the solve, as the PPE's pressure does.
    pub fn solve<C: PairCoefficients + ?Sized>(
        &mut self,
        pairs: PairView<'_>,
        ops: &C,
        kind: &[Kind],
        (dim, nu_dt): (usize, f64),
        u: &mut [Vec3],
        halo: Option<&Halo<'_>>,
    ) -> Result<SolveStats> {
        self.row_of.clear();
        self.particle_of.clear();
        let (rank, size) = (self.session.rank(), self.session.size());
        let (m, first, local) = match halo {
            None => {
                // Every rank holds every particle: the fluid in particle order,
                // in equal blocks of rows.
                for (i, &k) in kind.iter().enumerate() {
                    if k == Kind::Fluid {
                        self.row_of.push(self.particle_of.len() as i32);
                        self.particle_of.push(i as u32);
                    } else {
                        self.row_of.push(-1);
                    }
                }
                let m = self.particle_of.len();
                let local = m / size + usize::from(rank < m % size);
                let first = rank * (m / size) + rank.min(m % size);
                self.particle_of.drain(..first);
                self.particle_of.truncate(local);
                (m, first, local)
            }
            Some(h) => {
                self.particle_of
                    .extend((0..h.owned as u32).filter(|&i| kind[i as usize] == Kind::Fluid));
                let (m, first) = h.number_rows(self.session, &self.particle_of, &mut self.row_of)?;
                (m, first, self.particle_of.len())
            }
        };
        if m == 0 {
            // `m` counts every rank's rows: every rank stops here together.
            return Err(crate::parallel::Collective::error(
                "the implicit viscous solve has no fluid particles",
            ));
        }
        let first = first as i32;
        let owned = first..first + local as i32;
        self.rows.iter_mut().for_each(Vec::clear);
        self.rows.resize(local, Vec::new());
        // Wall contributions to the right-hand side, per owned row and component.
        let mut known = vec![Vec3::zeros(); local];
        let mut diag = vec![1.0; local];
        for p in pairs.iter() {
            let (i, j) = (p.i as usize, p.j as usize);
            let l = ops.lap_radial(p.r());
            if l == 0.0 {
                continue;
            }
            for (a, b, lab) in [(i, j, l * ops.factor(j)), (j, i, l * ops.factor(i))] {
                let ra = self.row_of[a];
                if ra < 0 || !owned.contains(&ra) {
                    continue;
                }
                let k = (ra - first) as usize;
                diag[k] += nu_dt * lab;
                match self.row_of[b] {
                    rb if rb >= 0 => self.rows[k].push((rb, -nu_dt * lab)),
                    _ => known[k] += nu_dt * lab * u[b],
                }
            }
        }
        let (mut ptr, mut cols, mut vals) = (Vec::with_capacity(local + 1), Vec::new(), Vec::new());
        for (k, row) in self.rows.iter_mut().enumerate() {
            row.push((first + k as i32, diag[k]));
            row.sort_unstable_by_key(|&(c, _)| c);
            ptr.push(cols.len() as i32);
            for &(c, v) in row.iter() {
                cols.push(c);
                vals.push(v);
            }
        }
        ptr.push(cols.len() as i32);
        let mut a = Matrix::from_csr_values(self.session, ptr, cols, vals)?;
        a.set_symmetric(true)?;
        self.ksp.set_operators(&a)?;
        let mut b = a.create_vector()?;
        let mut x = b.duplicate()?;
        let mut total: Option<SolveStats> = None;
        for c in 0..dim {
            let owned_particle = |k: usize| self.particle_of[k] as usize;
            let rhs: Vec<f64> = (0..local).map(|k| u[owned_particle(k)][c] + known[k][c]).collect();
            let guess: Vec<f64> = (0..local).map(|k| u[owned_particle(k)][c]).collect();
            b.set_local(&rhs)?;
            x.set_local(&guess)?;
            let s = self
                .ksp
                .solve(&b, &mut x)
                .with_context(|| format!("the implicit viscous solve (component {c}) failed"))?;
            match halo {
                None => {
                    // Every particle's new velocity on every rank.
                    let all = x.gather_all()?;
                    for (i, &r) in self.row_of.iter().enumerate() {
                        if r >= 0 {
                            u[i][c] = all[r as usize];
                        }
                    }
                }
                Some(h) => {
                    let mine = x.to_local_vec()?;
                    let mut field: Vec<f64> = u.iter().map(|v| v[c]).collect();
                    for (k, &i) in self.particle_of.iter().enumerate() {
                        field[i as usize] = mine[k];
                    }
                    h.update(&mut field)?;
                    for (i, &r) in self.row_of.iter().enumerate() {
                        if r >= 0 {
                            u[i][c] = field[i];
                        }
                    }
                }
            }
            total = Some(match total {
                None => s,
                Some(mut t) => {
                    t.iterations += s.iterations;
                    t.setup_seconds += s.setup_seconds;
                    t.solve_seconds += s.solve_seconds;
                    t.residual_norm = t.residual_norm.max(s.residual_norm);
                    t
                }
            });
        }
        // Not needed past these solves: freed with `a`, not kept until the next step's.
        self.ksp.release_operators()?;
        Ok(total.expect("dim ≥ 1"))
    }

    /// "cg + hypre" after options.
    pub fn describe(&self) -> String {
        self.ksp.describe().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Method, MpsMethod};
    use crate::solver::Discretisation;

    /// C against the reference CSV, to its two decimals (±0.005, plus the
    /// half-unit of rounding: the CSV's values are truncated or rounded).
    #[test]
    fn explicit_limit_matches_the_reference_csv() {
        let csv = include_str!("../../cases/reference/explicit_viscosity_limit_C.csv");
        let mut rows = 0;
        for line in csv.lines().filter(|l| !l.starts_with('#')).skip(1) {
            let f: Vec<f64> = line.split(',').map(|x| x.trim().parse().unwrap()).collect();
            let dim = if f[0] == 2.0 { Dim::Two } else { Dim::Three };
            let method = Method::Mps(MpsMethod {
                re_laplacian: f[1],
                ..Default::default()
            });
            let l0 = 0.01;
            let disc = Discretisation::new(&method, dim, l0).unwrap();
            let lim = ExplicitLimit::new(disc.ops.as_ref(), dim, l0, 1.0);
            assert!(
                (lim.c - f[2]).abs() <= 0.01,
                "dim {} r_e {}: C = {} against {}",
                f[0],
                f[1],
                lim.c,
                f[2]
            );
            assert!((lim.dt - lim.c * l0 * l0).abs() < 1e-15);
            rows += 1;
        }
        assert_eq!(rows, 6);
    }
}
