//! `mpsph run`: one scene, start to end, with its error metrics and run time.

use crate::cases::{self, CaseMetrics, Sample, Tally};
use crate::output::checkpoint::{self, Checkpoint, Counters};
use crate::output::{Frames, OutputFolder, Progress, ProgressMode, Summary, TimeSeries, Value, SOLVER_COLUMNS};
use crate::parallel::{self, Decomposition, Halo};
use crate::particles::{Kind, Particles};
use crate::petsc::{interrupt, Session};
use crate::scene::{self, Method, MpsMethod, Scene};
use crate::solver::{failure, PcHistory, Projection, StepReport};
use anyhow::{bail, ensure, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which operators to use, overriding the scene file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodChoice {
    Mps,
    Isph,
    IsphTwin,
}

#[derive(clap::Args, Debug, Default)]
pub struct RunArgs {
    /// Scene file (`cases/*.toml`); without one, the built-in dam break.
    pub scene: Option<PathBuf>,
    /// Operators: MPS, ISPH, or the ISPH twin of the scene's MPS weight.
    #[arg(long, value_enum)]
    pub method: Option<MethodChoice>,
    /// Output folder (default `runs/<scene name>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the output of an earlier run in that folder.
    #[arg(long)]
    pub force: bool,
    /// Override the particle spacing l0 [m].
    #[arg(long, allow_negative_numbers = true)]
    pub spacing: Option<f64>,
    /// Override the end time [s].
    #[arg(long, allow_negative_numbers = true)]
    pub end: Option<f64>,
    /// Stop after this many steps.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Print nothing but the summary.
    #[arg(long)]
    pub quiet: bool,
    /// Override the MPS weight (methods mps and isph-twin): koshizuka, kondo, cubic, quadratic.
    #[arg(long)]
    pub weight: Option<String>,
    /// Override the SPH kernel (method isph): cubic_spline, quintic_spline, wendland_c2, wendland_c4.
    #[arg(long)]
    pub kernel: Option<String>,
    /// Override the PPE source term (density and mixed drop the scene's
    /// `pressure.density_relaxation_time`, the divergence source's density term)
    #[arg(long, value_enum)]
    pub source: Option<SourceChoice>,
    /// Write a checkpoint every N steps (`checkpoint_<step>.ckpt`); the run
    /// also writes one when it fails or is interrupted (Ctrl-C).
    #[arg(long, value_name = "N")]
    pub checkpoint_every: Option<usize>,
    /// Measure and write a time-series row every N steps (and at the last
    /// step), not every step. Failures are still checked every step; on
    /// several MPI ranks the steps between gather nothing to rank 0.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub sample_every: usize,
    /// Put the particles in the order of the neighbour search's cells every N
    /// steps (0: never; on several ranks, each rank its own), so that a pair's
    /// particles lie close in memory however far the flow has mixed them; the pressure solver's
    /// hierarchy is rebuilt on the new numbering. Results agree to round-off
    /// whatever N; frames and checkpoints hold the ids.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_REORDER_EVERY)]
    pub reorder_every: usize,
    /// Continue from a checkpoint (it holds the scene: give no scene file).
    #[arg(long, value_name = "FILE")]
    pub restart: Option<PathBuf>,
    /// Run even when the estimated memory exceeds what the machine has available.
    #[arg(long)]
    pub allow_large: bool,
    /// On several MPI ranks: cut the domain again when the most loaded rank
    /// holds more than RATIO times the mean number of particles (≥ 1; 1
    /// rebalances whenever the counts differ at all).
    #[arg(long, value_name = "RATIO", default_value_t = DEFAULT_REBALANCE_ABOVE)]
    pub rebalance_above: f64,
    /// On several MPI ranks: each rank writes its own particles of each frame
    /// (`frame_K_R.vtu`, rank R) and rank 0 an index of them (`frame_K.pvtu`,
    /// in `frames.pvd`), which ParaView opens as one data set: no frame goes
    /// through rank 0. Checkpoints, snapshots, the end and a failed run's
    /// last good state are still gathered. One rank writes whole frames.
    #[arg(long)]
    pub frames_per_rank: bool,
    /// Test hook: after this step, set one fluid particle's pressure to NaN
    /// (exercises the NaN detection end to end; not for production runs).
    #[arg(long, hide = true, value_name = "STEP")]
    pub inject_nan_after: Option<usize>,
    /// Test hook: after this step, move one fluid particle out of the domain
    /// (exercises the escape detection end to end; not for production runs).
    #[arg(long, hide = true, value_name = "STEP")]
    pub inject_escape_after: Option<usize>,
    /// Test hook: inject into the lowest-id fluid particle of this rank
    /// (default: the lowest-id fluid particle of the run).
    #[arg(long, hide = true, value_name = "RANK")]
    pub inject_on_rank: Option<usize>,
}

/// The PPE source term, overriding the scene file's `pressure.source`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SourceChoice {
    Divergence,
    Density,
    Mixed,
}

/// The scene of `args`, with the command-line overrides applied and checked.
pub fn load_scene(args: &RunArgs) -> Result<(String, Scene)> {
    let (name, mut s) = match &args.scene {
        Some(p) => (p.display().to_string(), Scene::load(p)?),
        None => {
            let (file, text) = scene::DEFAULT_SCENE;
            (format!("{file} (built in)"), Scene::parse(file, text)?)
        }
    };
    if let Some(m) = args.method {
        s.method = match (m, s.method.clone()) {
            (MethodChoice::Mps, Method::Mps(x) | Method::IsphTwin(x)) => Method::Mps(x),
            (MethodChoice::IsphTwin, Method::Mps(x) | Method::IsphTwin(x)) => Method::IsphTwin(x),
            (MethodChoice::Isph, Method::Isph(x)) => Method::Isph(x),
            // MPS with the weights of a kernel becomes ISPH with that kernel (its twin).
            (MethodChoice::Isph, Method::Mps(x) | Method::IsphTwin(x)) => Method::Isph(scene::IsphMethod {
                kernel: if crate::kernels::KERNEL_NAMES.contains(&x.weight.as_str()) {
                    x.weight.clone()
                } else {
                    scene::IsphMethod::default().kernel
                },
                h: x.re_laplacian,
                gradient_correction: x.gradient_correction,
            }),
            // ISPH becomes MPS with the weights of its kernel (eqs. 28–29) and the
            // integral constants: term by term the same operators (docs/MATH.md).
            (MethodChoice::Mps, Method::Isph(x)) => Method::Mps(MpsMethod {
                weight: x.kernel.clone(),
                re_laplacian: x.h,
                re_gradient: x.h,
                re_number_density: x.h,
                normalisation: scene::Normalisation::Integral,
                gradient_correction: x.gradient_correction,
                laplacian: scene::LaplacianForm::Mps,
            }),
            (MethodChoice::IsphTwin, Method::Isph(x)) => Method::IsphTwin(MpsMethod {
                re_laplacian: x.h,
                re_gradient: x.h,
                re_number_density: x.h,
                ..Default::default()
            }),
        };
    }
    override_operators(args, &name, &mut s)?;
    if let Some(l0) = args.spacing {
        s.spacing = l0;
    }
    if let Some(t) = args.end {
        s.time.end = t;
    }
    s.validate(&name)?;
    Ok((name, s))
}

