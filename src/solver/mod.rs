//! The projection step (Chorin 1968; paper §2, eqs. 6–11), the same for MPS
//! and ISPH: only the pair coefficients of the operators differ.
//!
//! [`Projection::step`] is the whole step, top to bottom:
//!  1. advect, `r* = r^n + Δt u^n` (eq. 6), and find the neighbours at `r*`;
//!  2. number density `n*` where the scene needs it (free surface, density source);
//!  3. viscosity and body force, `u* = u^n + Δt (ν ∇²u + g)` (eq. 7): explicit
//!     within its computed stability limit (sub-stepped past it where the scene
//!     asks), or implicit `(I − Δt ν L) u* = u^n` in a second PETSc solve
//!     (`viscous`); Koshizuka's collision model where the scene has one;
//!  4. free-surface particles (`P = 0`), where the scene has a free surface;
//!  5. the pressure Poisson equation (eqs. 8, 12, 16 or 31) in PETSc;
//!  6. velocity correction, `u^{n+1} = u* − (Δt/ρ) ∇P` (eqs. 9, 13, 17);
//!  7. positions, `r^{n+1} = r^n + Δt u^{n+1}` (eq. 10) or Crank–Nicolson (eq. 11);
//!  8. particle shifting, walls, periodic wrap.

mod discretisation;
pub mod failure;
pub mod free_surface;
pub mod mirror;
mod pressure;
mod stages;
pub mod viscous;

pub use discretisation::Discretisation;
pub use failure::Failure;
pub use pressure::{PcHistory, PpeReport, PpeSource, PpeSystem, PressureSolver, ReusePolicy};
pub use stages::WallPlane;

use crate::geometry::{Domain, Vec3};
use crate::neighbours::CellList;
use crate::operators::{self, lsmps};
use crate::pair_list::{par_for_each, PairList, MIN_PARTICLES_PER_TASK};
use crate::parallel::Halo;
use crate::particles::{Kind, Particles};
use crate::petsc::{SceneOptions, Session};
use crate::scene::{
    Gradient, GradientCorrection, GravityForm, Positions, Scene, Setup, Source, ViscousLimit, WallModel, WallRows,
};
use crate::workspace::Workspace;
use anyhow::{bail, Context, Result};
use free_surface::SurfaceDetector;
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::time::Instant;
use viscous::{ExplicitLimit, ImplicitViscous};

/// Wall-clock seconds per stage, summed over the steps.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageTimes {
    pub neighbours: f64,
    /// The density ratio, and with a free surface the sums of its criteria
    /// (one pass over the pairs for both).
    pub density: f64,
    pub viscous: f64,
    /// The free surface's marks from those sums, the unknowns and the dry walls.
    pub free_surface: f64,
    pub ppe_assembly: f64,
    pub ppe_setup: f64,
    pub ppe_solve: f64,
    pub correction: f64,
    pub shifting: f64,
}

impl StageTimes {
    pub fn total(&self) -> f64 {
        self.neighbours
            + self.density
            + self.viscous
            + self.free_surface
            + self.ppe_assembly
            + self.ppe_setup
            + self.ppe_solve
            + self.correction
            + self.shifting
    }
}

/// How many times each optional stage ran: a scene computes only what it needs.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct StageRuns {
    pub density: usize,
    pub viscous: usize,
    pub body_force: usize,
    pub free_surface: usize,
    pub wall_velocities: usize,
    pub collisions: usize,
    pub shifting: usize,
    pub walls: usize,
}

/// What one step did.
#[derive(Clone, Debug)]
pub struct StepReport {
    pub dt: f64,
    pub ppe: PpeReport,
    pub free_surface_count: usize,
    /// Free-surface candidates the asymmetry test kept inside.
    pub surface_kept_inside: usize,
    pub wall_crossings: usize,
    /// Fluid particles (indices) that went through a wall this step (more
    /// than `l0` beyond the wall particles' line) before being put back.
    pub inside_wall: Vec<usize>,
    pub pairs: usize,
}

/// Which stages a scene runs (it computes only what it needs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stages {
    pub viscous: bool,
    pub body_force: bool,
    pub free_surface: bool,
    pub density: bool,
    pub walls: bool,
    pub shifting: bool,
    /// Renormalised (Randles & Libersky 1996) or least-squares (LSMPS) gradient and divergence.
    pub correction: bool,
    pub lsmps: bool,
}

