//! One PETSc session per process: options go in before `PetscInitialize`,
//! `PetscFinalize` runs when the [`Session`] is dropped, and every PETSc
//! object borrows the session so that none outlives it.

use super::error::{check, Error, Result};
use petsc_sys as ffi;
use std::cell::RefCell;
use std::ffi::{CStr, CString};
use std::marker::PhantomData;
use std::os::raw::{c_char, c_int};
use std::sync::atomic::{AtomicBool, Ordering};

static STARTED: AtomicBool = AtomicBool::new(false);

const HELP: &CStr = c"mpsph: MPS and ISPH particle flows; PETSc options follow `--` on the mpsph command line.\n\
The pressure solve reads unprefixed options (-ksp_type, -pc_type, ...); an implicit viscous solve reads -viscous_*.\n";

/// The PETSc (and MPI) session of this process.
///
/// Not `Send`: PETSc is not thread safe, so all calls stay on the thread that
/// initialised it.
pub struct Session {
    rank: usize,
    size: usize,
    /// argv handed to PetscInitialize: PETSc keeps pointers into it.
    _argv: Vec<CString>,
    _argv_ptrs: Vec<*mut c_char>,
    /// Options of finished scenes that no solver read ([`SceneOptions`]).
    unused_scene_options: RefCell<Vec<String>>,
    _not_send: PhantomData<*const ()>,
}

impl Session {
    /// Starts PETSc with `options` (what followed `--` on the command line).
    /// PETSc also reads `PETSC_OPTIONS` and `-options_file FILE`, as usual.
    ///
    /// Only one session may exist per process, ever (MPI cannot restart).
    pub fn init(options: &[String]) -> Result<Session> {
        if STARTED.swap(true, Ordering::SeqCst) {
            return Err(Error::invalid(
                "Session::init",
                "PETSc was already initialised in this process (one session per process)",
            ));
        }
        check_options(options)?;
        let mut argv: Vec<CString> = Vec::with_capacity(options.len() + 1);
        argv.push(CString::new("mpsph").expect("static"));
        for o in options {
            argv.push(
                CString::new(o.as_str())
                    .map_err(|_| Error::invalid("Session::init", format!("PETSc option {o:?} contains a NUL byte")))?,
            );
        }
        let mut ptrs: Vec<*mut c_char> = argv.iter().map(|c| c.as_ptr() as *mut c_char).collect();
        ptrs.push(std::ptr::null_mut());
        let mut argc = argv.len() as c_int;
        let mut argv_p = ptrs.as_mut_ptr();
        // SAFETY: argc/argv describe NUL-terminated strings kept alive in the
        // returned Session (PETSc keeps the pointers); HELP is static.
        let rc = unsafe { ffi::PetscInitialize(&mut argc, &mut argv_p, std::ptr::null(), HELP.as_ptr()) };
        check("PetscInitialize", rc).map_err(|e| {
            Error::invalid(
                "PetscInitialize",
                format!(
                    "{e} (PETSc did not start: look at the options after `--`, PETSC_OPTIONS and any -options_file)"
                ),
            )
        })?;
        // SAFETY: PETSc is initialised; the handler has the required signature
        // and needs no context.
        check("PetscPushErrorHandler", unsafe {
            ffi::PetscPushErrorHandler(Some(super::error::record_error), std::ptr::null_mut())
        })?;
        let (mut rank, mut size) = (0 as c_int, 0 as c_int);
        // SAFETY: PETSC_COMM_WORLD is valid after PetscInitialize.
        unsafe {
            let comm = ffi::mpsph_comm_world();
            check("MPI_Comm_rank", ffi::MPI_Comm_rank(comm, &mut rank))?;
            check("MPI_Comm_size", ffi::MPI_Comm_size(comm, &mut size))?;
        }
        Ok(Session {
            rank: rank as usize,
            size: size as usize,
            _argv: argv,
            _argv_ptrs: ptrs,
            unused_scene_options: RefCell::new(Vec::new()),
            _not_send: PhantomData,
        })
    }

