//! Running the `mpsph` binary from integration tests: each run is its own
//! process, so PETSc (not thread safe) never sees two test threads.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn mpsph() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mpsph"));
    c.env_remove("PETSC_OPTIONS");
    c
}

/// Runs and returns (success, stdout, stderr).
pub fn run(cmd: &mut Command) -> (bool, String, String) {
    let Output { status, stdout, stderr } = cmd.output().expect("spawn mpsph");
    let mut stderr = String::from_utf8_lossy(&stderr).into_owned();
    if cmd.get_program() == "timeout" && status.code() == Some(124) {
        // `timeout` exits 124 when it killed the command: say so, or the test shows no reason.
        stderr.push_str(&format!(
            "\n(killed by `timeout` after {MPIRUN_LIMIT_S} s: taken for a hang)"
        ));
    }
    (status.success(), String::from_utf8_lossy(&stdout).into_owned(), stderr)
}

/// How long a test's `mpirun` may take before it is taken for a hang and
/// killed: a guard, not a timing. The runs take seconds to a minute alone;
/// 3 ranks beside the other tests on CI's 2 cores took over 120 s once.
pub const MPIRUN_LIMIT_S: u32 = 600;

/// A fresh folder under the target directory for one test's files.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The shipped scene `cases/<name>.toml` with `line` added at the top of
/// its `[table]`, written into a scratch folder of its own as `<tag>.toml`.
pub fn shipped_scene_with(name: &str, table: &str, line: &str, tag: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(format!("{name}.toml"));
    let base = std::fs::read_to_string(&path).unwrap();
    let head = format!("[{table}]\n");
    assert!(base.contains(&head), "{name}.toml has no [{table}] table");
    let file = scratch(tag).join(format!("{tag}.toml"));
    std::fs::write(&file, base.replacen(&head, &format!("{head}{line}\n"), 1)).unwrap();
    file
}

/// A shipped scene (`cases/<name>.toml`) with the line that sets `key`
/// left out, written into the scratch folder `tag`.
pub fn shipped_scene_without(name: &str, key: &str, tag: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(format!("{name}.toml"));
    let base = std::fs::read_to_string(&path).unwrap();
    let sets = |l: &str| l.split('=').next().unwrap_or("").trim() == key;
    assert_eq!(
        base.lines().filter(|l| sets(l)).count(),
        1,
        "{name}.toml sets `{key}` not once"
    );
    let text: String = base.lines().filter(|l| !sets(l)).map(|l| format!("{l}\n")).collect();
    let file = scratch(tag).join(format!("{tag}.toml"));
    std::fs::write(&file, text).unwrap();
    file
}

/// The checkpoint files (`*.ckpt`) in `dir`.
pub fn checkpoints_in(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ckpt"))
        .collect()
}

/// The file of the last frame a run wrote into `dir` (by its `frames.pvd`).
pub fn last_frame(dir: &Path) -> PathBuf {
    let pvd = mpsph::output::Pvd::read(&dir.join("frames.pvd")).unwrap();
    dir.join(&pvd.entries().last().unwrap().1)
}

pub fn read_json(path: &Path) -> serde_json::Value {
    let s = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    serde_json::from_str(&s).unwrap_or_else(|e| panic!("parse {}: {e}", path.display()))
}

/// `timeout MPIRUN_LIMIT_S mpirun -n ranks mpsph`, in the environment mpirun needs as
/// root in a container (docs/PETSC.md).
pub fn mpirun(ranks: usize) -> Command {
    let mut c = Command::new("timeout");
    c.args([MPIRUN_LIMIT_S.to_string().as_str(), "mpirun"]);
    mpirun_setup(&mut c, ranks);
    c
}

/// `mpirun LAUNCHER_ARGS -n ranks mpsph` without the time limit, for a test
/// that signals `mpirun` itself (the child's id is then mpirun's).
pub fn mpirun_direct(ranks: usize, launcher_args: &[&str]) -> Command {
    let mut c = Command::new("mpirun");
    c.args(launcher_args);
    mpirun_setup(&mut c, ranks);
    c
}

fn mpirun_setup(c: &mut Command, ranks: usize) {
    c.args(["--oversubscribe", "-n", &ranks.to_string(), env!("CARGO_BIN_EXE_mpsph")]);
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
        .env_remove("PETSC_OPTIONS");
}

/// A metric of a run's summary (`summary["metrics"][key]`).
pub fn metric(s: &serde_json::Value, key: &str) -> f64 {
    s["metrics"][key]
        .as_f64()
        .unwrap_or_else(|| panic!("metric {key} missing in {s}"))
}
