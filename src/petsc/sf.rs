//! A PETSc star forest (`PetscSF`) owning its handle: the general gather and
//! scatter between ranks. Each rank has `roots` (entries it owns) and
//! `leaves` (entries that mirror a root, on this rank or another); a
//! broadcast copies roots to their leaves, a reduction leaves to their roots.
//! Values travel as blocks of `f64` (one block per root or leaf).

use super::error::{check, Error, Result};
use super::session::Session;
use petsc_sys as ffi;
use std::marker::PhantomData;
use std::os::raw::c_void;

pub struct StarForest<'s> {
    raw: ffi::PetscSF,
    roots: usize,
    leaves: usize,
    _s: PhantomData<&'s Session>,
}

/// `block` contiguous doubles as one MPI datatype, freed on drop.
struct BlockType {
    raw: ffi::MPI_Datatype,
    owned: bool,
}

impl BlockType {
    fn new(block: usize) -> Result<BlockType> {
        if block == 1 {
            // SAFETY: returns the predefined handle.
            return Ok(BlockType {
                raw: unsafe { ffi::mpsph_mpi_double() },
                owned: false,
            });
        }
        let n = i32::try_from(block).map_err(|_| Error::invalid("MPI_Type_contiguous", "block too large"))?;
        // SAFETY: zeroed is a valid "no handle yet" value; the call writes it.
        let mut raw: ffi::MPI_Datatype = unsafe { std::mem::zeroed() };
        check("MPI_Type_contiguous", unsafe { ffi::mpsph_type_f64_block(n, &mut raw) })?;
        Ok(BlockType { raw, owned: true })
    }
}

impl Drop for BlockType {
    fn drop(&mut self) {
        if self.owned {
            // SAFETY: a committed type this value created.
            unsafe { ffi::mpsph_type_free(&mut self.raw) };
        }
    }
}

fn petsc_int(call: &'static str, n: usize) -> Result<ffi::PetscInt> {
    ffi::PetscInt::try_from(n).map_err(|_| Error::invalid(call, format!("{n} exceeds PetscInt")))
}

