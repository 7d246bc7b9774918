//! The linear solver, in the order of PETSc's KSP tutorials (ex2, ex50):
//! create → operators → `KSPSetFromOptions` last (so the user's options win)
//! → solve → check the converged reason → destroy.

use super::error::{check, Error, Result};
use super::matrix::Matrix;
use super::session::{cstring, Session};
use super::vector::Vector;
use petsc_sys as ffi;
use std::ffi::CStr;
use std::fmt;
use std::os::raw::c_char;
use std::time::Instant;

/// PETSc's `KSPConvergedReason`, kept as the integer PETSc returned (a Rust
/// enum could not hold values a later PETSc adds).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvergedReason(pub i32);

impl ConvergedReason {
    /// PETSc's name for the reason.
    pub fn name(self) -> String {
        let s = match self.0 {
            1 => "CONVERGED_RTOL_NORMAL",
            9 => "CONVERGED_ATOL_NORMAL",
            2 => "CONVERGED_RTOL",
            3 => "CONVERGED_ATOL",
            4 => "CONVERGED_ITS",
            5 => "CONVERGED_CG_NEG_CURVE",
            6 => "CONVERGED_CG_CONSTRAINED",
            7 => "CONVERGED_STEP_LENGTH",
            8 => "CONVERGED_HAPPY_BREAKDOWN",
            0 => "CONVERGED_ITERATING",
            -2 => "DIVERGED_NULL",
            -3 => "DIVERGED_ITS",
            -4 => "DIVERGED_DTOL",
            -5 => "DIVERGED_BREAKDOWN",
            -6 => "DIVERGED_BREAKDOWN_BICG",
            -7 => "DIVERGED_NONSYMMETRIC",
            -8 => "DIVERGED_INDEFINITE_PC",
            -9 => "DIVERGED_NANORINF",
            -10 => "DIVERGED_INDEFINITE_MAT",
            -11 => "DIVERGED_PC_FAILED",
            n => return format!("KSP_REASON_{n}"),
        };
        format!("KSP_{s}")
    }
    pub fn converged(self) -> bool {
        self.0 > 0
    }
}

impl fmt::Display for ConvergedReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name(), self.0)
    }
}

/// What one solve did.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveStats {
    pub iterations: usize,
    pub residual_norm: f64,
    pub reason: ConvergedReason,
    /// `KSPSetUp` wall time: preconditioner setup when the operator changed.
    pub setup_seconds: f64,
    /// `KSPSolve` wall time.
    pub solve_seconds: f64,
}

/// The pressure solve's relative tolerance unless the scene (`[pressure] rtol`)
/// or `-ksp_rtol` says otherwise: the one place this default lives.
pub const PRESSURE_RTOL: f64 = 1e-6;
/// The pressure solve's iteration limit (`-ksp_max_it` overrides).
pub const PRESSURE_MAX_IT: usize = 1000;

/// How a solver starts before the user's options are applied.
#[derive(Clone, Debug)]
pub struct KspConfig {
    /// Options prefix: "" for the pressure solve, "viscous_" for the viscous one.
    pub prefix: String,
    /// CG for a symmetric operator, GMRES otherwise.
    pub symmetric: bool,
    /// BoomerAMG strong threshold (docs/PETSC.md: 0.25 in 2D, 0.5 helps in 3D).
    pub strong_threshold: f64,
    pub rtol: f64,
    pub atol: f64,
    pub max_it: usize,
}

impl KspConfig {
    pub fn pressure(symmetric: bool, three_d: bool) -> KspConfig {
        KspConfig {
            prefix: String::new(),
            symmetric,
            strong_threshold: if three_d { 0.5 } else { 0.25 },
            rtol: PRESSURE_RTOL,
            atol: 1e-50,
            max_it: PRESSURE_MAX_IT,
        }
    }
}

/// A KSP owning its handle.
pub struct Ksp<'s> {
    raw: ffi::KSP,
    session: &'s Session,
    config: KspConfig,
    /// Its defaults, `(-name, value)`, read at each `KSPSetFromOptions`.
    defaults: Vec<(String, String)>,
    /// Global size of the current operator, to reset the KSP when it changes.
    size: Option<usize>,
    /// This rank's rows of the operator it has.
    local_rows: usize,
    from_options_done: bool,
    guess_nonzero: bool,
    /// An operator is set (not released since).
    operators_set: bool,
    last: Option<SolveStats>,
}