/// `--weight`, `--kernel`, `--source` (checked by `Scene::validate` after).
fn override_operators(args: &RunArgs, name: &str, s: &mut Scene) -> Result<()> {
    if let Some(w) = &args.weight {
        match &mut s.method {
            Method::Mps(m) | Method::IsphTwin(m) => m.weight.clone_from(w),
            Method::Isph(_) => {
                anyhow::bail!("{name}: --weight applies to the methods mps and isph-twin; use --kernel for isph")
            }
        }
    }
    if let Some(k) = &args.kernel {
        match &mut s.method {
            Method::Isph(m) => m.kernel.clone_from(k),
            _ => anyhow::bail!("{name}: --kernel applies to the method isph; use --weight for mps and isph-twin"),
        }
    }
    if let Some(src) = args.source {
        s.pressure.source = match src {
            SourceChoice::Divergence => scene::Source::Divergence,
            SourceChoice::Density => scene::Source::Density,
            SourceChoice::Mixed => scene::Source::Mixed,
        };
        if s.pressure.source != scene::Source::Divergence {
            s.pressure.density_relaxation_time = None;
        }
    }
    Ok(())
}

/// The outcome of a run.
pub struct RunResult {
    pub summary: serde_json::Value,
    pub state: Particles,
    pub folder: PathBuf,
}

/// A run stopped by a signal (SIGINT, SIGTERM, SIGUSR1) after writing a
/// checkpoint (exit status 128 + the signal).
#[derive(Debug)]
pub struct Interrupted {
    /// The signal's number: SIGINT, SIGTERM or SIGUSR1 (`petsc::interrupt`).
    pub signal: i32,
    pub step: usize,
    pub time: f64,
    pub checkpoint: Option<PathBuf>,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "interrupted ({}) after step {} (t = {:.6e} s)",
            interrupt::signal_name(self.signal),
            self.step,
            self.time
        )?;
        if let Some(c) = &self.checkpoint {
            write!(
                f,
                "; checkpoint {} (continue with: mpsph run --restart {})",
                c.display(),
                c.display()
            )?;
        }
        Ok(())
    }
}

impl std::error::Error for Interrupted {}

/// The output folder of a run: `--out`, or `runs/<scene file stem>`; a
/// restart defaults to `<checkpoint's folder>_restart` so that it never
/// replaces the checkpoint it reads.
fn output_folder(args: &RunArgs) -> PathBuf {
    if let (None, Some(r)) = (&args.out, &args.restart) {
        let dir = r
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().map(|s| s.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "run".into());
        return dir.with_file_name(format!("{name}_restart"));
    }
    args.out.clone().unwrap_or_else(|| {
        let stem = args
            .scene
            .as_ref()
            .and_then(|p| p.file_stem())
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dam_break".into());
        PathBuf::from("runs").join(stem)
    })
}

/// The scene stored in a checkpoint, with `--end` applied (the only override
/// a restart accepts: the others would change the run being continued).
fn scene_of_checkpoint(c: &Checkpoint, args: &RunArgs, file: &Path) -> Result<(String, Scene)> {
    let given = [
        (args.scene.is_some(), "a scene file"),
        (args.method.is_some(), "--method"),
        (args.spacing.is_some(), "--spacing"),
        (args.weight.is_some(), "--weight"),
        (args.kernel.is_some(), "--kernel"),
        (args.source.is_some(), "--source"),
    ];
    if let Some((_, what)) = given.iter().find(|(g, _)| *g) {
        bail!(
            "--restart {}: the checkpoint holds the scene, and {what} would change it; \
             give no scene file, --method, --spacing, --weight, --kernel or --source (--end may move the end)",
            file.display()
        );
    }
    let what = format!("the scene stored in {}", file.display());
    let mut s = Scene::parse(&what, &c.scene_toml)?;
    if let Some(t) = args.end {
        if t.is_finite() && t <= c.time {
            bail!(
                "--restart {}: --end {} s is not after the checkpoint's time, {} s (step {}): give a later end",
                file.display(),
                scene::Shown(t),
                c.time,
                c.step
            );
        }
        s.time.end = t;
    }
    s.validate(&what)?;
    Ok((c.scene_name.clone(), s))
}

/// The run's own arguments, each against its range.
fn check_run_args(args: &RunArgs) -> Result<()> {
    if args.max_steps == Some(0) {
        bail!("--max-steps 0: give a number of steps ≥ 1 (or leave it out to run to the scene's end)");
    }
    if args.checkpoint_every == Some(0) {
        bail!("--checkpoint-every 0: give a number of steps ≥ 1");
    }
    if args.sample_every == 0 {
        bail!("--sample-every 0: give a number of steps ≥ 1");
    }
    if !(args.rebalance_above >= 1.0 && args.rebalance_above.is_finite()) {
        bail!(
            "--rebalance-above {}: give a ratio ≥ 1 (the most loaded rank's particles over the mean)",
            args.rebalance_above
        );
    }
    Ok(())
}

