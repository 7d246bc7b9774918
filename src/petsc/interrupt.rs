//! A signal as a request to stop: a tiny handler sets a flag that the run
//! loop polls after each step, so the run writes a checkpoint and exits
//! cleanly instead of dying mid-write.
//!
//! Three signals ask: SIGINT (Ctrl-C), SIGTERM (a batch system's or a
//! launcher's "end now": OpenMPI's `mpirun` turns its own Ctrl-C into a
//! SIGTERM to every rank, then a SIGKILL `odls_base_sigkill_timeout`
//! seconds later) and SIGUSR1 (which `mpirun` forwards to every rank as it
//! is: the way to stop a parallel run without a kill deadline). A second
//! signal while the first is being served ends the process at once (exit
//! 128 + signal; files are only ever replaced whole, `crate::output`).
//!
//! PETSc installs its own signal handlers in `PetscInitialize`, so
//! [`install`] must be called after `Session::init` (it replaces PETSc's
//! handlers of these three only). `libc` is not a dependency: `signal(2)`
//! and `_exit(2)` are declared here with their C prototypes.

use std::os::raw::c_int;
use std::sync::atomic::{AtomicI32, Ordering};

/// The signals' numbers on Linux (POSIX leaves them to the platform; SIGUSR1
/// is 30 on the BSDs, where mpsph is not built).
const SIGNALS: [(c_int, &str); 3] = [(2, "SIGINT"), (15, "SIGTERM"), (10, "SIGUSR1")];
/// `SIG_ERR`, `(void (*)(int)) -1`.
const SIG_ERR: usize = usize::MAX;

/// The first signal that asked (0: none).
static REQUESTED: AtomicI32 = AtomicI32::new(0);

extern "C" {
    /// C's `signal`; a handler pointer is returned as an address (same size
    /// and ABI as a function pointer on the platforms mpsph supports).
    fn signal(signum: c_int, handler: extern "C" fn(c_int)) -> usize;
    /// Ends the process without running anything else (async-signal-safe).
    fn _exit(status: c_int) -> !;
}

/// The handler: an atomic swap, or `_exit` on a second signal; both are
/// async-signal-safe.
extern "C" fn on_signal(signum: c_int) {
    if REQUESTED.swap(signum, Ordering::SeqCst) != 0 {
        // SAFETY: `_exit` is async-signal-safe and never returns.
        unsafe { _exit(128 + signum) }
    }
}

/// Installs the handler for SIGINT, SIGTERM and SIGUSR1 (after `Session::init`).
pub fn install() -> std::io::Result<()> {
    for (signum, _) in SIGNALS {
        // SAFETY: `signal` is the C library's, called with a valid signal
        // number and a handler of the C signature that touches only an
        // atomic (or calls `_exit`). It is called from the main thread
        // before any solver work; no Rust state is shared with the handler
        // except the atomic.
        let old = unsafe { signal(signum, on_signal) };
        if old == SIG_ERR {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// The number of the signal that asked first since the handler was
/// installed (0: none).
pub fn requested() -> i32 {
    REQUESTED.load(Ordering::SeqCst)
}

/// One of the signals a run stops at cleanly (SIGINT, SIGTERM, SIGUSR1).
pub fn is_stop_signal(signum: i32) -> bool {
    SIGNALS.iter().any(|x| x.0 == signum)
}

/// "SIGINT" for 2: the name of one of the signals that ask for a stop.
pub fn signal_name(signum: i32) -> &'static str {
    SIGNALS.iter().find(|x| x.0 == signum).map_or("a signal", |x| x.1)
}
