//! Finds the system PETSc, checks that it is one mpsph can use, compiles the
//! small C shim and generates the bindings.
//!
//! Search order (the PETSc convention): `PETSC_DIR` (+ `PETSC_ARCH`) when set,
//! which then is the only place looked at; otherwise pkg-config `PETSc` on the
//! default search path (Debian's `petsc-dev`).

use std::env;
use std::path::{Path, PathBuf};
use std::process::exit;

const MIN_VERSION: &str = "3.18";
const INSTALL_HINT: &str = "On Debian or Ubuntu, as root:\n    \
     apt-get install petsc-dev libclang-dev pkg-config\n  \
     (or run scripts/install-deps.sh from the mpsph checkout).\n  \
     For a PETSc of your own, set PETSC_DIR (and PETSC_ARCH) to that build.";

fn fail(what: &str) -> ! {
    eprintln!("\nerror: petsc-sys cannot build: {what}\n  {INSTALL_HINT}\n");
    exit(1);
}

/// The pkgconfig folders a `PETSC_DIR`/`PETSC_ARCH` pair may hold.
fn petsc_dir_pkgconfig(dir: &Path, arch: Option<&str>) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(a) = arch.filter(|a| !a.is_empty()) {
        out.push(dir.join(a).join("lib/pkgconfig"));
    }
    out.push(dir.join("lib/pkgconfig"));
    out
}

fn probe_petsc() -> pkg_config::Library {
    let petsc_dir = env::var_os("PETSC_DIR").map(PathBuf::from);
    let petsc_arch = env::var("PETSC_ARCH").ok();
    if let Some(dir) = &petsc_dir {
        let dirs: Vec<PathBuf> = petsc_dir_pkgconfig(dir, petsc_arch.as_deref())
            .into_iter()
            .filter(|d| d.join("PETSc.pc").exists() || d.join("petsc.pc").exists())
            .collect();
        if dirs.is_empty() {
            fail(&format!(
                "PETSC_DIR={} (PETSC_ARCH={}) holds no lib/pkgconfig/PETSc.pc",
                dir.display(),
                petsc_arch.as_deref().unwrap_or("")
            ));
        }
        let joined = env::join_paths(&dirs).expect("pkgconfig path");
        // Only PETSC_DIR is searched for PETSc itself.
        env::set_var("PKG_CONFIG_LIBDIR", &joined);
        env::set_var("PKG_CONFIG_PATH", &joined);
    }
    let mut last_err = String::new();
    for name in ["PETSc", "petsc"] {
        match pkg_config::Config::new()
            .atleast_version(MIN_VERSION)
            .cargo_metadata(true)
            .probe(name)
        {
            Ok(lib) => {
                env::remove_var("PKG_CONFIG_LIBDIR");
                return lib;
            }
            Err(e) => last_err = e.to_string(),
        }
    }
    // Say "too old" when that is the reason.
    if let Ok(v) = pkg_config::get_variable("PETSc", "version") {
        if !v.is_empty() {
            fail(&format!("PETSc {v} found, mpsph needs {MIN_VERSION} or newer"));
        }
    }
    let first = last_err
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with("`"))
        .unwrap_or("")
        .to_string();
    fail(&format!(
        "PETSc (pkg-config module `PETSc`, >= {MIN_VERSION}) was not found ({first})"
    ));
}

/// MPI headers: Debian's PETSc.pc names no MPI include path.
fn probe_mpi() -> Vec<PathBuf> {
    env::remove_var("PKG_CONFIG_LIBDIR");
    for name in ["ompi-c", "mpich", "mpi"] {
        if let Ok(lib) = pkg_config::Config::new().cargo_metadata(true).probe(name) {
            return lib.include_paths;
        }
    }
    Vec::new()
}

/// The `#define`s of petscconf.h that decide whether the bindings are right.
fn check_config(include_paths: &[PathBuf]) -> PathBuf {
    let conf = include_paths
        .iter()
        .map(|p| p.join("petscconf.h"))
        .find(|p| p.exists())
        .unwrap_or_else(|| fail("petscconf.h is not on PETSc's include path"));
    let text = std::fs::read_to_string(&conf).unwrap_or_default();
    let defined = |name: &str| {
        text.lines().any(|l| {
            let mut it = l.split_whitespace();
            it.next() == Some("#define") && it.next() == Some(name)
        })
    };
    if defined("PETSC_USE_COMPLEX") {
        fail(&format!("{} is a complex-valued PETSc; mpsph needs PetscScalar = double (the Debian package petsc-dev, not petsc-complex-dev)", conf.display()));
    }
    if defined("PETSC_USE_64BIT_INDICES") {
        fail(&format!(
            "{} uses 64-bit indices; mpsph is bound to PetscInt = int32",
            conf.display()
        ));
    }
    if !defined("PETSC_USE_REAL_DOUBLE") {
        fail(&format!("{} is not a double-precision PETSc", conf.display()));
    }
    conf
}