pub fn run(session: &Session, args: &RunArgs) -> Result<RunResult> {
    let t_run = Instant::now();
    // A restart reads its checkpoint in full before the output folder is made
    // (`--force` may clear the folder the checkpoint is in).
    // Every rank reads the same inputs: they stop together, rank 0 saying
    // why, or go on together (`Collective::agree`, here and below).
    let read = (|| {
        let start = match &args.restart {
            Some(f) => Some((Checkpoint::read(f)?, f.clone())),
            None => None,
        };
        let (name, scene) = match &start {
            Some((c, f)) => scene_of_checkpoint(c, args, f)?,
            None => load_scene(args)?,
        };
        check_run_args(args)?;
        Ok((start, name, scene))
    })();
    let (mut start, name, scene) = parallel::Collective::agree(session, read)?;
    // A restart keeps the interval of the run it continues (bit-for-bit needs
    // the same forced AMG rebuilds); `--checkpoint-every` overrides it.
    let every = args.checkpoint_every.or_else(|| {
        start
            .as_ref()
            .map(|(c, _)| c.checkpoint_every as usize)
            .filter(|&k| k > 0)
    });
    let scene_toml = toml::to_string(&scene).context("cannot store the scene in checkpoints")?;
    let root = session.rank() == 0;
    // How big the run is, from the scene alone: refused before anything is
    // allocated when it cannot fit (a mistyped spacing is billions of particles).
    let (fluid, all) = scene::particle_count(&scene);
    let per_particle = bytes_per_particle(scene.dim());
    let estimate = all.saturating_mul(per_particle).saturating_add(BASE_BYTES);
    // A count past a billion in exponent form (a mistyped spacing saturates it).
    let shown = |n: u64| {
        if n < 1_000_000_000 {
            n.to_string()
        } else {
            format!("{:.1e}", n as f64)
        }
    };
    let (fluid, all) = (shown(fluid), shown(all));
    let available = available_memory_bytes();
    if root && !args.quiet {
        eprintln!(
            "{name}: {all} particles ({fluid} fluid), about {} MB of memory ({} MB available)",
            estimate / 1_000_000,
            available.map_or("?".into(), |a| (a / 1_000_000).to_string())
        );
    }
    // Each rank's machine (their memory may differ): agreed.
    let fits = match available.filter(|&a| estimate > a && !args.allow_large) {
        Some(a) => Err(anyhow::anyhow!(
            "{name}: `spacing` = {} m gives {all} particles ({fluid} fluid), about {} MB of memory at {} bytes a particle, \
             and this machine has {} MB available: give a larger spacing, or --allow-large to run anyway",
            scene::Shown(scene.spacing),
            estimate / 1_000_000,
            per_particle,
            a / 1_000_000
        )),
        None => Ok(()),
    };
    parallel::Collective::agree(session, fits)?;
    let setup = scene::build(&scene);
    let mut state = match start.as_mut() {
        Some((c, f)) => {
            let p = &mut c.particles;
            // Each id once, of the kind the scene builds for it (a run holds
            // its particles by cell: in any order).
            let built = &setup.particles.kind;
            let mut seen = vec![false; built.len()];
            let matches = p.len() == built.len()
                && p.id.iter().zip(&p.kind).all(|(&id, k)| {
                    let id = id as usize;
                    built.get(id) == Some(k) && !std::mem::replace(&mut seen[id], true)
                });
            ensure!(
                matches,
                "checkpoint {}: its {} particles (ids and kinds) do not match the {} its scene builds",
                f.display(),
                p.len(),
                setup.particles.len()
            );
            // Moved out: the checkpoint keeps only its time, step and counters.
            std::mem::take(p)
        }
        None => setup.particles.clone(),
    };
    let made = Projection::new(session, &scene, &setup).with_context(|| name.clone());
    let mut solver = parallel::Collective::agree(session, made)?;
    if let (Some(lim), false, true) = (solver.explicit_limit, args.quiet, root) {
        eprintln!(
            "explicit viscosity: stable for Δt ≤ C l0²/ν = {:.4e} s (C = {:.4}, from λ_max of the Laplacian on the lattice)",
            lim.dt, lim.c
        );
    }
    // Beyond one rank each holds the particles of its part of the domain
    // (crate::parallel); rank 0 gathers them all for output.
    let total = state.len();
    let mut ranks = if session.size() > 1 {
        let (r, k) = (session.rank(), session.size());
        // Every rank built every particle: each counts its share for the cuts.
        let sample: Vec<_> = state.x.iter().skip(r).step_by(k).copied().collect();
        let decomp = Decomposition::balance(session, &solver.domain, &sample)?;
        state = parallel::owned_part(session, &decomp, &state);
        Some(Ranks {
            decomp,
            gatherer: parallel::Gatherer::default(),
            width: parallel::HALO_RADII * solver.search_radius,
            rebalance_above: args.rebalance_above,
            stats: RankStats::default(),
        })
    } else {
        None
    };
    let mut metrics = cases::metrics_for(&scene, &setup)?;
    // From the scene's initial state, so that a restart keeps the same limit.
    let speed_limit = scene
        .time
        .speed_limit
        .unwrap_or_else(|| failure::default_speed_limit(&setup.particles, &setup.body_force));
    // Only rank 0 writes.
    let folder_path = output_folder(args);
    let folder = if root {
        OutputFolder::create(&folder_path, args.force).map(Some)
    } else {
        Ok(None)
    };
    let folder = parallel::Collective::agree(session, folder)?;
    // Every rank takes part in writing a failed system (a collective PETSc view).
    solver.ppe.dump_dir = match (&folder, &ranks) {
        (Some(f), _) => Some(f.root().to_path_buf()),
        (None, Some(_)) => Some(folder_path.clone()),
        (None, None) => None,
    };
    let mut frames = folder.as_ref().map(Frames::new);
    let pieces = ranks.is_some() && args.frames_per_rank;
    if pieces {
        // Every rank writes into the folder rank 0 has just made (or cleared).
        session.barrier()?;
    }
    let frame_writer = FrameWriter {
        session,
        pieces,
        root: folder_path.clone(),
    };
    let mut columns: Vec<String> = SOLVER_COLUMNS.iter().map(|s| s.to_string()).collect();
    columns.extend(
        [
            "unknowns",
            "ppe_floating",
            "free_surface",
            "surface_kept_inside",
            "pc_rebuilt",
            "wall_crossings",
            "u_max",
        ]
        .map(String::from),
    );
    columns.extend(metrics.columns());
    let mut series = match &folder {
        Some(f) => Some(TimeSeries::create(&f.timeseries_path(), &columns)?),
        None => None,
    };
    let mode = if args.quiet || !root {
        ProgressMode::Off
    } else {
        ProgressMode::Auto
    };
    let frame_dt = scene.output.frame_interval;
    let (mut t, mut step, mut next_frame, mut counts) = match &start {
        Some((c, _)) => (c.time, c.step as usize, c.next_frame, c.counters),
        None => (
            0.0f64,
            0usize,
            if frame_dt > 0.0 { frame_dt } else { f64::INFINITY },
            Counters::default(),
        ),
    };
    let mut progress = Progress::with_mode(mode, t, scene.time.end);
    // Ctrl-C, SIGTERM, SIGUSR1: after PETSc's own handlers (Session::init), so ours win.
    interrupt::install().context("cannot install the handler of SIGINT, SIGTERM and SIGUSR1")?;
    let checkpoint = |state: &Particles,
                      (step, t, next_frame): (usize, f64, f64),
                      counters: Counters,
                      pc: PcHistory|
     -> Result<Option<PathBuf>> {
        let Some(f) = &folder else { return Ok(None) };
        let path = f.checkpoint_path(step, checkpoint::EXT);
        Checkpoint {
            scene_name: name.clone(),
            scene_toml: scene_toml.clone(),
            step: step as u64,
            time: t,
            next_frame,
            counters,
            checkpoint_every: every.unwrap_or(0) as u64,
            pc,
            particles: state.clone(),
        }
        .write(&path)?;
        Ok(Some(path))
    };

    let wall0 = Instant::now();
    let setup_seconds = wall0.duration_since(t_run).as_secs_f64();
    // Every particle in id order, on rank 0, when the ranks divide them.
    let mut whole = Particles::default();
    if let Some(rk) = ranks.as_mut() {
        rk.gather(session, &state, total, &mut whole)?;
    }
    let distributed = ranks.is_some();
    // Measurements run where every particle is: the one rank, or rank 0.
    let measures = root || !distributed;
    let view = SnapshotView::of(&setup.particles, &scene);
    // The scene's particles are not needed past here (on several ranks they
    // are the whole scene's, on every rank).
    drop(setup);
    let mut snapshots: Vec<(String, f64)> = metrics.snapshot_times().into_iter().filter(|s| s.1 > t).collect();
    if measures {
        metrics.sample(t, Sample::Particles(if distributed { &whole } else { &state }));
    }
    frame_writer.write(&mut frames, (&state, &whole), t, step)?;
    if let Some(rk) = ranks.as_mut() {
        // The start's gather has served the first sample and frame: freed
        // before the first step, whose peak it added to (on rank 0 every
        // particle of the run and the gather's buffers, 180 MB at 9·10⁵).
        rk.release(&mut whole);
    }
    let max_steps = args.max_steps.unwrap_or(usize::MAX);
    // This rank's particles before the step (on rank 0, every particle once
    // gathered after a failure).
    let mut last_good = state.clone();
    let (mut t_good, mut step_good, mut pc_good) = (t, step, solver.ppe.history());
    let mut failure: Option<anyhow::Error> = None;
    if let Some((c, _)) = &start {
        // The unbroken run rebuilt its hierarchy right after this checkpoint.
        solver.ppe.restore_history(c.pc)?;
        solver.ppe.force_rebuild();
    }
    while t < scene.time.end * (1.0 - 1e-12) && step < max_steps {
        let mut dt = solver.time_step(&state);
        if t + dt > scene.time.end {
            dt = scene.time.end - t;
        }
        if args.reorder_every > 0 && step % args.reorder_every == 0 {
            // Before the step's copy: a restart from a checkpoint of this
            // step reorders here too, from the same positions. (On several
            // ranks, this rank's own particles.)
            let order = solver.cell_order(&state.x)?;
            state.permute(&order);
        }
        last_good.clone_from(&state);
        (t_good, step_good, pc_good) = (t, step, solver.ppe.history());
        let t_step = Instant::now();
        let stepped = match ranks.as_mut() {
            None => solver.step_after(&last_good, &mut state, dt),
            Some(rk) => step_on_ranks(session, &mut solver, rk, &mut state, dt),
        };
        let rep = match stepped {
            Ok(r) => r,
            Err(e) => {
                // Every rank failed this step together (a solve that did not
                // converge): rank 0 keeps the whole last good state, as for a
                // failed check below.
                keep_whole_last_good(session, ranks.as_mut(), &e, (&mut last_good, total))?;
                failure = Some(e.context(format!("step {} (t = {:.6e} s) failed", step + 1, t + dt)));
                break;
            }
        };
        t += dt;
        step += 1;
        // The test hooks hit the particle where it lives.
        for (after, escape) in [(args.inject_escape_after, true), (args.inject_nan_after, false)] {
            if after == Some(step) {
                inject_on_owner(session, &mut state, args.inject_on_rank, escape, &solver.domain)?;
            }
        }
        // Each rank checks its own particles, every step.
        let limits = (3.0, speed_limit);
        let checked = failure::check(&state, &solver.domain, (step, t), &rep.inside_wall, limits);
        if let Some(rk) = ranks.as_mut() {
            // The ranks stop together or go on together.
            let mut failed = [f64::from(u8::from(checked.is_err()))];
            session.allreduce_max(&mut failed)?;
            if failed[0] > 0.0 {
                // Rank 0 gathers the failed state (and the ids inside a wall)
                // and reports as one rank would; then the last good state.
                let inside = inside_wall_ids(session, &state, &rep.inside_wall, total)?;
                rk.gather(session, &state, total, &mut whole)?;
                let message = if root {
                    match failure::check(&whole, &solver.domain, (step, t), &inside, limits) {
                        Err(f) => f.to_string(),
                        // Every check is per particle: a rank's failure is the whole's.
                        Ok(()) => {
                            format!("step {step} (t = {t:.6e} s): a rank's check failed, the gathered state's did not")
                        }
                    }
                } else {
                    format!(
                        "rank {}: stopped with the other ranks (rank 0 reports why)",
                        session.rank()
                    )
                };
                let mut good = Particles::default();
                rk.gather(session, &last_good, total, &mut good)?;
                if root {
                    last_good = good;
                }
                failure = Some(parallel::Collective::error(message));
                break;
            }
            // The new owners.
            rk.stats.moved += parallel::migrate(session, &rk.decomp, &mut state)?;
            rk.rebalance(session, &solver.domain, &mut state)?;
        } else if let Err(f) = checked {
            failure = Some(anyhow::Error::new(f));
            break;
        }
        let mut stop = [f64::from(interrupt::requested())];
        if distributed {
            // A signal reaches the ranks at different steps, or only some of
            // them: they stop at the same one.
            session.allreduce_max(&mut stop)?;
        }
        // What this step writes or measures; the same decision on every rank.
        let frame_due = t >= next_frame * (1.0 - 1e-9);
        let snapshot_due = snapshots.first().is_some_and(|s| t >= s.1 * (1.0 - 1e-9));
        let checkpoint_due = every.is_some_and(|k| step % k == 0);
        let last = !(t < scene.time.end * (1.0 - 1e-12) && step < max_steps);
        let sampled = step % args.sample_every == 0 || last;
        // A case with a tally is measured from its sums and maxima, taken
        // once for the sample and the row (on several ranks, the ranks'
        // combined); every particle goes to rank 0 only to be written, for a
        // case that needs them all in one place, and at the end.
        let totals = if sampled {
            combined_tally(session, ranks.as_ref(), metrics.as_ref(), t, &mut state)?
        } else {
            None
        };
        if last {
            // What the steps kept for the next is not needed for the report
            // (the run's peak was the last gather on top of it).
            solver.release_buffers();
        }
        if let Some(rk) = ranks.as_mut() {
            let frame_gathered = frame_due && !pieces;
            if (sampled && totals.is_none())
                || last
                || frame_gathered
                || snapshot_due
                || checkpoint_due
                || stop[0] > 0.0
            {
                rk.gather(session, &state, total, &mut whole)?;
            }
        }
        let here = if distributed { &whole } else { &state };
        let on = match &totals {
            Some(x) => Sample::Tally(x),
            None => Sample::Particles(here),
        };
        let s = &rep.ppe.stats;
        counts.its_total += s.iterations as u64;
        counts.its_max = counts.its_max.max(s.iterations as u64);
        counts.crossings += rep.wall_crossings as u64;
        counts.rebuilds += u64::from(rep.ppe.pc_rebuilt);
        if measures && sampled {
            metrics.sample(t, on);
        }
        // What rank 0 alone writes this step (the series' row, snapshots, a
        // checkpoint): its first failure stops every rank below.
        let mut written: Result<()> = Ok(());
        if let Some(ts) = series.as_mut().filter(|_| sampled) {
            let mut row: Vec<Value> = vec![
                step.into(),
                t.into(),
                dt.into(),
                s.iterations.into(),
                s.residual_norm.into(),
                s.reason.name().into(),
                s.setup_seconds.into(),
                s.solve_seconds.into(),
                t_step.elapsed().as_secs_f64().into(),
                rep.ppe.unknowns.into(),
                rep.ppe.floating.into(),
                rep.free_surface_count.into(),
                rep.surface_kept_inside.into(),
                usize::from(rep.ppe.pc_rebuilt).into(),
                rep.wall_crossings.into(),
                totals
                    .as_ref()
                    .and_then(|x| x.maxima.last().copied())
                    .unwrap_or_else(|| crate::solver::max_speed(here))
                    .into(),
            ];
            row.extend(metrics.row(t, on).into_iter().map(Value::from));
            written = written.and(ts.row(&row));
        }
        // A frame, snapshot, row or checkpoint that cannot be written stops
        // the run as a failed step does: the last good state is kept on disk
        // (if the disk takes it) and the summary says why.
        let mut output: Result<()> = Ok(());
        if frame_due {
            output = frame_writer.write(&mut frames, (&state, &whole), t, step);
            next_frame += frame_dt;
        }
        while output.is_ok() && snapshots.first().is_some_and(|s| t >= s.1 * (1.0 - 1e-9)) {
            let (label, _) = snapshots.remove(0);
            if let Some(f) = &folder {
                let png = f.root().join(format!("snapshot_{label}.png"));
                written = written.and_then(|()| snapshot(&png, here, &view, (&label, t)));
            }
        }
        if checkpoint_due && output.is_ok() {
            written =
                written.and_then(|()| checkpoint(here, (step, t, next_frame), counts, solver.ppe.history()).map(drop));
            // Both this run and one restarted here start the next step from a
            // fresh AMG hierarchy, so they take the same iterates.
            solver.ppe.force_rebuild();
        }
        if output.is_ok() {
            output = written_together(session, written, &format!("the output of step {step} (t = {t:.6e} s)"));
        }
        if let Err(e) = output {
            keep_whole_last_good(session, ranks.as_mut(), &e, (&mut last_good, total))?;
            failure = Some(e);
            break;
        }
        progress.update(step as u64, t, dt);
        if stop[0] > 0.0 {
            progress.stopped(step as u64, t);
            if let Some(ts) = series.take() {
                ts.finish()?;
            }
            let path = checkpoint(here, (step, t, next_frame), counts, solver.ppe.history())?;
            if let Some(fr) = frames.as_mut() {
                fr.write(here, t, step as u64)?;
            }
            return Err(anyhow::Error::new(Interrupted {
                signal: stop[0] as i32,
                step,
                time: t,
                checkpoint: path,
            }));
        }
        // A case measured from its particles every step gathers them every
        // step: its buffers stay. Any other run frees them until the next
        // frame, checkpoint or the end.
        let gathers_every_step = sampled && totals.is_none() && args.sample_every == 1;
        if let Some(rk) = ranks.as_mut().filter(|_| !last && !gathers_every_step) {
            rk.release(&mut whole);
        }
    }
    if failure.is_some() {
        progress.stopped(step as u64, t);
    } else {
        progress.finish(step as u64, t);
    }
    let wall = wall0.elapsed().as_secs_f64();
    if let Some(ts) = series {
        // After a failure the run reports it, whatever the series' last write does.
        let finished = ts.finish();
        if failure.is_none() {
            finished?;
        }
    }
    let failure = match failure {
        None => None,
        Some(e) => {
            // Keep the last good state on disk (a frame and a checkpoint), then report.
            let mut kept = Vec::new();
            if let Some(fr) = frames.as_mut() {
                kept.push(match fr.write(&last_good, t_good, step_good as u64) {
                    Ok(p) => format!("frame {}", p.display()),
                    Err(w) => format!("its frame could not be written ({w:#})"),
                });
            }
            match checkpoint(&last_good, (step_good, t_good, next_frame), counts, pc_good) {
                Ok(Some(p)) => kept.push(format!("checkpoint {}", p.display())),
                Ok(None) => {}
                Err(w) => kept.push(format!("its checkpoint could not be written ({w:#})")),
            }
            let saved = if kept.is_empty() {
                String::new()
            } else {
                format!("; last good state (step {step_good}): {}", kept.join(", "))
            };
            Some(e.context(format!("the run stopped{saved}")))
        }
    };
    let owned_now = state.len();
    if distributed && root {
        state = std::mem::take(&mut whole);
    }
    if failure.is_none() && frames.as_ref().is_some_and(|f| f.len() == 1 || frame_dt == 0.0) {
        if let Some(fr) = frames.as_mut() {
            fr.write(&state, t, step as u64)?;
        }
    }
    // Collective: every rank takes part.
    let division = match &ranks {
        Some(rk) => Some(rk.report(session, step, owned_now)?),
        None => None,
    };
    if !measures {
        // Another rank than 0 of a divided run: rank 0 reports and writes.
        return match failure {
            Some(e) => Err(e),
            None => Ok(RunResult {
                summary: serde_json::Value::Null,
                state,
                folder: folder_path,
            }),
        };
    }
    let plots = match &folder {
        Some(f) => metrics.plots(f.root()),
        None => Ok(Vec::new()),
    };

    let mut summary = Summary::new();
    summary
        .insert("status", if failure.is_some() { "failed" } else { "finished" })?
        .insert("scene", &name)?
        .insert("title", &scene.title)?
        .insert("method", &solver.disc.description)?
        .insert("solver", solver.solver_description())?
        .insert("ranks", session.size())?
        .insert("threads", rayon::current_num_threads())?
        .insert("particles", total)?
        .insert("fluid_particles", state.count(Kind::Fluid))?
        // A failed run's: the steps that completed and passed their checks.
        .insert("steps", if failure.is_some() { step_good } else { step })?
        .insert("time", if failure.is_some() { t_good } else { t })?;
    if let Some(e) = &failure {
        // The diagnosis, and the metrics of the last good state.
        summary
            .insert("failure", format!("{e:#}"))?
            .insert("failed_step", step_good + 1)?
            .insert("last_good_time", t_good)?;
    }
    let (t_end, end_state) = if failure.is_some() {
        (t_good, &last_good)
    } else {
        (t, &state)
    };
    summary
        .insert("ksp_iterations_mean", counts.its_total as f64 / step.max(1) as f64)?
        .insert("ksp_iterations_max", counts.its_max)?
        .insert("pc_setups", counts.rebuilds)?
        .insert("pc_aggressive_from_step", {
            let after = solver.ppe.history().aggressive_after;
            (after > 0).then_some(after + 1)
        })?
        .insert("wall_crossings", counts.crossings)?
        .insert("stage_seconds", &solver.times)?
        .insert("stages_run", &solver.runs)?
        .insert("metrics", metrics.summary(t_end, end_state))?
        .insert("wall_seconds", wall)?
        .insert("wall_seconds_setup", setup_seconds)?
        .insert("wall_seconds_process", crate::process_seconds())?
        .insert("peak_rss_bytes", peak_rss_bytes())?
        .insert("explicit_viscous_limit", solver.explicit_limit)?
        .insert("viscous_substeps", solver.viscous_substeps)?
        .insert("viscous_ksp_iterations", solver.viscous_iterations)?;
    if speed_limit.is_finite() {
        summary.insert("speed_limit", speed_limit)?;
    }
    if let Some(r) = division {
        summary.insert("ranks_division", r)?;
    }
    if let Some((c, f)) = &start {
        summary.insert("restarted_from", [f.display().to_string(), c.step.to_string()])?;
    }
    if let Some((n0, lambda)) = solver.disc.normalisation_ratio {
        summary.insert("lattice_over_integral_n0_lambda", [n0, lambda])?;
    }
    match &plots {
        Ok(p) => summary.insert("plots", p.iter().map(|p| p.display().to_string()).collect::<Vec<_>>())?,
        Err(e) => summary.insert("plots_failed", format!("{e:#}"))?,
    };
    if let Some(f) = &folder {
        summary.write(&f.summary_path())?;
        if failure.is_none() {
            if !args.quiet {
                eprintln!("output: {} (frames.pvd opens in ParaView)", f.root().display());
            }
            summary.print(&f.summary_path());
        }
    }
    if let Some(e) = failure {
        return Err(e);
    }
    let summary = serde_json::from_str(&summary.to_json()).context("summary")?;
    Ok(RunResult {
        summary,
        state,
        folder: folder_path,
    })
}

