//! The C allocator in a process that links PETSc (see `mpsph::memory`): a
//! library loaded with Debian's PETSc turns glibc's mapping of large blocks
//! off before `main`, and `restore_allocator` turns it back on.
#![cfg(all(target_os = "linux", target_env = "gnu"))]

use mpsph::petsc::Session;

/// glibc's `struct mallinfo2` (<malloc.h>): ten `size_t` counters, the fifth
/// `hblkhd`, the bytes in mapped blocks.
#[repr(C)]
struct MallInfo2([usize; 10]);

extern "C" {
    fn mallinfo2() -> MallInfo2;
}

/// After the restore, a large block is mapped on its own, so that freeing
/// it gives its pages back. (Without the restore this binary maps no block
/// at all: checked by leaving the call out.)
#[test]
fn a_large_block_is_mapped_after_the_restore() {
    // As `mpsph run`: PETSc's libraries loaded, a session open.
    let _session = Session::init(&[]).expect("PetscInitialize");
    assert!(mpsph::memory::restore_allocator(), "glibc refused a setting");
    let block = std::hint::black_box(vec![1u8; 8 << 20]);
    // SAFETY: mallinfo2 only reads the allocator's counters.
    let mapped = unsafe { mallinfo2() }.0[4];
    assert!(
        mapped >= block.len(),
        "{mapped} bytes in mapped blocks while an 8 MiB block is alive"
    );
}