    /// The options this session was started with (what followed `--`; not
    /// `PETSC_OPTIONS` or an options file), to name them in a command to repeat.
    pub fn command_line_options(&self) -> Vec<String> {
        self._argv[1..]
            .iter()
            .map(|c| c.to_string_lossy().into_owned())
            .collect()
    }

    /// This process's rank in `PETSC_COMM_WORLD`.
    pub fn rank(&self) -> usize {
        self.rank
    }
    /// The number of ranks in `PETSC_COMM_WORLD`.
    pub fn size(&self) -> usize {
        self.size
    }
    pub(crate) fn comm(&self) -> ffi::MPI_Comm {
        // SAFETY: valid while the session lives.
        unsafe { ffi::mpsph_comm_world() }
    }

    /// True when `name` (with its leading `-`) is in the options database.
    pub fn has_option(&self, name: &str) -> Result<bool> {
        let c = cstring("PetscOptionsHasName", name)?;
        let mut set = ffi::PetscBool::PETSC_FALSE;
        // SAFETY: NULL selects the global database; c is NUL-terminated.
        check("PetscOptionsHasName", unsafe {
            ffi::PetscOptionsHasName(std::ptr::null_mut(), std::ptr::null(), c.as_ptr(), &mut set)
        })?;
        Ok(set == ffi::PetscBool::PETSC_TRUE)
    }

    /// The value of option `name`, if it was given.
    pub fn option_value(&self, name: &str) -> Result<Option<String>> {
        let c = cstring("PetscOptionsGetString", name)?;
        let mut buf = vec![0 as c_char; 1024];
        let mut set = ffi::PetscBool::PETSC_FALSE;
        // SAFETY: buf has the stated length; PETSc NUL-terminates within it.
        check("PetscOptionsGetString", unsafe {
            ffi::PetscOptionsGetString(
                std::ptr::null_mut(),
                std::ptr::null(),
                c.as_ptr(),
                buf.as_mut_ptr(),
                buf.len(),
                &mut set,
            )
        })?;
        if set != ffi::PetscBool::PETSC_TRUE {
            return Ok(None);
        }
        // SAFETY: NUL-terminated by PETSc inside buf.
        Ok(Some(
            unsafe { CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned(),
        ))
    }

    /// Runs `f` (a `*SetFromOptions`) with the `(name, value)` defaults in
    /// the options database wherever neither the user nor the scene gave
    /// the name, and takes them out again after: a default is read by the
    /// object it is for, and a later one in the same process (the step
    /// bench's next scene, a 2D solver after a 3D one) does not take it for
    /// an option that was given.
    pub fn with_defaults<T>(&self, defaults: &[(String, String)], f: impl FnOnce() -> Result<T>) -> Result<T> {
        let mut set = Vec::new();
        for (name, value) in defaults {
            if self.set_unless_given(name, Some(value))? {
                set.push(cstring("PetscOptionsClearValue", name)?);
            }
        }
        let out = f();
        for name in &set {
            // SAFETY: NULL selects the global database; name is NUL-terminated.
            check("PetscOptionsClearValue", unsafe {
                ffi::PetscOptionsClearValue(std::ptr::null_mut(), name.as_ptr())
            })?;
        }
        out
    }

    /// Puts the options a scene file asks for, `(-name, value or none for a
    /// flag)`, into the options database for as long as the returned scope
    /// lives (a scene's run): each wins over mpsph's defaults, loses to the
    /// user's, and is reported at the end like theirs if no solver read it.
    pub fn scene_options(&self, options: &[(String, Option<String>)]) -> Result<SceneOptions<'_>> {
        let mut scope = SceneOptions {
            session: self,
            set: Vec::new(),
        };
        for (name, value) in options {
            if self.set_unless_given(name, value.as_deref())? {
                let shown = value.as_ref().map_or(name.clone(), |v| format!("{name} {v}"));
                scope.set.push((cstring("PetscOptionsClearValue", name)?, shown));
            }
        }
        Ok(scope)
    }