/// The frame of a run's PNG snapshots: the box of all particles at the
/// start (the tank with its walls) and the pressure scale `ρ g H`, `H` the
/// start's fluid height (or the largest start pressure when there is no gravity).
struct SnapshotView {
    bounds: (f64, f64, f64, f64),
    l0: f64,
    scale: f64,
    /// The vertical axis (y in 2D, z in 3D: a 3D scene is seen from the side, along y).
    up: usize,
}

impl SnapshotView {
    fn of(state: &Particles, scene: &Scene) -> SnapshotView {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        let (mut f0, mut f1) = (f64::INFINITY, f64::NEG_INFINITY);
        let up = scene.dim().d() - 1;
        for (x, k) in state.x.iter().zip(&state.kind) {
            x0 = x0.min(x.x);
            x1 = x1.max(x.x);
            y0 = y0.min(x[up]);
            y1 = y1.max(x[up]);
            if *k == Kind::Fluid {
                f0 = f0.min(x[up]);
                f1 = f1.max(x[up]);
            }
        }
        let l0 = scene.spacing;
        let scale = scene.fluid.density * scene.fluid.gravity.magnitude() * (f1 - f0 + l0);
        let pad = l0;
        SnapshotView {
            bounds: (x0 - pad, x1 + pad, y0 - pad, y1 + pad),
            l0,
            scale: if scale > 0.0 { scale } else { 1.0 },
            up,
        }
    }
}