/// Solver workspace: discretisation, neighbour search, PPE and scratch. The
/// particle state is passed in, never stored here.
pub struct Projection<'s> {
    session: &'s Session,
    pub scene: Scene,
    pub disc: Discretisation,
    pub stages: Stages,
    pub domain: Domain,
    pub body_force: Vec3,
    /// The part of the body force carried by the pressure: the PPE solves for
    /// the modified pressure `Π = P − ρ g·x` (zero where gravity is a force).
    pub gravity_in_pressure: Vec3,
    /// The rest of the body force, added to the velocity in stage 3.
    pub explicit_force: Vec3,
    pub walls: Vec<WallPlane>,
    /// Solid walls (obstacles) that fluid must not enter, as a region of shapes.
    solid: Vec<crate::scene::Shape>,
    pub times: StageTimes,
    pub runs: StageRuns,
    pub ppe: PressureSolver<'s>,
    /// The scene's `pressure.petsc_options`, in the options database while the solver lives.
    _scene_options: SceneOptions<'s>,
    /// The lattice spacing `l0`.
    pub l0: f64,
    /// The largest radius a stage reads neighbours within (the neighbour search's).
    pub search_radius: f64,
    /// The explicit viscous step's stability limit (explicit viscosity only).
    pub explicit_limit: Option<ExplicitLimit>,
    /// Explicit viscous sub-steps taken, summed over the steps.
    pub viscous_substeps: usize,
    /// KSP iterations of the implicit viscous solves, summed.
    pub viscous_iterations: usize,
    implicit: Option<ImplicitViscous<'s>>,
    cells: CellList,
    /// All pairs at `r*` within the largest radius.
    pairs: PairList,
    /// Walls are mirror images of the fluid (else wall particles are PPE rows).
    mirror_walls: bool,
    /// The images of mirror walls at `r*`.
    images: Vec<mirror::MirrorEntry>,
    /// `Π` of every particle, and its known values (free surface) for the PPE.
    pi: Vec<f64>,
    known: Vec<f64>,
    /// `r^n` and `u^n` of the step (eqs. 10, 11), unless the caller keeps
    /// them ([`Projection::step_after`]); `u^n` only where a stage reads it.
    x_old: Vec<Vec3>,
    u_old: Vec<Vec3>,
    ratio: Vec<f64>,
    /// `n^n/n0` of the last step (Kondo & Koshizuka's source).
    ratio_prev: Vec<f64>,
    /// `(1/n0) Dn/Dt` (the HS and ECS sources).
    rate: Vec<f64>,
    /// Free-surface detection, in scenes with a free surface.
    surface: Option<SurfaceDetector>,
    source: Vec<f64>,
    /// A free-surface particle within the search radius (or the particle
    /// itself on it): the surface band, left out of the density relaxation.
    near_surface: Vec<bool>,
    /// The cell list's fluid slots counted (`CellList::count_marked_slots`):
    /// the wall stages' queries for the fluid pass over dry cells.
    fluid_slots: Vec<u32>,
    unknown: Vec<bool>,
    /// The stages' scratch, one stage at a time: the free surface's sums,
    /// `∇·u*` (with the renormalised divergence's tensors), the PPE's row
    /// sums, the correction's `∇P` (with the free surface's moment matrices
    /// and the symmetric form's masses and densities), shifting's `(∇C, near
    /// the surface)`, `δr` and `(δr·∇)u`, the explicit viscous `∇²u`.
    work: Workspace,
    pmin: Vec<f64>,
    /// `M_i⁻¹` of the renormalised operators, where the scene asks for them.
    corr: Vec<Matrix3<f64>>,
    /// LSMPS gradient rows and accumulators, where the scene asks for them.
    ls_rows: Vec<Option<lsmps::GradientRows>>,
    ls_acc: Vec<nalgebra::SVector<f64, 5>>,
    ls_acc2: Vec<(nalgebra::SVector<f64, 5>, nalgebra::SVector<f64, 5>)>,
}