fn main() {
    for v in ["PETSC_DIR", "PETSC_ARCH", "PKG_CONFIG_PATH", "PKG_CONFIG_LIBDIR"] {
        println!("cargo:rerun-if-env-changed={v}");
    }
    println!("cargo:rerun-if-changed=wrapper.h");
    println!("cargo:rerun-if-changed=shim.h");
    println!("cargo:rerun-if-changed=shim.c");

    let petsc = probe_petsc();
    let conf = check_config(&petsc.include_paths);
    println!("cargo:rerun-if-changed={}", conf.display());
    let mut includes: Vec<PathBuf> = petsc.include_paths.clone();
    includes.extend(probe_mpi());
    // /usr/include/mumps_seq/mpi.h is a fake sequential MPI: never use it.
    includes.retain(|p| !p.to_string_lossy().contains("mumps_seq"));

    // Metadata for dependents (DEP_PETSC_*): the root crate sets an rpath from it.
    println!("cargo:version={}", petsc.version);
    if let Some(l) = petsc.link_paths.first() {
        println!("cargo:libdir={}", l.display());
    }

    let mut shim = cc::Build::new();
    shim.file("shim.c").warnings(true);
    for i in &includes {
        shim.include(i);
    }
    shim.compile("mpsph_petsc_shim");

    let mut b = bindgen::Builder::default()
        .header("wrapper.h")
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()))
        .layout_tests(true)
        .derive_default(true)
        .default_enum_style(bindgen::EnumVariation::NewType {
            is_bitfield: false,
            is_global: false,
        })
        .size_t_is_usize(true);
    for i in &includes {
        b = b.clang_arg(format!("-I{}", i.display()));
    }
    // What mpsph calls, and nothing else (the types they need follow).
    let functions = [
        "PetscInitialize",
        "PetscInitialized",
        "PetscFinalize",
        "PetscFinalized",
        "PetscPushErrorHandler",
        "PetscPopErrorHandler",
        "PetscErrorMessage",
        "PetscOptions(SetValue|ClearValue|HasName|InsertString|GetString|GetBool|LeftGet|LeftRestore|Used)",
        "PetscLogDefaultBegin",
        "PetscLogView",
        "PetscGetVersion",
        "PetscViewer(BinaryOpen|Destroy)",
        "PetscContainer(Create|SetPointer|SetUserDestroy|Destroy)",
        "PetscObjectCompose",
        "PETSC_VIEWER_STDOUT_",
        "Vec(Create|CreateMPI|SetSizes|SetFromOptions|Destroy|Duplicate|Copy|Set|Norm|Sum|Dot|AXPY|Scale|GetArray|GetArrayRead|RestoreArray|RestoreArrayRead|GetOwnershipRange|GetLocalSize|GetSize|View|Load)",
        "Mat(Create|SetSizes|SetType|SetFromOptions|SetUp|SetOption|SetPreallocationCOO|SetValuesCOO|SeqAIJSetPreallocationCSR|MPIAIJSetPreallocationCSR|CreateSeqAIJWithArrays|CreateMPIAIJWithSplitArrays|AssemblyBegin|AssemblyEnd|GetOwnershipRange|GetSize|GetLocalSize|Destroy|Mult|MultTranspose|CreateVecs|SetNullSpace|SetTransposeNullSpace|View|Load|IsSymmetric|GetInfo)",
        "MatNullSpace(Create|Destroy|Remove|Test)",
        "VecScatter(CreateToAll|Begin|End|Destroy)",
        "KSP(Create|Destroy|SetOperators|SetFromOptions|SetOptionsPrefix|GetOptionsPrefix|SetType|GetType|GetPC|SetUp|Solve|GetIterationNumber|GetResidualNorm|GetConvergedReason|SetInitialGuessNonzero|SetTolerances|GetTolerances|SetReusePreconditioner|SetNormType|Reset)",
        "PC(SetType|GetType|HYPRESetType|SetReusePreconditioner)",
        "PetscSF(Create|Destroy|SetGraph|SetUp|BcastBegin|BcastEnd|ReduceBegin|ReduceEnd)",
        "PetscCommBuildTwoSided",
        "MPI_Comm_rank",
        "MPI_Comm_size",
        "mpsph_.*",
    ];
    for f in functions {
        b = b.allowlist_function(f);
    }
    for v in [
        "PETSC_COMM_WORLD",
        "PETSC_VERSION_(MAJOR|MINOR|SUBMINOR|RELEASE)",
        "PETSC_DECIDE",
        "PETSC_DEFAULT",
        "PETSC_DETERMINE",
        "KSP(CG|GMRES|FGMRES|BCGS|RICHARDSON|PREONLY|MINRES)",
        "PC(HYPRE|NONE|JACOBI|GAMG|ML|LU|ILU|SOR)",
        "MATAIJ",
        "MATMPIAIJ",
        "MATSEQAIJ",
        "PETSC_ERR_.*",
        "NORM_.*",
        "MAT_.*",
        "FILE_MODE_.*",
        "PETSC_(TRUE|FALSE)",
    ] {
        b = b.allowlist_var(v);
    }
    for t in [
        "PetscInt",
        "PetscScalar",
        "PetscReal",
        "PetscBool",
        "PetscErrorCode",
        "PetscErrorType",
        "KSPConvergedReason",
        "InsertMode",
        "NormType",
        "MatOption",
        "PetscFileMode",
        "MatInfoType",
        "ScatterMode",
        "PetscSFNode",
        "PetscCopyMode",
    ] {
        b = b.allowlist_type(t);
    }
    let bindings = b.generate().unwrap_or_else(|e| {
        fail(&format!(
            "bindgen could not read the PETSc headers ({e}); is libclang-dev installed?"
        ))
    });
    let out = PathBuf::from(env::var("OUT_DIR").unwrap()).join("bindings.rs");
    bindings.write_to_file(out).expect("write bindings");
}