/// A PNG of the particles coloured by pressure, walls grey: the tank, and
/// above it as far as the fluid has gone (up to twice the tank's height).
fn snapshot(path: &Path, state: &Particles, view: &SnapshotView, (label, t): (&str, f64)) -> Result<()> {
    let (x0, x1, y0, y1) = view.bounds;
    let top = (0..state.len())
        .filter(|&i| state.kind[i] == Kind::Fluid)
        .map(|i| state.x[i][view.up] + view.l0)
        .fold(y1, f64::max)
        .min(y1 + (y1 - y0));
    let bounds = (x0, x1, y0, top);
    let dots: Vec<crate::plot::Dot> = (0..state.len())
        .filter(|&i| state.x[i][view.up] <= top)
        .map(|i| crate::plot::Dot {
            x: state.x[i].x,
            y: state.x[i][view.up],
            value: (state.kind[i] == Kind::Fluid).then_some(state.p[i]),
        })
        .collect();
    let title = format!("{label}: t = {t:.4} s");
    crate::plot::particle_plot(path, (&title, "p [Pa]"), &dots, bounds, view.l0, view.scale)
}

/// Peak memory per particle, rounded up from the 3,689 bytes measured at 10⁶
/// particles in 2D (README, "Stiff and extreme cases"); in 3D from the
/// 6.5 and 8.9 kB measured on the 3D hydrostatic tank (61k particles) and
/// the MARIN dam break (72k) (README, "Scenes of shapes, and 3D"); and the process's own.
fn bytes_per_particle(dim: crate::geometry::Dim) -> u64 {
    match dim {
        crate::geometry::Dim::Two => 4_000,
        crate::geometry::Dim::Three => 10_000,
    }
}
const BASE_BYTES: u64 = 60_000_000;