    /// Sets `name` (to `value`, or as a flag) unless it is in the database;
    /// true when it was set.
    fn set_unless_given(&self, name: &str, value: Option<&str>) -> Result<bool> {
        if self.has_option(name)? {
            return Ok(false);
        }
        let n = cstring("PetscOptionsSetValue", name)?;
        let v = value.map(|v| cstring("PetscOptionsSetValue", v)).transpose()?;
        let v_ptr = v.as_ref().map_or(std::ptr::null(), |v| v.as_ptr());
        // SAFETY: strings NUL-terminated (value may be NULL: a flag); NULL = global database.
        check("PetscOptionsSetValue", unsafe {
            ffi::PetscOptionsSetValue(std::ptr::null_mut(), n.as_ptr(), v_ptr)
        })?;
        Ok(true)
    }

    /// Options given but never read by any PETSc object: PETSc's
    /// `-options_left` list, and a finished scene's options that no solver
    /// read (mpsph's defaults are out of the database once read:
    /// [`Session::with_defaults`]).
    pub fn unused_options(&self) -> Result<Vec<String>> {
        let mut n: ffi::PetscInt = 0;
        let mut names: *mut *mut c_char = std::ptr::null_mut();
        let mut values: *mut *mut c_char = std::ptr::null_mut();
        // SAFETY: PETSc allocates the arrays; we give them back with LeftRestore.
        check("PetscOptionsLeftGet", unsafe {
            ffi::PetscOptionsLeftGet(std::ptr::null_mut(), &mut n, &mut names, &mut values)
        })?;
        let mut out = Vec::new();
        for k in 0..n as usize {
            // SAFETY: k < n entries, each NUL-terminated (values may be NULL).
            let (name, value) = unsafe {
                let nm = CStr::from_ptr(*names.add(k)).to_string_lossy().into_owned();
                let v = *values.add(k);
                let v = (!v.is_null()).then(|| CStr::from_ptr(v).to_string_lossy().into_owned());
                (nm, v)
            };
            let full = if name.starts_with('-') {
                name
            } else {
                format!("-{name}")
            };
            if READ_AT_FINALIZE.iter().any(|o| o.eq_ignore_ascii_case(&full)) {
                continue;
            }
            out.push(match value {
                Some(v) if !v.is_empty() => format!("{full} {v}"),
                _ => full,
            });
        }
        // SAFETY: the arrays PetscOptionsLeftGet returned.
        check("PetscOptionsLeftRestore", unsafe {
            ffi::PetscOptionsLeftRestore(std::ptr::null_mut(), &mut n, &mut names, &mut values)
        })?;
        out.extend(self.unused_scene_options.borrow().iter().cloned());
        Ok(out)
    }

    /// Aborts every rank (after an error on one rank the others would hang).
    pub fn abort(&self, code: i32) -> ! {
        // SAFETY: MPI is initialised; MPI_Abort does not return.
        unsafe {
            ffi::mpsph_abort(code);
        }
        std::process::exit(code)
    }

    /// Sum of `values` over all ranks, in place.
    pub fn allreduce_sum(&self, values: &mut [f64]) -> Result<()> {
        // SAFETY: values is a valid buffer of the given length.
        check("MPI_Allreduce", unsafe {
            ffi::mpsph_allreduce_sum_f64(values.as_mut_ptr(), values.len() as c_int)
        })
    }

    /// Returns on every rank once every rank has called it (a one-number
    /// reduction).
    pub fn barrier(&self) -> Result<()> {
        self.allreduce_max(&mut [0.0])
    }

