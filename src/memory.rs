//! The C allocator's settings in a process that links Debian's PETSc.
//!
//! A library that comes with Debian's PETSc 3.18 (`libsuperlu_dist.so.8`,
//! in a constructor that runs before `main`) turns off glibc's `mmap` of
//! large blocks and its trimming of the heap: `mallopt(M_MMAP_MAX, 0)` and
//! `mallopt(M_TRIM_THRESHOLD, -1)` (found with a breakpoint on `mallopt`).
//! Every array then comes from the heap, and memory once freed is never
//! given back: the resident size is the high-water mark of everything ever
//! allocated, holes included. At 10⁶ Taylor–Green particles 110–150 MB of
//! the heap were free but still resident.
//!
//! [`restore_allocator`] puts large blocks back on `mmap`, so that freeing an
//! array returns its pages at once and the resident size follows what is in
//! use. Nothing mpsph runs needs the heap kept (no RDMA registration cache:
//! one machine's shared memory, or TCP).

/// Blocks of at least this many bytes are mapped on their own (and unmapped
/// when freed): a per-particle array from about 10⁵ particles up. A fixed
/// threshold (glibc otherwise raises its own up to 32 MiB as blocks are
/// freed, which would put the arrays of 10⁶ particles back on the heap).
pub const MMAP_THRESHOLD: i32 = 1 << 20;

/// Undoes what the library's constructor set (see the module's note): large
/// blocks on `mmap` again (glibc's own limit of 65,536 maps), a fixed
/// `MMAP_THRESHOLD`, and the top of the heap trimmed past twice that.
/// `main` calls it first. Returns whether glibc took all three settings.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn restore_allocator() -> bool {
    // glibc's <malloc.h>.
    const M_TRIM_THRESHOLD: std::os::raw::c_int = -1;
    const M_MMAP_THRESHOLD: std::os::raw::c_int = -3;
    const M_MMAP_MAX: std::os::raw::c_int = -4;
    extern "C" {
        fn mallopt(param: std::os::raw::c_int, value: std::os::raw::c_int) -> std::os::raw::c_int;
    }
    // SAFETY: mallopt only sets the allocator's parameters (1 on success).
    unsafe {
        mallopt(M_MMAP_MAX, 65_536) == 1
            && mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
            && mallopt(M_TRIM_THRESHOLD, 2 * MMAP_THRESHOLD) == 1
    }
}

/// Other C libraries: nothing to undo.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn restore_allocator() -> bool {
    true
}