impl<'s> Projection<'s> {
    pub fn new(session: &'s Session, scene: &Scene, setup: &Setup) -> Result<Projection<'s>> {
        let l0 = scene.spacing;
        let disc = Discretisation::new(&scene.method, setup.dim, l0)?;
        let surface = scene.has_free_surface().then(|| {
            SurfaceDetector::new(
                disc.shape.clone(),
                &scene.free_surface.clone().unwrap_or_default(),
                setup.dim,
                l0,
            )
        });
        // Gravity in the pressure (Π = P − ρ g·x) needs a potential: not along a periodic axis.
        let along_periodic = (0..3).any(|k| setup.domain.periodic[k] && setup.gravity[k] != 0.0);
        let gravity_in_pressure = if scene.pressure.gravity == GravityForm::Pressure && !along_periodic {
            setup.gravity
        } else {
            Vec3::zeros()
        };
        let explicit_force = setup.body_force - gravity_in_pressure;
        let stages = Stages {
            viscous: scene.fluid.viscosity > 0.0,
            body_force: explicit_force.norm() > 0.0,
            free_surface: scene.has_free_surface(),
            // With a free surface, the density's pass also sums its criteria.
            density: scene.has_free_surface() || scene.pressure.source != Source::Divergence,
            walls: setup.has_walls,
            shifting: scene.shifting.is_some(),
            correction: scene.gradient_correction() != GradientCorrection::None,
            lsmps: scene.gradient_correction() == GradientCorrection::Lsmps,
        };
        let symmetric = true; // uniform volumes: L_ij = L_ji, and slaved pairs are added to both rows

        // The scene's solver options go into the options database for the
        // run (taken out with the solver: the next scene in the process does
        // not read them), before mpsph's defaults, which then skip them.
        let scene_options = scene
            .pressure
            .petsc_option_pairs()
            .map_err(|e| anyhow::anyhow!("pressure.petsc_options: {e}"))?;
        let scene_options = session.scene_options(&scene_options)?;
        let ppe = PressureSolver::new(
            session,
            symmetric,
            setup.dim.d() == 3,
            scene.pressure.rtol,
            ReusePolicy::default(),
        )?;
        let search = disc.radius.max(surface.as_ref().map_or(0.0, |s| s.radius));
        let cells = CellList::new(&setup.domain, search)?;
        let mirror_walls = setup.has_walls && scene.pressure.walls == WallModel::Mirror;
        let nu = scene.fluid.viscosity;
        let implicit = stages.viscous && scene.fluid.implicit_viscosity;
        let explicit_limit =
            (stages.viscous && !implicit).then(|| ExplicitLimit::new(disc.ops.as_ref(), setup.dim, l0, nu));
        if let (Some(lim), Some(dt)) = (explicit_limit, scene.time.dt) {
            if dt > lim.dt && scene.time.viscous_limit == ViscousLimit::Refuse {
                bail!(
                    "`time.dt` = {} s exceeds the explicit viscous stability limit C l0²/ν = {:.4e} s \
                     (C = {:.4} from λ_max of the Laplacian on the lattice, l0 = {l0} m, ν = {nu} m²/s): \
                     give time.dt ≤ {:.4e}, `time.viscous_limit = \"substep\"`, or `fluid.implicit_viscosity = true`",
                    crate::scene::Shown(dt),
                    lim.dt,
                    lim.c,
                    lim.dt
                );
            }
        }
        let implicit = if implicit {
            Some(ImplicitViscous::new(session, setup.dim.d() == 3)?)
        } else {
            None
        };
        // An unknown solver or preconditioner type, or a bad value, is an
        // error now, before a run makes or clears its output folder.
        ppe.check_options().context("the PETSc options of the pressure solve")?;
        if let Some(v) = &implicit {
            v.check_options()
                .context("the PETSc options of the viscous solve (prefix viscous_)")?;
        }
        Ok(Projection {
            session,
            explicit_limit,
            viscous_substeps: 0,
            viscous_iterations: 0,
            implicit,
            scene: scene.clone(),
            disc,
            stages,
            domain: setup.domain.clone(),
            body_force: setup.body_force,
            gravity_in_pressure,
            explicit_force,
            walls: setup.walls.clone(),
            solid: setup.solid.clone(),
            times: StageTimes::default(),
            runs: StageRuns::default(),
            ppe,
            _scene_options: scene_options,
            l0,
            search_radius: search,
            cells,
            pairs: PairList::default(),
            mirror_walls,
            images: Vec::new(),
            pi: Vec::new(),
            known: Vec::new(),
            x_old: Vec::new(),
            u_old: Vec::new(),
            ratio: Vec::new(),
            ratio_prev: Vec::new(),
            rate: Vec::new(),
            surface,
            source: Vec::new(),
            near_surface: Vec::new(),
            fluid_slots: Vec::new(),
            unknown: Vec::new(),
            work: Workspace::default(),
            pmin: Vec::new(),
            corr: Vec::new(),
            ls_rows: Vec::new(),
            ls_acc: Vec::new(),
            ls_acc2: Vec::new(),
        })
    }

    /// The order of the cells that the particles at `x` lie in, as the
    /// neighbour search's counting sort finds it (rows along the last axis,
    /// a cell's particles in their current order): the new particle `k` is
    /// the old `order[k]` ([`Particles::permute`]). Neighbours then lie close
    /// in memory, which a long, mixing run loses from the lattice's order.
    pub fn cell_order(&mut self, x: &[Vec3]) -> Result<Vec<usize>> {
        self.cells.rebuild(x)?;
        Ok(self.cells.order().iter().map(|&a| a as usize).collect())
    }

    /// The next time step from the Courant and viscous limits (or the fixed one).
    pub fn time_step(&self, state: &Particles) -> f64 {
        let t = &self.scene.time;
        if let Some(dt) = t.dt {
            return dt;
        }
        let u_max = self.global_max_speed(state, state.len());
        // At rest, let gravity set the velocity scale: u ~ sqrt(g l0).
        let u_scale = u_max.max((self.body_force.norm() * self.l0).sqrt());
        // The implicit viscous stage has no limit; the explicit one is capped
        // at its stability limit unless the scene says to ignore it.
        let nu = if self.implicit.is_some() {
            0.0
        } else {
            self.scene.fluid.viscosity
        };
        let dt = stages::time_step(t.courant, t.diffusion, self.l0, u_scale, nu, t.dt_max);
        match self.explicit_limit {
            Some(lim) if t.viscous_limit != ViscousLimit::Ignore => dt.min(lim.dt),
            _ => dt,
        }
    }

    fn resize(&mut self, n: usize) {
        for v in [&mut self.ratio, &mut self.source] {
            v.resize(n, 0.0);
        }
        // The arrays of one source or one gradient only, where the scene uses it.
        let pc = &self.scene.pressure;
        for (v, used) in [
            (&mut self.ratio_prev, pc.source == Source::KondoKoshizuka),
            (&mut self.rate, matches!(pc.source, Source::Hs | Source::Ecs)),
            (&mut self.pmin, matches!(pc.gradient, Gradient::Pmin | Gradient::Cmps)),
        ] {
            if used {
                v.resize(n, 0.0);
            } else {
                *v = Vec::new();
            }
        }
        self.unknown.resize(n, false);
        if self.stages.correction {
            self.corr.resize(n, Matrix3::identity());
        }
        if self.stages.lsmps {
            self.ls_rows.resize(n, None);
            self.ls_acc.resize(n, nalgebra::SVector::zeros());
            self.ls_acc2
                .resize(n, (nalgebra::SVector::zeros(), nalgebra::SVector::zeros()));
        }
    }

    /// How far inside a wall's particle line a fluid particle's centre is
    /// kept. A mirror wall has no pressure force on a particle near it (its
    /// images make ∂Π/∂n = 0 there): a particle centre is kept l0/2 from the
    /// boundary (l0 inside the wall particles' line), a particle's
    /// half-width, where its image is a spacing away.
    fn wall_margin(&self) -> f64 {
        if self.mirror_walls {
            self.l0
        } else {
            0.0
        }
    }

    /// The largest fluid speed of the first `owned` particles of `state`, over every rank.
    fn global_max_speed(&self, state: &Particles, owned: usize) -> f64 {
        let mut u = [fluid_speed_max(&state.u[..owned], &state.kind[..owned])];
        if self.session.size() > 1 {
            // A failed reduction is an MPI failure: NaN makes the step fail loudly.
            if self.session.allreduce_max(&mut u).is_err() {
                return f64::NAN;
            }
        }
        u[0]
    }

    /// Frees what the steps keep for the next one: the pairs, the PPE's
    /// spare arrays and its rows' record, the stages' scratch, `r^n` and
    /// `u^n`. For a run after its last step, before it gathers its particles
    /// and reports; a later step allocates them again, with the same result.
    pub fn release_buffers(&mut self) {
        self.pairs = PairList::default();
        self.work.release();
        self.x_old = Vec::new();
        self.u_old = Vec::new();
        self.fluid_slots = Vec::new();
        self.ppe.release_buffers();
    }

    /// One projection step of length `dt`. On error the state may be half
    /// updated: the caller keeps the last good state.
    pub fn step(&mut self, state: &mut Particles, dt: f64) -> Result<StepReport> {
        self.step_on(state, dt, None)
    }

    /// As [`Projection::step`], reading `r^n` and `u^n` from `before`, a copy
    /// of `state` as it is on entry that the caller keeps anyway (a run's last
    /// good state): the step keeps no copy of its own (48 bytes a particle).
    pub fn step_after(&mut self, before: &Particles, state: &mut Particles, dt: f64) -> Result<StepReport> {
        anyhow::ensure!(
            before.len() == state.len(),
            "Projection::step_after: the state before the step has {} particles, the state {}",
            before.len(),
            state.len()
        );
        // Bit for bit (a NaN equals itself here).
        let same = |a: &[Vec3], b: &[Vec3]| {
            a.iter()
                .zip(b)
                .all(|(p, q)| p.iter().zip(q.iter()).all(|(x, y)| x.to_bits() == y.to_bits()))
        };
        debug_assert!(same(&before.x, &state.x) && same(&before.u, &state.u));
        self.step_with(state, dt, None, Some(before))
    }

    /// One step of the particles divided among ranks: `state` holds this
    /// rank's particles and then `halo`'s (see `crate::parallel`); the owned
    /// ones come out right, the halo's are dropped after.
    pub fn step_on(&mut self, state: &mut Particles, dt: f64, halo: Option<&Halo<'_>>) -> Result<StepReport> {
        self.step_with(state, dt, halo, None)
    }

    /// The step, `r^n, u^n` read from `before` if given, else copied first.
    fn step_with(
        &mut self,
        state: &mut Particles,
        dt: f64,
        halo: Option<&Halo<'_>>,
        before: Option<&Particles>,
    ) -> Result<StepReport> {
        let n = state.len();
        let owned = halo.map_or(n, |h| h.owned);
        self.resize(n);
        let d = self.domain.dim.d();
        let rho = self.scene.fluid.density;

        // 1. Advect (eq. 6): r* = r^n + Δt u^n; neighbours at r*.
        let t = Instant::now();
        let cn = self.scene.time.positions == Positions::CrankNicolson;
        let wall_velocities = self.stages.viscous && self.stages.walls;
        if before.is_none() {
            self.x_old.clone_from(&state.x);
            if cn || wall_velocities {
                self.u_old.clone_from(&state.u);
            }
        }
        {
            let (u, kind) = (&state.u, &state.kind);
            par_for_each(&mut state.x, |i, x| {
                if kind[i] == Kind::Fluid {
                    *x += dt * u[i];
                }
            });
        }
        stages::wrap_periodic(&self.domain, &mut state.x);
        let kind = &state.kind;
        if self.stages.walls {
            // The pressure's pairs lead each strip of the list. Mirror walls:
            // fluid pairs (walls are the fluid's images). Wall rows: no dummies.
            // No pair of two dummies: no stage reads a dummy's own sums.
            let mirror = self.mirror_walls;
            let lead = |i: usize| {
                if mirror {
                    kind[i] == Kind::Fluid
                } else {
                    kind[i] != Kind::Dummy
                }
            };
            let dummy = |i: usize| kind[i] == Kind::Dummy;
            self.cells.pair_list_leading(&state.x, &mut self.pairs, lead, dummy)?;
            if mirror {
                let r = self.disc.ops.radius();
                mirror::entries(
                    &self.cells,
                    &self.walls,
                    self.l0,
                    r,
                    &state.kind,
                    &state.x,
                    &mut self.images,
                );
            }
        } else {
            self.cells.pair_list(&state.x, &mut self.pairs)?;
        }
        if wall_velocities || self.mirror_walls {
            let kind = &state.kind;
            self.cells
                .count_marked_slots(|j| kind[j] == Kind::Fluid, &mut self.fluid_slots);
        }
        if self.stages.correction || self.stages.lsmps {
            let ppairs = self.pairs.leading();
            if self.stages.correction {
                operators::correction_matrices(ppairs, self.disc.ops.as_ref(), self.domain.dim, &mut self.corr);
            }
            if self.stages.lsmps {
                lsmps::lsmps_rows(ppairs, self.disc.ops.as_ref(), &mut self.ls_rows);
            }
        }
        self.times.neighbours += t.elapsed().as_secs_f64();

        // 2. Number density n* (eq. 33) or SPH density (eq. 35), where needed;
        // with a free surface, its criteria summed in the same pass (stage 4
        // reads them; nothing before it reads the particles' marks).
        let t = Instant::now();
        let mut surface = None;
        if self.stages.density {
            self.runs.density += 1;
            match self.surface.as_ref() {
                Some(det) => {
                    let (kind, term) = ((&state.kind[..], owned), self.disc.density_term());
                    let (out, work) = (&mut state.free_surface, &mut self.work);
                    surface =
                        Some(det.detect_with_density(self.pairs.all(), kind, out, work, (&term, &mut self.ratio)));
                }
                None => self.disc.density_ratio(self.pairs.all(), &mut self.ratio),
            }
        } else {
            self.ratio.fill(1.0);
        }
        self.times.density += t.elapsed().as_secs_f64();

        // 3. Viscosity and body force (eq. 7): u* = u^n + Δt (ν ∇²u + g), explicit or implicit.
        let t = Instant::now();
        if wall_velocities {
            self.runs.wall_velocities += 1;
            let (cells, fluid, kind, x, u_old, re) = (
                &self.cells,
                &self.fluid_slots[..],
                &state.kind,
                &state.x,
                before.map_or(&self.u_old[..], |b| &b.u[..]),
                self.disc.density_radius,
            );
            stages::mirror_wall_velocities(&self.walls, self.l0, kind, x, &mut state.u, |point| {
                // Shepard average of the fluid velocities near the point, weight (1 − r/r_e)².
                let (mut sw, mut su) = (0.0, Vec3::zeros());
                cells.for_each_near_marked(point, fluid, |j, _, r| {
                    if kind[j] == Kind::Fluid && r < re {
                        let w = (1.0 - r / re).powi(2);
                        sw += w;
                        su += w * u_old[j];
                    }
                });
                (sw > 0.0).then(|| su / sw)
            });
        }
        // Explicit: u* = u^n + Δt ν ∇²u^n + Δt g. Implicit (backward Euler of
        // du/dt = ν∇²u + g): the body force first, then (I − Δt ν L) u* = u^n + Δt g.
        let implicit = self.implicit.is_some();
        if self.stages.viscous && !implicit {
            self.runs.viscous += 1;
            self.viscous(state, dt, halo)?;
        }
        if self.stages.body_force {
            self.runs.body_force += 1;
            let (kind, f) = (&state.kind, dt * self.explicit_force);
            par_for_each(&mut state.u, |i, u| {
                if kind[i] == Kind::Fluid {
                    *u += f;
                }
            });
        }
        if self.stages.viscous && implicit {
            self.runs.viscous += 1;
            self.viscous(state, dt, halo)?;
        }
        if self.stages.viscous && self.stages.walls {
            // Walls are fixed: their mirrored velocities served the viscous term only.
            let kind = &state.kind;
            par_for_each(&mut state.u, |i, u| {
                if kind[i] != Kind::Fluid {
                    *u = Vec3::zeros();
                }
            });
        }
        // Koshizuka's collision model, where the scene asks for it.
        if let Some(c) = &self.scene.collision {
            self.runs.collisions += 1;
            stages::collisions(
                self.pairs.all(),
                (&state.id, &state.kind),
                &mut state.u,
                c.distance * self.l0,
                c.restitution,
            );
        }
        self.times.viscous += t.elapsed().as_secs_f64();

        // 4. Free surface: P = 0 where n* < β n0 (only scenes with a free surface).
        let t = Instant::now();
        // The marks and counts came from the density's pass (stage 2).
        debug_assert_eq!(surface.is_some(), self.surface.is_some());
        self.runs.free_surface += usize::from(self.surface.is_some());
        let surface = surface.unwrap_or_default();
        // The unknowns: fluid and wall particles off the free surface; with
        // mirror walls the wall particles are images of the fluid, not unknowns.
        let walls_have_rows = !self.mirror_walls;
        let (kind, fs) = (&state.kind, &state.free_surface);
        par_for_each(&mut self.unknown, |i, u| {
            let k = kind[i];
            *u = (k == Kind::Fluid || (k == Kind::Wall && walls_have_rows)) && !fs[i];
        });
        if !self.mirror_walls
            && self.stages.walls
            && self.stages.free_surface
            && self.gravity_in_pressure != Vec3::zeros()
        {
            // A dry wall (a free-surface wall particle, above the water) is air to
            // the pressure when gravity is in it: `Π = P − ρ g·x` is not 0 there.
            let (fs, kind) = (&state.free_surface, &state.kind);
            let dry = |i: u32| kind[i as usize] != Kind::Fluid && fs[i as usize];
            self.pairs.demote(|i, j| dry(i) || dry(j));
        }
        self.times.free_surface += t.elapsed().as_secs_f64();

        // 5. The PPE: ⟨∇²P⟩ = s (eqs. 8, 31), in PETSc.
        let t = Instant::now();
        let ppairs = self.pairs.leading();
        let pc = &self.scene.pressure;
        let needs_div = matches!(pc.source, Source::Divergence | Source::Mixed);
        // The plain ∇·u* is summed in the PPE's fill pass (`PpeSource::Divergence`:
        // one pass over the pairs for both); the renormalised one (and LSMPS's)
        // in passes of their own, here, into the source's array.
        let fused = needs_div && !self.stages.correction;
        if needs_div && self.stages.correction {
            let (tensor, [div]) = self.work.lend_two((n, Matrix3::zeros()), ([n], 0.0));
            let (c, t) = (&self.corr, tensor);
            operators::corrected_divergence(ppairs, &state.u, (self.disc.ops.as_ref(), self.domain.dim), c, t, div);
            if self.stages.lsmps {
                let (r, a) = (&self.ls_rows, &mut self.ls_acc2);
                lsmps::lsmps_divergence(ppairs, &state.u, self.disc.ops.as_ref(), r, a, div);
            }
            self.source.copy_from_slice(div);
        }
        if matches!(pc.source, Source::Hs | Source::Ecs) {
            self.disc.density_rate(self.pairs.all(), &state.u, &mut self.rate);
        }
        if pc.source == Source::KondoKoshizuka {
            // n^n/n0 of the last step (the start has none: its own n*).
            self.ratio_prev.copy_from_slice(&self.ratio);
            for i in 0..n {
                if state.n[i] > 0.0 {
                    self.ratio_prev[i] = state.n[i];
                }
            }
        }
        let relaxation = pc.density_relaxation_time.filter(|_| self.stages.density);
        if relaxation.is_some() {
            // Off the surface band: there `n* < n0` from the surface alone.
            let fs = &state.free_surface;
            self.near_surface.clear();
            self.near_surface.extend_from_slice(fs);
            // Only a pair with a free-surface particle changes a flag.
            self.pairs.all().for_each_key_where(
                |i, j| fs[i as usize] || fs[j as usize],
                &mut self.near_surface,
                (false, |a, b| *a |= b),
                |i, j, ni, nj| {
                    *ni |= fs[j as usize];
                    *nj |= fs[i as usize];
                },
            );
        }
        // A wall particle's row, with its dummies', is the balance over the
        // wall's own cells: no fluid there, no source. Its pressure is then
        // the harmonic extension of the fluid's, a wall with ∂Π/∂n ≈ 0.
        let walls_without_source = !self.mirror_walls && pc.wall_rows == WallRows::Neumann;
        // Compressibility (Ikeda et al. 2001): ∇²P − (ρ α / Δt²) P = s, in Π:
        // ∇²Π − c Π = s + c ρ g·x.
        let mut diag = rho * pc.compressibility / (dt * dt);
        if pc.source == Source::KondoKoshizuka {
            // Water's own compressibility 1/(ρ c²) (Kondo & Koshizuka 2011).
            let c = self.scene.fluid.sound_speed;
            diag += 1.0 / (c * c * dt * dt);
        }
        // Π = P − ρ g·x: the known values (P = 0 at the free surface) and the guess.
        let g = self.gravity_in_pressure;
        self.pi.resize(n, 0.0);
        self.known.resize(n, 0.0);
        let (x, p) = (&state.x, &state.p);
        (&mut self.known[..], &mut self.pi[..])
            .into_par_iter()
            .with_min_len(MIN_PARTICLES_PER_TASK)
            .enumerate()
            .for_each(|(i, (known, pi))| {
                let hydro = rho * g.dot(&x[i]);
                *known = -hydro;
                *pi = p[i] - hydro;
            });
        // The source from ∇·u* (in `src` where the source reads it).
        let fields = stages::SourceFields {
            ratio: &self.ratio,
            ratio_prev: &self.ratio_prev,
            rate: &self.rate,
        };
        let (kind, near) = (&state.kind[..], &self.near_surface[..]);
        let mut finish = |src: &mut [f64]| {
            stages::pressure_source(pc, rho, dt, &fields, src);
            if let Some(tau) = relaxation {
                stages::relax_density(rho, dt, tau, (kind, near), fields.ratio, src);
            }
            if walls_without_source {
                for (s, k) in src.iter_mut().zip(kind) {
                    if *k != Kind::Fluid {
                        *s = 0.0;
                    }
                }
            }
            if diag > 0.0 {
                par_for_each(src, |i, s| *s += diag * (rho * g.dot(&x[i])));
            }
        };
        let source = if fused {
            PpeSource::Divergence {
                u: &state.u,
                out: &mut self.source,
                finish: &mut finish,
            }
        } else {
            finish(&mut self.source);
            PpeSource::Given(&self.source)
        };
        self.times.ppe_assembly += t.elapsed().as_secs_f64();
        let ppe = self.ppe.solve(
            PpeSystem {
                pairs: ppairs,
                mirror: mirror::Images::new(&self.images, &self.cells, &self.walls, self.l0, &state.x),
                unknown: &self.unknown,
                known: &self.known,
                source,
                diag,
                ids: &state.id,
                halo,
                work: &mut self.work,
            },
            self.disc.ops.as_ref(),
            &mut self.pi,
        )?;
        self.times.ppe_assembly += ppe.assembly_seconds;
        // The stages until the next solve lend their scratch from the
        // matrix's values array, idle until then (issue 10).
        if let Some(idle) = self.ppe.lend_idle_values() {
            self.work.adopt(idle);
        }
        self.times.ppe_setup += ppe.stats.setup_seconds;
        self.times.ppe_solve += ppe.stats.solve_seconds;

        // 6. Velocity correction (eq. 9): u^{n+1} = u* − (Δt/ρ) ∇P.
        let t = Instant::now();
        // P = Π + ρ g·x everywhere (dummies: their wall particle's Π, extrapolated hydrostatically).
        let (x, clamp) = (&state.x, pc.clamp_negative);
        (&mut self.pi[..], &mut state.p[..])
            .into_par_iter()
            .with_min_len(MIN_PARTICLES_PER_TASK)
            .enumerate()
            .for_each(|(i, (pi, p))| {
                let hydro = rho * g.dot(&x[i]);
                // A comparison, not `max`: a NaN stays NaN for the failure check.
                if clamp && *pi < -hydro {
                    *pi = -hydro;
                }
                *p = *pi + hydro;
            });
        let ops = self.disc.ops.as_ref();
        if self.mirror_walls {
            // A wall particle shows the pressure of the fluid at its mirror image
            // (nearest fluid particle within l0), hydrostatically carried over.
            // Equally near (to round-off): the lower id, whatever the numbering.
            let (cells, kind, x, walls, l0, pi) = (&self.cells, &state.kind, &state.x, &self.walls, self.l0, &self.pi);
            let (id, fluid) = (&state.id, &self.fluid_slots[..]);
            par_for_each(&mut state.p, |i, p| {
                if kind[i] != Kind::Fluid {
                    let m = stages::mirror_point(walls, l0, &x[i]);
                    // Within l0, a lattice neighbour's distance excluded
                    // whatever the round-off (at rest the mirror point is a
                    // lattice site: a fluid particle is at 0 or at ≥ l0).
                    let mut best: (f64, Option<usize>) = ((1.0 - 1e-6) * l0, None);
                    let tie = 1e-9 * l0;
                    cells.for_each_near_marked(&m, fluid, |j, _, r| {
                        let nearer = match best.1 {
                            None => r < best.0,
                            Some(b) => r < best.0 - tie || (r <= best.0 + tie && id[j] < id[b]),
                        };
                        if kind[j] == Kind::Fluid && nearer {
                            best = (r, Some(j));
                        }
                    });
                    *p = best.1.map_or(0.0, |j| pi[j] + rho * g.dot(&x[i]));
                }
            });
        }
        // ∇P of the correction, in the stages' scratch.
        // (With the symmetric form, also its masses and densities.)
        let m = if pc.gradient == Gradient::Symmetric { n } else { 0 };
        // (And, at a free surface, the moment matrices.)
        let g_pi = self.gravity_in_pressure;
        let moments = self.stages.free_surface && (pc.surface_correction || g_pi != Vec3::zeros());
        let nt = if moments { n } else { 0 };
        // (And shifting's scratch, stage 8: its ∇C over every pair takes the
        // same G_ij as the plain gradient of Π over the leading ones, in one
        // pass; the workspace is out of `self` until shifting is done.)
        let shifting = self.scene.shifting.is_some();
        let ns = if shifting { n } else { 0 };
        let mut work = std::mem::take(&mut self.work);
        let (pass, tensor, masses, [grad, shift, du]) = work.lend_four(
            (ns, (Vec3::zeros(), Vec3::zeros(), false)),
            (nt, Matrix3::zeros()),
            (2 * m, 0.0),
            ([n, ns, ns], Vec3::zeros()),
        );
        let (mass, dens) = masses.split_at_mut(m);
        let fs = self.stages.free_surface.then_some(&state.free_surface[..]);
        let images = mirror::Images::new(&self.images, &self.cells, &self.walls, self.l0, &state.x);
        match pc.gradient {
            Gradient::Pmin | Gradient::Difference => {
                if shifting {
                    stages::shift_pass(self.pairs.all(), ops, &state.kind, fs, Some(&self.pi), pass);
                    let pass = &*pass;
                    par_for_each(grad, |i, g| *g = pass[i].0);
                } else {
                    operators::gradient(ppairs, &self.pi, ops, grad);
                }
                images.add_gradient(&self.pi, ops, grad);
                if pc.gradient == Gradient::Pmin {
                    // Koshizuka's repulsion relative to the least pressure P (not Π)
                    // nearby: P = 0 at the surface, where Π varies with height.
                    operators::local_minimum(ppairs, &state.p, ops.grad_radius(), &mut self.pmin);
                    images.min_over_images(&state.p, ops.grad_radius(), &mut self.pmin);
                    operators::add_pmin_term(ppairs, &state.p, ops, &self.pmin, grad);
                    images.add_pmin_term(&state.p, ops, &self.pmin, grad);
                }
            }
            Gradient::Cmps => {
                operators::local_minimum(ppairs, &self.pi, ops.grad_radius(), &mut self.pmin);
                images.min_over_images(&self.pi, ops.grad_radius(), &mut self.pmin);
                operators::cmps_gradient(ppairs, &self.pi, ops, &self.pmin, grad);
                images.add_cmps_gradient(&self.pi, ops, &self.pmin, grad);
            }
            Gradient::Symmetric => {
                // Monaghan's form with ρ_i = ρ0 n_i/n0 and m = ρ0 V0.
                mass.fill(rho * self.l0.powi(d as i32));
                for (c, r) in dens.iter_mut().zip(&self.ratio) {
                    *c = rho * r;
                }
                let (mass, dens) = (&*mass, &*dens);
                operators::symmetric_gradient(ppairs, &self.pi, mass, dens, self.disc.ops.as_ref(), grad)
            }
        }
        if shifting && !matches!(pc.gradient, Gradient::Pmin | Gradient::Difference) {
            stages::shift_pass(self.pairs.all(), ops, &state.kind, fs, None, pass);
        }
        if self.stages.correction && pc.gradient != Gradient::Symmetric {
            let corr = &self.corr;
            par_for_each(grad, |i, g| *g = corr[i] * *g);
            if self.stages.lsmps && pc.gradient == Gradient::Difference {
                let (r, a) = (&self.ls_rows, &mut self.ls_acc);
                lsmps::lsmps_gradient(ppairs, &self.pi, self.disc.ops.as_ref(), r, a, grad);
            }
        }
        if moments {
            // At a free-surface particle part of the support is missing. With the
            // moment matrix M of its pairs and images, the plain gradient of a
            // linear field is M times the gradient: renormalise by M⁻¹ (bounded:
            // eigenvalues of M kept ≥ 1/4), and give back the part of gravity
            // that the discrete gradient of ρ g·x (M g) leaves out, (I − M̃⁻¹M) g.
            // Then a = −M̃⁻¹ ∇P/ρ + g: exact at rest and in free fall, and a lone
            // drop (M = 0) falls with g.
            // M_i where it is read: at the free surface's fluid particles only.
            let (surface, kind) = (&state.free_surface, &state.kind);
            let at = |i: usize| surface[i] && kind[i] == Kind::Fluid;
            operators::moment_matrices_at(ppairs, ops, self.domain.dim, at, tensor);
            images.add_moment(ops, tensor);
            let (dim, tensor) = (self.domain.dim, &*tensor);
            par_for_each(grad, |i, g| {
                if at(i) {
                    let inv = if pc.surface_correction {
                        operators::bounded_inverse(&tensor[i], dim, 0.25)
                    } else {
                        Matrix3::identity()
                    };
                    let mut m = tensor[i];
                    if dim == crate::geometry::Dim::Two {
                        m[(2, 2)] = 1.0;
                    }
                    let missing = (Matrix3::identity() - inv * m) * g_pi;
                    *g = inv * *g - rho * missing;
                }
            });
        }
        // 7. Positions: eq. (10) r^{n+1} = r^n + Δt u^{n+1}, or eq. (11).
        let (kind, grad) = (&state.kind, &*grad);
        let (x_old, u_old) = before.map_or((&self.x_old[..], &self.u_old[..]), |b| (&b.x[..], &b.u[..]));
        (&mut state.u[..], &mut state.x[..])
            .into_par_iter()
            .with_min_len(MIN_PARTICLES_PER_TASK)
            .enumerate()
            .for_each(|(i, (u, x))| {
                if kind[i] == Kind::Fluid {
                    *u -= (dt / rho) * grad[i];
                    let v = if cn { 0.5 * (*u + u_old[i]) } else { *u };
                    *x = x_old[i] + dt * v;
                }
            });
        state.n.copy_from_slice(&self.ratio);
        self.times.correction += t.elapsed().as_secs_f64();

        // 8. Shifting (Xu et al. 2009; Lind et al. 2012), walls, periodic wrap.
        let t = Instant::now();
        if let Some(sh) = &self.scene.shifting {
            self.runs.shifting += 1;
            let u_max = self.global_max_speed(state, owned);
            let re = self.disc.radius;
            let dcoef = sh.coefficient * re * u_max * dt;
            let size = stages::ShiftSize {
                d: dcoef,
                max: 0.2 * self.l0,
            };
            stages::shifting(&state.kind, fs, size, pass, shift);
            if sh.limit_at_walls && self.stages.walls {
                let (kind, x) = (&state.kind[..owned], &state.x[..owned]);
                stages::limit_shift_at_walls(&self.walls, kind, x, self.wall_margin(), &mut shift[..owned]);
            }
            // The positions first: δr is then free to hold what the velocity
            // correction contracts with (the list keeps its own positions).
            let kind = &state.kind;
            par_for_each(&mut state.x, |i, x| {
                if kind[i] == Kind::Fluid {
                    *x += shift[i];
                }
            });
            if self.stages.correction {
                // With renormalisation, (δr·∇)u = (M⁻ᵀ δr)·(plain gradient of u).
                let corr = &self.corr;
                par_for_each(shift, |i, dr| *dr = corr[i].transpose() * *dr);
            }
            stages::shift_velocity(ppairs, self.disc.ops.as_ref(), d, (&state.u, shift), du);
            let du = &*du;
            par_for_each(&mut state.u, |i, u| {
                if kind[i] == Kind::Fluid {
                    *u += du[i];
                }
            });
        }
        self.work = work;
        let mut inside_wall = Vec::new();
        let wall_crossings = if self.stages.walls {
            self.runs.walls += 1;
            // The owned particles only: the halo's are their owners' to move.
            let margin = self.wall_margin();
            let (kind, x, u) = (&state.kind[..owned], &mut state.x[..owned], &mut state.u[..owned]);
            stages::enforce_walls(
                &self.walls,
                kind,
                (&mut *x, &mut *u),
                margin,
                self.l0 + margin,
                &mut inside_wall,
            ) + stages::enforce_solid(
                &self.solid,
                self.domain.dim.d(),
                kind,
                (x, u),
                self.l0,
                &mut inside_wall,
            )
        } else {
            0
        };
        stages::wrap_periodic(&self.domain, &mut state.x);
        self.times.shifting += t.elapsed().as_secs_f64();

        Ok(StepReport {
            dt,
            free_surface_count: state.free_surface[..owned].iter().filter(|&&f| f).count(),
            surface_kept_inside: surface.kept_inside,
            ppe,
            wall_crossings,
            inside_wall,
            pairs: self.pairs.len(),
        })
    }

    /// Stage 3's viscous part, `u* = u^n + Δt ν ∇²u` (eq. 7): implicit, or
    /// explicit in `m` equal sub-steps (`m = 1` within the stability limit).
    fn viscous(&mut self, state: &mut Particles, dt: f64, halo: Option<&Halo<'_>>) -> Result<()> {
        let (n, d, nu) = (state.len(), self.domain.dim.d(), self.scene.fluid.viscosity);
        if let Some(imp) = self.implicit.as_mut() {
            let s = imp.solve(
                self.pairs.all(),
                self.disc.ops.as_ref(),
                &state.kind,
                (d, nu * dt),
                &mut state.u,
                halo,
            )?;
            self.viscous_iterations += s.iterations;
            return Ok(());
        }
        let m = match self.explicit_limit {
            Some(lim) if self.scene.time.viscous_limit == ViscousLimit::Substep && dt > lim.dt => {
                (dt / lim.dt).ceil() as usize
            }
            _ => 1,
        };
        self.viscous_substeps += m;
        let h = dt / m as f64;
        for _ in 0..m {
            if !self.stages.lsmps {
                // All components in one pass, each with the bits of the scalar Laplacian.
                let [lap] = self.work.lend([state.len()], Vec3::zeros());
                operators::vector_laplacian(self.pairs.all(), &state.u, self.disc.ops.as_ref(), lap);
                let (kind, lap) = (&state.kind, &*lap);
                par_for_each(&mut state.u, |i, u| {
                    if kind[i] == Kind::Fluid {
                        for k in 0..d {
                            u[k] += h * nu * lap[i][k];
                        }
                    }
                });
                continue;
            }
            for k in 0..d {
                // One component of u and its Laplacian, in the stages' scratch.
                let [comp, lap] = self.work.lend([n, n], 0.0);
                for (c, u) in comp.iter_mut().zip(&state.u) {
                    *c = u[k];
                }
                operators::laplacian(self.pairs.all(), comp, self.disc.ops.as_ref(), lap);
                if self.stages.lsmps {
                    let ppairs = self.pairs.leading();
                    let (r, a) = (&self.ls_rows, &mut self.ls_acc);
                    lsmps::lsmps_laplacian(ppairs, comp, self.disc.ops.as_ref(), r, a, lap);
                }
                for (u, (&kind, &l)) in state.u.iter_mut().zip(state.kind.iter().zip(lap.iter())) {
                    if kind == Kind::Fluid {
                        u[k] += h * nu * l;
                    }
                }
            }
        }
        Ok(())
    }

    /// The PPE solver's description after options ("cg + hypre").
    pub fn solver_description(&self) -> String {
        self.ppe.describe()
    }
}

/// Largest fluid speed.
pub fn max_speed(state: &Particles) -> f64 {
    fluid_speed_max(&state.u, &state.kind)
}

/// Largest `|u|` over the fluid particles of `(u, kind)`.
pub(crate) fn fluid_speed_max(u: &[Vec3], kind: &[Kind]) -> f64 {
    // On every core: `max` is exact in any order (and drops a NaN in any order).
    u.par_iter()
        .zip(kind)
        .with_min_len(MIN_PARTICLES_PER_TASK)
        .filter(|(_, &k)| k == Kind::Fluid)
        .map(|(u, _)| u.norm())
        .reduce(|| 0.0, f64::max)
}