impl<'s> Ksp<'s> {
    /// Creates the solver. Its defaults go into the options database only
    /// while it reads them (each one where the user gave no value of their
    /// own: [`Session::with_defaults`]).
    pub fn new(session: &'s Session, config: KspConfig) -> Result<Ksp<'s>> {
        let p = &config.prefix;
        let ksp_type = if config.symmetric { "cg" } else { "gmres" };
        // hypre's recommended 2D settings (docs/PETSC.md: 7 CG iterations, flat in N).
        let defaults = [
            ("ksp_type", ksp_type.to_string()),
            ("pc_type", "hypre".to_string()),
            ("pc_hypre_type", "boomeramg".to_string()),
            ("pc_hypre_boomeramg_coarsen_type", "HMIS".to_string()),
            ("pc_hypre_boomeramg_interp_type", "ext+i".to_string()),
            ("pc_hypre_boomeramg_P_max", "4".to_string()),
            (
                "pc_hypre_boomeramg_strong_threshold",
                config.strong_threshold.to_string(),
            ),
        ]
        .map(|(name, value)| (format!("-{p}{name}"), value))
        .to_vec();
        let raw = Self::create_raw(session, &config)?;
        Ok(Ksp {
            raw,
            session,
            config,
            defaults,
            size: None,
            local_rows: 0,
            from_options_done: false,
            operators_set: false,
            guess_nonzero: false,
            last: None,
        })
    }

    /// From the next solve on, BoomerAMG builds its hierarchies with one level
    /// of aggressive coarsening (`-pc_hypre_boomeramg_agg_nl 1`, unless the
    /// user gave a value): cheaper to build, for more iterations. The better
    /// trade where a new hierarchy is built nearly every solve (a moving free
    /// surface; README, "PETSc options"). Returns false, changing nothing,
    /// where the options have set another preconditioner (before they are
    /// read the default stands, read only by hypre's) or the user (or the
    /// scene) gave the option.
    pub fn coarsen_aggressively(&mut self) -> Result<bool> {
        let name = format!("-{}pc_hypre_boomeramg_agg_nl", self.config.prefix);
        if self.session.has_option(&name)? || (self.from_options_done && self.pc_type()?.as_deref() != Some("hypre")) {
            return Ok(false);
        }
        if !self.defaults.iter().any(|(n, _)| *n == name) {
            self.defaults.push((name, "1".to_string()));
            // Read again (the user's options still win) with the next operator.
            self.from_options_done = false;
        }
        Ok(true)
    }

    /// Reads the options database as the first solve will, on a KSP of the
    /// same prefix made for that and destroyed after: an unknown solver or
    /// preconditioner type, or a bad value, is an error now, before a run
    /// has made or cleared its output folder, rather than at its first step.
    pub fn check_options(&self) -> Result<()> {
        let mut raw = Self::create_raw(self.session, &self.config)?;
        let read = self.session.with_defaults(&self.defaults, || {
            // SAFETY: a valid KSP, ours alone.
            check("KSPSetFromOptions", unsafe { ffi::KSPSetFromOptions(raw) })
        });
        // SAFETY: created above and not used again.
        unsafe { ffi::KSPDestroy(&mut raw) };
        read
    }

    /// `KSPCreate` with the prefix and tolerances of `config`.
    fn create_raw(session: &'s Session, config: &KspConfig) -> Result<ffi::KSP> {
        let mut raw: ffi::KSP = std::ptr::null_mut();
        // SAFETY: valid communicator; raw receives the new KSP.
        check("KSPCreate", unsafe { ffi::KSPCreate(session.comm(), &mut raw) })?;
        let r = (|| {
            if !config.prefix.is_empty() {
                let c = cstring("KSPSetOptionsPrefix", &config.prefix)?;
                // SAFETY: valid KSP, NUL-terminated prefix (PETSc copies it).
                check("KSPSetOptionsPrefix", unsafe {
                    ffi::KSPSetOptionsPrefix(raw, c.as_ptr())
                })?;
            }
            let max_it = super::vector::to_petsc_int("KSPSetTolerances", config.max_it)?;
            // SAFETY: valid KSP; PETSC_DEFAULT keeps PETSc's divergence tolerance.
            check("KSPSetTolerances", unsafe {
                ffi::KSPSetTolerances(raw, config.rtol, config.atol, ffi::PETSC_DEFAULT as f64, max_it)
            })
        })();
        if let Err(e) = r {
            // SAFETY: raw was created above and is not used again.
            unsafe { ffi::KSPDestroy(&mut raw) };
            return Err(e);
        }
        Ok(raw)
    }

    /// Uses `a` as operator and preconditioner matrix. A change of size
    /// (the free surface moved) needs a new KSP: PETSc refuses the new size,
    /// and after `KSPReset` GAMG (3.18) still keeps its old levels
    /// ("Cannot change local size of Amat after use"). The new KSP reads the
    /// options again and keeps the warm-start setting.
    pub fn set_operators(&mut self, a: &Matrix<'s>) -> Result<()> {
        let n = a.global_rows();
        // PETSc keeps an operator's layout: a new global size, or new local
        // sizes on any rank (particles moved between ranks), needs a new KSP
        // (decided together: creating one is collective).
        let mut relaid = [f64::from(u8::from(
            self.size.is_some() && a.ownership().len() != self.local_rows,
        ))];
        if self.session.size() > 1 {
            self.session.allreduce_max(&mut relaid)?;
        }
        self.local_rows = a.ownership().len();
        if self.size.is_some_and(|m| m != n) || relaid[0] > 0.0 {
            let fresh = Self::create_raw(self.session, &self.config)?;
            // SAFETY: the old KSP is ours and replaced at once.
            unsafe { ffi::KSPDestroy(&mut self.raw) };
            self.raw = fresh;
            self.from_options_done = false;
            if self.guess_nonzero {
                self.set_initial_guess_nonzero(true)?;
            }
        }
        self.size = Some(n);
        // SAFETY: valid handles; the KSP takes its own reference to the Mat.
        check("KSPSetOperators", unsafe {
            ffi::KSPSetOperators(self.raw, a.raw, a.raw)
        })?;
        self.operators_set = true;
        if !self.from_options_done {
            // SAFETY: valid KSP; last so that command-line options win.
            let raw = self.raw;
            self.session.with_defaults(&self.defaults, || {
                check("KSPSetFromOptions", unsafe { ffi::KSPSetFromOptions(raw) })
            })?;
            self.from_options_done = true;
            self.default_norm()?;
        }
        Ok(())
    }

    /// CG stops on the true residual, `‖b − A x‖ ≤ rtol ‖b‖`, unless
    /// `-{prefix}ksp_norm_type` says otherwise (both solves: the pressure's
    /// and an implicit viscous one). For the pressure that residual is the
    /// divergence (or density) error the corrected velocity keeps, times
    /// ρ/Δt: the quantity the step can use; for the viscous solve, the
    /// momentum balance's. PETSc's default for CG, the preconditioned norm
    /// `‖B r‖`, says nothing about either, and it costs a preconditioner
    /// application before the first test: a warm start that already meets
    /// the tolerance (a flow near rest) paid a V-cycle for nothing; now it
    /// pays one MatMult. Other Krylov methods keep their own default (GMRES
    /// with left preconditioning has no true residual).
    fn default_norm(&mut self) -> Result<()> {
        if self
            .session
            .has_option(&format!("-{}ksp_norm_type", self.config.prefix))?
        {
            return Ok(());
        }
        if self.ksp_type()?.as_deref() == Some("cg") {
            // SAFETY: valid KSP; CG supports this norm with its default (left) preconditioning.
            check("KSPSetNormType", unsafe {
                ffi::KSPSetNormType(self.raw, ffi::KSPNormType::KSP_NORM_UNPRECONDITIONED)
            })?;
        }
        Ok(())
    }

    /// Drops the KSP's reference to its operator (`KSPSetOperators` with
    /// none), so that a matrix the caller no longer holds is freed now rather
    /// than when the next one is set. The preconditioner stays: BoomerAMG
    /// keeps its own copy of the matrix it was built from, and a reused
    /// hierarchy serves the next operator. The layout stays too: the next
    /// operator of the same size goes into this KSP. Call `set_operators`
    /// before the next solve.
    pub fn release_operators(&mut self) -> Result<()> {
        // SAFETY: valid KSP; null operators clear the PC's references (PCSetOperators).
        check("KSPSetOperators", unsafe {
            ffi::KSPSetOperators(self.raw, std::ptr::null_mut(), std::ptr::null_mut())
        })?;
        self.operators_set = false;
        Ok(())
    }

    /// Starts from the values in `x` instead of zero (warm start).
    pub fn set_initial_guess_nonzero(&mut self, nonzero: bool) -> Result<()> {
        self.guess_nonzero = nonzero;
        // SAFETY: valid KSP.
        check("KSPSetInitialGuessNonzero", unsafe {
            ffi::KSPSetInitialGuessNonzero(self.raw, petsc_bool(nonzero))
        })
    }

    /// Keeps the preconditioner (the AMG hierarchy) when the operator's values change.
    pub fn set_reuse_preconditioner(&mut self, reuse: bool) -> Result<()> {
        // SAFETY: valid KSP.
        check("KSPSetReusePreconditioner", unsafe {
            ffi::KSPSetReusePreconditioner(self.raw, petsc_bool(reuse))
        })
    }

    /// Solves `A x = b`. A negative converged reason is an error (PETSc
    /// itself returns success there); the stats stay readable via [`Ksp::last_stats`].
    pub fn solve(&mut self, b: &Vector<'s>, x: &mut Vector<'s>) -> Result<SolveStats> {
        if !self.operators_set || self.size != Some(b.global_len()) || b.global_len() != x.global_len() {
            return Err(Error::invalid(
                "Ksp::solve",
                "vector sizes differ from the operator (call set_operators first)",
            ));
        }
        let t0 = Instant::now();
        // SAFETY: valid KSP with operators set.
        check("KSPSetUp", unsafe { ffi::KSPSetUp(self.raw) })?;
        let setup_seconds = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        // SAFETY: valid handles of the operator's size.
        check("KSPSolve", unsafe { ffi::KSPSolve(self.raw, b.raw, x.raw) })?;
        let solve_seconds = t1.elapsed().as_secs_f64();
        let (mut its, mut rnorm) = (0, 0.0);
        let mut reason = ffi::KSPConvergedReason(0);
        // SAFETY: valid KSP and out-pointers.
        unsafe {
            check("KSPGetIterationNumber", ffi::KSPGetIterationNumber(self.raw, &mut its))?;
            check("KSPGetResidualNorm", ffi::KSPGetResidualNorm(self.raw, &mut rnorm))?;
            check(
                "KSPGetConvergedReason",
                ffi::KSPGetConvergedReason(self.raw, &mut reason),
            )?;
        }
        let stats = SolveStats {
            iterations: its as usize,
            residual_norm: rnorm,
            reason: ConvergedReason(reason.0),
            setup_seconds,
            solve_seconds,
        };
        self.last = Some(stats.clone());
        if !stats.reason.converged() {
            return Err(Error::invalid(
                "KSPSolve",
                format!(
                    "the {} solve did not converge: {} after {} iterations, residual norm {:.3e}",
                    self.describe().unwrap_or_default(),
                    stats.reason,
                    stats.iterations,
                    stats.residual_norm
                ),
            ));
        }
        Ok(stats)
    }

    pub fn last_stats(&self) -> Option<&SolveStats> {
        self.last.as_ref()
    }

    /// "cg + hypre", the types in effect after the options were applied.
    pub fn describe(&self) -> Result<String> {
        let unset = || "(unset)".to_string();
        Ok(format!(
            "{}{} + {}",
            self.config.prefix,
            self.ksp_type()?.unwrap_or_else(unset),
            self.pc_type()?.unwrap_or_else(unset)
        ))
    }

    /// The preconditioner's type, if one is set.
    fn pc_type(&self) -> Result<Option<String>> {
        let mut pt: *const c_char = std::ptr::null();
        let mut pc: ffi::PC = std::ptr::null_mut();
        // SAFETY: valid KSP; the type string is owned by PETSc.
        unsafe {
            check("KSPGetPC", ffi::KSPGetPC(self.raw, &mut pc))?;
            check("PCGetType", ffi::PCGetType(pc, &mut pt))?;
        }
        Ok(petsc_string(pt))
    }

    /// The KSP's type, if one is set.
    fn ksp_type(&self) -> Result<Option<String>> {
        let mut kt: *const c_char = std::ptr::null();
        // SAFETY: valid KSP; the type string is owned by PETSc.
        check("KSPGetType", unsafe { ffi::KSPGetType(self.raw, &mut kt) })?;
        Ok(petsc_string(kt))
    }

    pub fn session(&self) -> &'s Session {
        self.session
    }
}

impl Drop for Ksp<'_> {
    fn drop(&mut self) {
        // SAFETY: we own raw.
        unsafe {
            ffi::KSPDestroy(&mut self.raw);
        }
    }
}

/// A string PETSc owns (a type name), copied; `None` for a null pointer.
fn petsc_string(p: *const c_char) -> Option<String> {
    // SAFETY: a non-null pointer from PETSc is a NUL-terminated string it owns, read at once.
    (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
}

fn petsc_bool(b: bool) -> ffi::PetscBool {
    if b {
        ffi::PetscBool::PETSC_TRUE
    } else {
        ffi::PetscBool::PETSC_FALSE
    }
}