    /// Maximum of `values` over all ranks, in place.
    pub fn allreduce_max(&self, values: &mut [f64]) -> Result<()> {
        // SAFETY: values is a valid buffer of the given length.
        check("MPI_Allreduce", unsafe {
            ffi::mpsph_allreduce_max_f64(values.as_mut_ptr(), values.len() as c_int)
        })
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // SAFETY: every PETSc object borrows the session, so all are gone.
        let rc = unsafe { ffi::PetscFinalize() };
        if rc != 0 {
            eprintln!("warning: PetscFinalize returned error {rc}");
        }
    }
}

/// Options PETSc reads only in `PetscFinalize`, after the report of the
/// unused ones: given, they are not unused.
const READ_AT_FINALIZE: [&str; 2] = ["-options_left", "-options_view"];

pub(crate) fn cstring(call: &'static str, s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| Error::invalid(call, format!("{s:?} contains a NUL byte")))
}

/// A scene's solver options in the options database ([`Session::scene_options`]),
/// taken out again when it is dropped, so that the next scene in the process
/// does not read them; those no solver read are kept for the end-of-run
/// report ([`Session::unused_options`]).
pub struct SceneOptions<'s> {
    session: &'s Session,
    /// Each option this scope put in, and how the report shows it.
    set: Vec<(CString, String)>,
}

impl Drop for SceneOptions<'_> {
    fn drop(&mut self) {
        for (name, shown) in &self.set {
            let mut used = ffi::PetscBool::PETSC_FALSE;
            // The database keeps a name without its `-`, and PetscOptionsUsed
            // (3.18) compares the name it is given as it is: given `-pc_type`
            // it finds no entry and says unused. PetscOptionsClearValue wants the `-`.
            let with_dash = name.as_bytes_with_nul();
            let bare = CStr::from_bytes_with_nul(with_dash.strip_prefix(b"-").unwrap_or(with_dash)).unwrap_or(name);
            // SAFETY: NULL selects the global database; names are NUL-terminated.
            // A failure here leaves the option in the database (nothing to report it to).
            unsafe {
                if ffi::PetscOptionsUsed(std::ptr::null_mut(), bare.as_ptr(), &mut used) == 0
                    && used != ffi::PetscBool::PETSC_TRUE
                {
                    self.session.unused_scene_options.borrow_mut().push(shown.clone());
                }
                ffi::PetscOptionsClearValue(std::ptr::null_mut(), name.as_ptr());
            }
        }
    }
}

/// What PETSc would pass over or fail on before it can say why: options
/// after `--` begin with an option name (a first word without `-` would be
/// ignored without a word), and an `-options_file` must be readable.
fn check_options(options: &[String]) -> Result<()> {
    if let Some(first) = options.first().filter(|o| !o.starts_with('-')) {
        return Err(Error::invalid(
            "Session::init",
            format!("PETSc options after `--` start with an option name such as -ksp_type: `{first}` is not one"),
        ));
    }
    // PETSC_OPTIONS, which PETSc reads as if given first, by the same rules.
    if let Ok(env) = std::env::var("PETSC_OPTIONS") {
        let words: Vec<String> = env.split_whitespace().map(str::to_string).collect();
        if let Some(first) = words.first().filter(|o| !o.starts_with('-')) {
            return Err(Error::invalid(
                "Session::init",
                format!("PETSC_OPTIONS={env:?} starts with `{first}`, not an option name such as -ksp_type"),
            ));
        }
        check_options_files(&words, "PETSC_OPTIONS:")?;
    }
    check_options_files(options, "PETSc option")
}

/// Each `-options_file F` of `options` names a readable file.
fn check_options_files(options: &[String], source: &str) -> Result<()> {
    for w in options.windows(2).filter(|w| w[0] == "-options_file") {
        if let Err(e) = std::fs::File::open(&w[1]) {
            return Err(Error::invalid(
                "Session::init",
                format!("{source} -options_file {}: cannot read it: {e}", w[1]),
            ));
        }
    }
    if options.last().is_some_and(|o| o == "-options_file") {
        return Err(Error::invalid(
            "Session::init",
            format!("{source} -options_file needs a file name after it"),
        ));
    }
    Ok(())
}