impl<'s> StarForest<'s> {
    /// A forest with `roots` roots on this rank and one leaf per entry of
    /// `remote`, leaf `k` mirroring root `remote[k].1` of rank `remote[k].0`.
    pub fn new(session: &'s Session, roots: usize, remote: &[(usize, usize)]) -> Result<StarForest<'s>> {
        let size = session.size();
        let mut nodes = Vec::with_capacity(remote.len());
        for &(rank, index) in remote {
            if rank >= size {
                return Err(Error::invalid(
                    "PetscSFSetGraph",
                    format!("leaf points at rank {rank} of {size}"),
                ));
            }
            nodes.push(ffi::PetscSFNode {
                rank: rank as ffi::PetscInt,
                index: petsc_int("PetscSFSetGraph", index)?,
            });
        }
        let mut raw: ffi::PetscSF = std::ptr::null_mut();
        // SAFETY: valid communicator; raw receives a new SF, owned by `sf` from here on.
        check("PetscSFCreate", unsafe { ffi::PetscSFCreate(session.comm(), &mut raw) })?;
        let sf = StarForest {
            raw,
            roots,
            leaves: remote.len(),
            _s: PhantomData,
        };
        let (nr, nl) = (
            petsc_int("PetscSFSetGraph", roots)?,
            petsc_int("PetscSFSetGraph", nodes.len())?,
        );
        // SAFETY: sf.raw is valid; leaves are contiguous (ilocal NULL) and the
        // nodes are copied by PETSc.
        unsafe {
            check(
                "PetscSFSetGraph",
                ffi::PetscSFSetGraph(
                    sf.raw,
                    nr,
                    nl,
                    std::ptr::null_mut(),
                    ffi::PetscCopyMode::PETSC_COPY_VALUES,
                    nodes.as_mut_ptr(),
                    ffi::PetscCopyMode::PETSC_COPY_VALUES,
                ),
            )?;
            check("PetscSFSetUp", ffi::PetscSFSetUp(sf.raw))?;
        }
        Ok(sf)
    }

    /// A forest described by its senders: this rank's roots are, for each
    /// `(rank, count)` of `sends` in order, `count` consecutive entries for
    /// that rank. Every rank learns what comes to it
    /// (`PetscCommBuildTwoSided`); its leaves are those entries, by source
    /// rank ascending and in the sender's order, so the layout is the same
    /// whatever order the messages arrive in.
    pub fn from_sends(session: &'s Session, sends: &[(usize, usize)]) -> Result<StarForest<'s>> {
        let mut to_ranks = Vec::with_capacity(sends.len());
        let mut to_data = Vec::with_capacity(2 * sends.len());
        let mut offset = 0usize;
        for &(rank, count) in sends.iter().filter(|s| s.1 > 0) {
            to_ranks.push(rank as i32);
            to_data.push(petsc_int("PetscCommBuildTwoSided", offset)?);
            to_data.push(petsc_int("PetscCommBuildTwoSided", count)?);
            offset += count;
        }
        let roots = offset;
        let mut nfrom: i32 = 0;
        let mut from_ranks: *mut i32 = std::ptr::null_mut();
        let mut from_data: *mut ffi::PetscInt = std::ptr::null_mut();
        // SAFETY: the send arrays hold `to_ranks.len()` entries of 2 PetscInt;
        // PETSc allocates the receive arrays, freed below.
        unsafe {
            check(
                "PetscCommBuildTwoSided",
                ffi::PetscCommBuildTwoSided(
                    session.comm(),
                    2,
                    ffi::mpsph_mpiu_int(),
                    to_ranks.len() as i32,
                    to_ranks.as_ptr(),
                    to_data.as_ptr().cast(),
                    &mut nfrom,
                    &mut from_ranks,
                    (&mut from_data as *mut *mut ffi::PetscInt).cast(),
                ),
            )?;
        }
        let mut from: Vec<(usize, usize, usize)> = (0..nfrom as usize)
            .map(|k| {
                // SAFETY: PETSc returned nfrom ranks and 2 nfrom ints.
                unsafe {
                    (
                        *from_ranks.add(k) as usize,
                        *from_data.add(2 * k) as usize,
                        *from_data.add(2 * k + 1) as usize,
                    )
                }
            })
            .collect();
        // SAFETY: arrays PETSc allocated for this call.
        unsafe {
            ffi::mpsph_petsc_free(from_ranks.cast());
            ffi::mpsph_petsc_free(from_data.cast());
        }
        from.sort_unstable();
        let mut remote = Vec::with_capacity(from.iter().map(|f| f.2).sum());
        for (rank, first, count) in from {
            remote.extend((first..first + count).map(|i| (rank, i)));
        }
        StarForest::new(session, roots, &remote)
    }

    pub fn roots(&self) -> usize {
        self.roots
    }
    pub fn leaves(&self) -> usize {
        self.leaves
    }

    fn lengths(&self, call: &'static str, block: usize, roots: usize, leaves: usize) -> Result<()> {
        if roots != self.roots * block || leaves != self.leaves * block {
            return Err(Error::invalid(
                call,
                format!(
                    "buffers of {roots} and {leaves} values for {} roots and {} leaves of {block}",
                    self.roots, self.leaves
                ),
            ));
        }
        Ok(())
    }

    /// Copies every root's block to its leaves.
    pub fn bcast(&self, block: usize, roots: &[f64], leaves: &mut [f64]) -> Result<()> {
        self.lengths("PetscSFBcastBegin", block, roots.len(), leaves.len())?;
        let ops = [
            ("PetscSFBcastBegin", ffi::PetscSFBcastBegin as SfOp),
            ("PetscSFBcastEnd", ffi::PetscSFBcastEnd as SfOp),
        ];
        self.replace(ops, block, roots, leaves)
    }

    /// Copies every leaf's block to its root (each root with at most one leaf).
    pub fn reduce_replace(&self, block: usize, leaves: &[f64], roots: &mut [f64]) -> Result<()> {
        self.lengths("PetscSFReduceBegin", block, roots.len(), leaves.len())?;
        // SAFETY: returns the predefined handle.
        let op = unsafe { ffi::mpsph_mpi_replace() };
        self.move_with(Self::REDUCE, op, block, leaves, roots)
    }

    /// Each root becomes the largest of itself and its leaves (any number of
    /// leaves a root), value by value.
    pub fn reduce_max(&self, leaves: &[f64], roots: &mut [f64]) -> Result<()> {
        self.lengths("PetscSFReduceBegin", 1, roots.len(), leaves.len())?;
        // SAFETY: returns the predefined handle.
        let op = unsafe { ffi::mpsph_mpi_max() };
        // One double a value: MPI_MAX is defined on MPI_DOUBLE, not on a block type.
        self.move_with(Self::REDUCE, op, 1, leaves, roots)
    }

    const REDUCE: [(&'static str, SfOp); 2] = [
        ("PetscSFReduceBegin", ffi::PetscSFReduceBegin as SfOp),
        ("PetscSFReduceEnd", ffi::PetscSFReduceEnd as SfOp),
    ];

    /// A begin/end pair moving `from` into `to` with `MPI_REPLACE`.
    fn replace(&self, ops: [(&'static str, SfOp); 2], block: usize, from: &[f64], to: &mut [f64]) -> Result<()> {
        // SAFETY: returns the predefined handle.
        let op = unsafe { ffi::mpsph_mpi_replace() };
        self.move_with(ops, op, block, from, to)
    }

    /// A begin/end pair moving `from` into `to`, combined by `op`.
    fn move_with(
        &self,
        ops: [(&'static str, SfOp); 2],
        op: ffi::MPI_Op,
        block: usize,
        from: &[f64],
        to: &mut [f64],
    ) -> Result<()> {
        let unit = BlockType::new(block)?;
        let (f, t) = (from.as_ptr() as *const c_void, to.as_mut_ptr() as *mut c_void);
        // SAFETY: buffers of the lengths the callers checked, alive across begin and end.
        unsafe {
            for (call, sf_op) in ops {
                check(call, sf_op(self.raw, unit.raw, f, t, op))?;
            }
        }
        Ok(())
    }
}

/// `PetscSFBcastBegin` and its kin: (forest, unit, from, to, op).
type SfOp = unsafe extern "C" fn(
    ffi::PetscSF,
    ffi::MPI_Datatype,
    *const c_void,
    *mut c_void,
    ffi::MPI_Op,
) -> ffi::PetscErrorCode;

impl Drop for StarForest<'_> {
    fn drop(&mut self) {
        // SAFETY: the SF this value created.
        unsafe {
            ffi::PetscSFDestroy(&mut self.raw);
        }
    }
}