/// `MemAvailable` of /proc/meminfo, in bytes; `None` where it is missing.
fn available_memory_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Peak resident memory of this process (`VmHWM` in /proc/self/status), in
/// bytes; `None` where /proc is missing.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Steps between two reorderings of the particles by cell (`--reorder-every`).
pub const DEFAULT_REORDER_EVERY: usize = 50;

/// Imbalance (most particles on a rank over the mean) past which the
/// domain is cut again, unless `--rebalance-above` says otherwise.
pub const DEFAULT_REBALANCE_ABOVE: f64 = 1.10;

/// The division of the particles among ranks, and what it cost.
struct Ranks {
    decomp: Decomposition,
    /// Rank 0's copy of every particle, in buffers kept across steps.
    gatherer: parallel::Gatherer,
    /// Halo depth: [`parallel::HALO_RADII`] search radii.
    width: f64,
    /// Cut again past this imbalance (`--rebalance-above`).
    rebalance_above: f64,
    stats: RankStats,
}

#[derive(Default)]
struct RankStats {
    /// Particles that moved to another rank, summed over the steps (this rank's).
    moved: usize,
    /// Halo particles received, summed over the steps (this rank's).
    halo: usize,
    /// Owned particles, summed over the steps (this rank's).
    owned: usize,
    rebalances: usize,
    /// The largest imbalance seen (before any rebalance).
    worst_imbalance: f64,
    /// Times every particle went to rank 0 (to write or measure them).
    gathers: usize,
}

