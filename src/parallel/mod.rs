//! Particles divided among MPI ranks (`mpirun -n K mpsph run ...`), the
//! communication through PETSc star forests (`PetscSF`): no message layer
//! of mpsph's own.
//!
//! Each rank owns the particles in its part of the domain
//! ([`Decomposition`], recursive coordinate bisection by particle count).
//! A step runs on the owned particles and a halo ([`Halo`]) of the other
//! ranks' particles within a few search radii of the part: thick enough
//! that every stage before the pressure solve (neighbours, density,
//! viscosity, free surface, divergence, the PPE rows) is exact on the owned
//! particles from one exchange per step, where a one-radius halo would need
//! one exchange per stage. The PPE rows are the owned unknowns, numbered
//! rank after rank; the halo's pressures after the solve come from their
//! owners (a second, one-value exchange). After the step the halo is
//! dropped and particles that crossed into another part move there
//! ([`migrate`]). Measurements are sums and maxima over each rank's own
//! particles, combined by reductions (`CaseMetrics::tally`); output gathers
//! every particle onto rank 0 in id order ([`Gatherer`]): files and
//! checkpoints do not depend on the number of ranks.

pub mod decomposition;
pub mod exchange;

pub use decomposition::Decomposition;
pub use exchange::{gather_values, migrate, owned_part, truncate, Gatherer, Halo};

/// Halo depth in search radii: the stages chained before the pressure solve
/// (density and free surface → unknowns of the neighbours → their PPE
/// columns; viscosity → divergence → source; shifting's gradient of the
/// corrected velocity) read at most this many radii beyond a particle.
pub const HALO_RADII: f64 = 4.0;

/// An error every rank reached together (a failure rank 0 diagnosed and all
/// ranks agreed on, after rank 0 kept the last good state, or one every
/// rank meets by construction, as a system with no rows on any rank): the
/// ranks stop and finalise in order, none aborts the others, and only rank
/// 0 reports.
#[derive(Debug)]
pub struct Collective {
    pub message: String,
}

impl Collective {
    /// `message` as an error every rank reached together.
    pub fn error(message: impl Into<String>) -> anyhow::Error {
        anyhow::Error::new(Collective {
            message: message.into(),
        })
    }

    /// Every rank's outcome of the same step (reading the scene, making the
    /// output folder), made one: every rank goes on, or every rank stops
    /// with an error the others reach together (one reduction; every rank
    /// must call it). Rank 0 says why; another rank that failed where rank 0
    /// did not says its own reason, and the rest that they stopped with it.
    /// Without it, an error every rank met was printed once a rank and
    /// mpirun's abort banner followed; one only some ranks met left the
    /// others waiting in the next collective call.
    pub fn agree<T>(session: &crate::petsc::Session, outcome: anyhow::Result<T>) -> anyhow::Result<T> {
        if session.size() == 1 {
            return outcome;
        }
        let rank = session.rank();
        let failed = outcome.is_err();
        // [any rank failed, rank 0 failed]
        let mut flags = [f64::from(u8::from(failed)), f64::from(u8::from(failed && rank == 0))];
        session.allreduce_max(&mut flags)?;
        match outcome {
            Ok(v) if flags[0] == 0.0 => Ok(v),
            Err(e) if rank == 0 => Err(Collective::error(format!("{e:#}"))),
            Err(e) if flags[1] == 0.0 => Err(Collective::error(format!("rank {rank}: {e:#}"))),
            _ => Err(Collective::error(format!(
                "rank {rank}: stopped with the other ranks ({} says why)",
                if flags[1] > 0.0 {
                    "rank 0"
                } else {
                    "the rank that failed"
                }
            ))),
        }
    }
}

impl std::fmt::Display for Collective {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Collective {}