impl Ranks {
    /// Every particle of `state` (this rank's) into `out` on rank 0, in id order; counted.
    fn gather(&mut self, session: &Session, state: &Particles, total: usize, out: &mut Particles) -> Result<()> {
        self.stats.gathers += 1;
        self.gatherer.gather(session, state, total, out)
    }

    /// Frees what a gather keeps for the next one, and the gathered state
    /// `whole`: for a run that gathers only to write and at the end, the
    /// steps between hold neither (on rank 0, 158 bytes for every particle
    /// of the run).
    fn release(&mut self, whole: &mut Particles) {
        self.gatherer.release();
        *whole = Particles::default();
    }

    /// Cuts the domain again when one rank holds more than
    /// `rebalance_above` times the mean (the decision is the same on every rank).
    fn rebalance(&mut self, session: &Session, domain: &crate::geometry::Domain, state: &mut Particles) -> Result<()> {
        let imbalance = imbalance(session, state.len())?;
        self.stats.worst_imbalance = self.stats.worst_imbalance.max(imbalance);
        if imbalance > self.rebalance_above {
            self.decomp = Decomposition::balance(session, domain, &state.x)?;
            self.stats.moved += parallel::migrate(session, &self.decomp, state)?;
            self.stats.rebalances += 1;
        }
        Ok(())
    }

    /// The summary's account of the division (sums over the ranks).
    fn report(&self, session: &Session, steps: usize, owned_now: usize) -> Result<serde_json::Value> {
        let s = &self.stats;
        let mut v = [s.halo as f64, s.owned as f64, s.moved as f64];
        session.allreduce_sum(&mut v)?;
        // Peak memory: the largest rank's, and the largest per particle it owns.
        let rss = peak_rss_bytes().unwrap_or(0) as f64;
        let mut w = [s.worst_imbalance, rss, rss / owned_now.max(1) as f64];
        session.allreduce_max(&mut w)?;
        Ok(serde_json::json!({
            "halo_radii": parallel::HALO_RADII,
            "halo_over_owned": if v[1] > 0.0 { v[0] / v[1] } else { 0.0 },
            "moved_per_step": v[2] / steps.max(1) as f64,
            "rebalances": s.rebalances,
            "gathers": s.gathers,
            "rebalance_above": self.rebalance_above,
            "worst_imbalance": w[0],
            "peak_rss_bytes_max_rank": w[1],
            "peak_rss_bytes_per_owned_particle_max_rank": w[2],
        }))
    }
}

/// The tally of `state` for `metrics`, the largest fluid speed appended to
/// its maxima (the time series' column); on several ranks (`ranks`), this
/// rank's, summed and maximised over the ranks, with the other ranks'
/// particles within the case's reach received first and dropped after
/// (collective: whether there is a tally, and its reach, are the case's,
/// the same on every rank). `None` for a case without a tally.
fn combined_tally(
    session: &Session,
    ranks: Option<&Ranks>,
    metrics: &dyn CaseMetrics,
    t: f64,
    state: &mut Particles,
) -> Result<Option<Tally>> {
    let owned = state.len();
    let tallied = match (ranks, metrics.tally_reach()) {
        (Some(rk), Some(reach)) => {
            let halo = Halo::build(session, &rk.decomp, state, reach)?;
            halo.append(state)?;
            let x = metrics.tally(t, state, owned);
            parallel::truncate(state, owned);
            x
        }
        _ => metrics.tally(t, state, owned),
    };
    let Some(mut x) = tallied else {
        return Ok(None);
    };
    x.maxima.push(crate::solver::max_speed(state));
    if ranks.is_none() {
        return Ok(Some(x));
    }
    if !x.sums.is_empty() {
        session.allreduce_sum(&mut x.sums)?;
    }
    session.allreduce_max(&mut x.maxima)?;
    Ok(Some(x))
}

/// Writes the run's regular frames: whole, from rank 0 (`frames`) with
/// every particle (`state` on one rank, `whole` gathered on several), or
/// with `--frames-per-rank` each rank's own `state` as its piece, then
/// rank 0's index (collective).
struct FrameWriter<'s> {
    session: &'s Session,
    pieces: bool,
    /// The output folder (every rank's path to it).
    root: PathBuf,
}

impl FrameWriter<'_> {
    fn write(
        &self,
        frames: &mut Option<Frames>,
        (state, whole): (&Particles, &Particles),
        t: f64,
        step: usize,
    ) -> Result<()> {
        let session = self.session;
        // The frame's number is rank 0's count.
        let mut k = [frames.as_ref().map_or(0.0, |f| f.len() as f64)];
        if session.size() > 1 {
            session.allreduce_max(&mut k)?;
        }
        let k = k[0] as usize;
        let when = format!("frame {k} (step {step}, t = {t:.6e} s)");
        if !self.pieces {
            // Rank 0 writes the gathered frame and tells every rank how it went.
            let written = match frames.as_mut() {
                Some(fr) => fr.write(if session.size() > 1 { whole } else { state }, t, step as u64),
                None => Ok(PathBuf::new()),
            };
            return written_together(session, written.map(drop), &when);
        }
        let rank = session.rank();
        let written = crate::output::write_piece(&self.root, k, rank, state, t, step as u64);
        // The highest rank that could not write its piece, plus one.
        let mut failed = [if written.is_err() { (rank + 1) as f64 } else { 0.0 }];
        session.allreduce_max(&mut failed)?;
        if failed[0] > 0.0 {
            // Every rank stops here; each says what it knows (main).
            let r = failed[0] as usize - 1;
            let message = match written {
                Err(e) => format!("{when}: rank {rank} could not write its piece: {e:#}"),
                Ok(_) if rank == 0 => format!("{when}: rank {r} could not write its piece (rank {r} says why)"),
                Ok(_) => format!(
                    "rank {rank}: stopped with the other ranks (rank {r} could not write its piece of frame {k})"
                ),
            };
            return Err(parallel::Collective::error(message));
        }
        // Then rank 0 the frame's `.pvtu` and the index.
        let indexed = match frames.as_mut() {
            Some(fr) => fr.write_parallel(session.size(), t, step as u64),
            None => Ok(PathBuf::new()),
        };
        written_together(session, indexed.map(drop), &when)
    }
}

/// After an error every rank met together (`Collective`), rank 0's
/// `last_good` becomes the whole last good state, gathered from the ranks'
/// parts (`total` particles), for the failure's frame and checkpoint. Any
/// other error is one rank's and aborts the others: no collective call then.
fn keep_whole_last_good(
    session: &Session,
    ranks: Option<&mut Ranks>,
    e: &anyhow::Error,
    (last_good, total): (&mut Particles, usize),
) -> Result<()> {
    if let Some(rk) = ranks.filter(|_| e.downcast_ref::<parallel::Collective>().is_some()) {
        let mut good = Particles::default();
        rk.gather(session, last_good, total, &mut good)?;
        if session.rank() == 0 {
            *last_good = good;
        }
    }
    Ok(())
}

/// What rank 0 alone could not write stops every rank after `when` (one
/// reduction), with the reason on rank 0; one rank's run stops with the
/// reason and `when`.
fn written_together(session: &Session, written: Result<()>, when: &str) -> Result<()> {
    if session.size() == 1 {
        return written.with_context(|| format!("{when} could not be written"));
    }
    let mut failed = [f64::from(u8::from(written.is_err()))];
    session.allreduce_max(&mut failed)?;
    if failed[0] == 0.0 {
        return Ok(());
    }
    let message = match written {
        Err(e) => format!("{when} could not be written (rank {}): {e:#}", session.rank()),
        Ok(()) => format!(
            "rank {}: stopped with the other ranks (rank 0 could not write {when})",
            session.rank()
        ),
    };
    Err(parallel::Collective::error(message))
}

/// Most particles on one rank over the mean.
fn imbalance(session: &Session, owned: usize) -> Result<f64> {
    let mut n = vec![0.0; session.size()];
    n[session.rank()] = owned as f64;
    session.allreduce_sum(&mut n)?;
    let mean = n.iter().sum::<f64>() / n.len() as f64;
    Ok(if mean > 0.0 {
        n.iter().fold(0.0f64, |m, &c| m.max(c)) / mean
    } else {
        1.0
    })
}

/// One step of this rank's particles with their halo (see `crate::parallel`).
fn step_on_ranks(
    session: &Session,
    solver: &mut Projection<'_>,
    ranks: &mut Ranks,
    state: &mut Particles,
    dt: f64,
) -> Result<StepReport> {
    let halo = Halo::build(session, &ranks.decomp, state, ranks.width)?;
    halo.append(state)?;
    let stepped = solver.step_on(state, dt, Some(&halo));
    parallel::truncate(state, halo.owned);
    ranks.stats.halo += halo.len();
    ranks.stats.owned += halo.owned;
    let mut rep = match stepped {
        Ok(r) => r,
        Err(e) => {
            // A solve that did not converge did so on every rank (the converged
            // reason is global), and a system with no rows has none on any
            // rank: the ranks stop together. Any other error is this rank's
            // alone, and aborts the others (main).
            let together = e.chain().any(|c| {
                c.downcast_ref::<crate::petsc::Error>()
                    .is_some_and(|p| p.call == "KSPSolve" && p.code == 0)
                    || c.downcast_ref::<parallel::Collective>().is_some()
            });
            return Err(if together {
                parallel::Collective::error(format!("{e:#}"))
            } else {
                e
            });
        }
    };
    // Counts over every rank's own particles.
    let mut c = [
        rep.free_surface_count as f64,
        rep.surface_kept_inside as f64,
        rep.wall_crossings as f64,
    ];
    session.allreduce_sum(&mut c)?;
    (rep.free_surface_count, rep.surface_kept_inside, rep.wall_crossings) =
        (c[0] as usize, c[1] as usize, c[2] as usize);
    Ok(rep)
}

/// The particles each rank found inside a wall (its indices), as indices of
/// the whole state on rank 0 (ids; every particle in id order there).
fn inside_wall_ids(session: &Session, state: &Particles, inside: &[usize], total: usize) -> Result<Vec<usize>> {
    let mut count = [inside.len() as f64];
    session.allreduce_sum(&mut count)?;
    if count[0] == 0.0 {
        return Ok(Vec::new());
    }
    let mut flag = vec![0.0; state.len()];
    for &i in inside {
        flag[i] = 1.0;
    }
    let all = parallel::gather_values(session, &state.id, &flag, total)?;
    Ok(all.map_or_else(Vec::new, |a| (0..total).filter(|&k| a[k] == 1.0).collect()))
}

/// The failure hooks: the lowest-id fluid particle of rank `on` (or of the
/// whole run) is moved out of the domain or given a NaN pressure, by the
/// rank that owns it.
fn inject_on_owner(
    session: &Session,
    state: &mut Particles,
    on: Option<usize>,
    escape: bool,
    domain: &crate::geometry::Domain,
) -> Result<()> {
    let mine = (0..state.len())
        .filter(|&i| state.kind[i] == Kind::Fluid)
        .min_by_key(|&i| state.id[i]);
    let target = match on {
        Some(r) => (session.rank() == r).then_some(mine).flatten(),
        None => {
            // The lowest id over the ranks: the largest −id.
            let mut best = [mine.map_or(f64::NEG_INFINITY, |i| -(state.id[i] as f64))];
            session.allreduce_max(&mut best)?;
            mine.filter(|&i| -(state.id[i] as f64) == best[0])
        }
    };
    if let Some(i) = target {
        if escape {
            state.x[i].x = domain.hi.x + 1.0;
        } else {
            state.p[i] = f64::NAN;
        }
    }
    Ok(())
}
