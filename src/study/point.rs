//! One `mpsph run` as a subprocess: its summary, its per-step solver
//! diagnostics, or the reason it failed.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// One row of a run's `timeseries.csv`, the solver columns only.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRow {
    pub step: usize,
    pub ksp_its: usize,
    pub setup_s: f64,
    pub solve_s: f64,
    pub step_s: f64,
}

/// What one run did.
#[derive(Clone, Debug)]
pub struct PointOutcome {
    /// The run's `summary.json`; `None` when it failed.
    pub summary: Option<serde_json::Value>,
    /// Why it failed: the last line of its standard error.
    pub failure: Option<String>,
    /// PETSc's converged reason (`KSP_DIVERGED_ITS`, …) when a solve failed.
    pub ksp_reason: Option<String>,
    /// The `mpsph resolve` command the run named for its dumped system.
    pub resolve_command: Option<String>,
    /// The solver columns of every completed step.
    pub steps: Vec<StepRow>,
    /// Wall time of the whole process (start-up and output included).
    pub process_seconds: f64,
    /// The command that ran, for the record.
    pub command: String,
}

impl PointOutcome {
    pub fn ok(&self) -> bool {
        self.failure.is_none()
    }
    /// A number of the summary by path (`["metrics", "l1_speed_error"]`).
    pub fn number(&self, path: &[&str]) -> Option<f64> {
        let mut v = self.summary.as_ref()?;
        for k in path {
            v = v.get(k)?;
        }
        v.as_f64()
    }
    /// `wall_seconds` of the run's time loop, or the process time when it failed.
    pub fn run_seconds(&self) -> f64 {
        self.number(&["wall_seconds"]).unwrap_or(self.process_seconds)
    }
}

/// A point's run stopped by SIGINT, SIGTERM or SIGUSR1: the command stops,
/// with the exit status a shell gives a job that signal stopped.
#[derive(Debug)]
pub struct PointInterrupted {
    pub signal: i32,
    pub command: String,
}

impl std::fmt::Display for PointInterrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "`{}` was interrupted ({}): stopped there, the points after it not run",
            self.command,
            crate::petsc::interrupt::signal_name(self.signal)
        )
    }
}

impl std::error::Error for PointInterrupted {}

/// Runs `mpsph run SCENE --out OUT --force --quiet ARGS -- PETSC` with this
/// binary. A run that fails is an outcome, not an error; an error is only a
/// run that could not be started or whose output cannot be read.
pub fn run_point(scene: &Path, out: &Path, args: &[String], petsc: &[String]) -> Result<PointOutcome> {
    let exe = std::env::current_exe().context("cannot find the mpsph binary to run the points")?;
    let mut cmd = Command::new(&exe);
    cmd.arg("run")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(["--force", "--quiet"])
        .args(args);
    if !petsc.is_empty() {
        cmd.arg("--").args(petsc);
    }
    let command = format!(
        "mpsph run {} --out {} --force --quiet {}{}{}",
        scene.display(),
        out.display(),
        args.join(" "),
        if petsc.is_empty() { "" } else { " -- " },
        petsc.join(" ")
    );
    let t0 = Instant::now();
    let output = cmd
        .output()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    let process_seconds = t0.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&output.stderr);
    let series = out.join(crate::output::folder::TIMESERIES);
    let steps = if series.exists() {
        read_steps(&series)?
    } else {
        Vec::new()
    };
    if output.status.success() {
        let summary = crate::output::read_summary(&out.join(crate::output::folder::SUMMARY))?;
        return Ok(PointOutcome {
            summary: Some(summary),
            failure: None,
            ksp_reason: None,
            resolve_command: None,
            steps,
            process_seconds,
            command,
        });
    }
    // A run a signal stopped (Ctrl-C reaches the whole process group): the
    // study or comparison stops with it, rather than going on to the next.
    let signal = output.status.code().map(|c| c - 128);
    if let Some(signal) =
        signal.filter(|s| crate::petsc::interrupt::is_stop_signal(*s) && stderr.contains("interrupted ("))
    {
        return Err(anyhow::Error::new(PointInterrupted { signal, command }));
    }
    let failure = failure_reason(&stderr, output.status);
    Ok(PointOutcome {
        summary: None,
        ksp_reason: ksp_reason(&failure),
        resolve_command: resolve_command(&failure),
        failure: Some(failure),
        steps,
        process_seconds,
        command,
    })
}

/// Why a run failed, from its standard error: the last `error: ` line with
/// the lines that continue it (PETSc's multi-line messages), without PETSc's
/// `at FUNCTION (file:line)` traceback; else the last line.
pub fn failure_reason(stderr: &str, status: std::process::ExitStatus) -> String {
    let lines: Vec<&str> = stderr.lines().collect();
    if let Some(k) = lines.iter().rposition(|l| l.starts_with("error: ")) {
        let mut parts = vec![lines[k]["error: ".len()..].trim()];
        parts.extend(
            lines[k + 1..]
                .iter()
                .map(|l| l.trim())
                .filter(|l| !l.is_empty() && !l.starts_with("at ") && !l.starts_with("WARNING: ")),
        );
        return parts.join(" ");
    }
    let last = lines
        .iter()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map_or("", |l| l.trim());
    match status.code() {
        Some(c) if !last.is_empty() => format!("exit status {c}: {last}"),
        Some(c) => format!("exit status {c}, nothing on standard error"),
        None => format!("killed by a signal ({status})"),
    }
}

/// `KSPSetUp: PETSc error 60` from a message holding `KSPSetUp failed with PETSc error 60: …`.
pub fn petsc_error(message: &str) -> Option<String> {
    let at = message.find(" failed with PETSc error ")?;
    let call = message[..at].rsplit([' ', ':']).next().unwrap_or("");
    let rest = &message[at + " failed with PETSc error ".len()..];
    let code: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    Some(format!("{call}: PETSc error {code}"))
}

/// `KSP_DIVERGED_ITS` from a message holding PETSc's reason name.
pub fn ksp_reason(message: &str) -> Option<String> {
    let at = message.find("KSP_")?;
    let name: String = message[at..]
        .chars()
        .take_while(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || *c == '_')
        .collect();
    Some(name)
}

/// The command after `re-solve with: ` up to its closing parenthesis.
pub fn resolve_command(message: &str) -> Option<String> {
    let from = message.find("re-solve with: ")? + "re-solve with: ".len();
    let rest = &message[from..];
    let end = rest.find(')').unwrap_or(rest.len());
    Some(rest[..end].trim().to_string())
}

/// The solver columns of a run's `timeseries.csv`.
pub fn read_steps(path: &Path) -> Result<Vec<StepRow>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| -> Result<usize> {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{} has no column `{name}`", path.display()))
    };
    let idx = [
        col("step")?,
        col("ksp_its")?,
        col("setup_s")?,
        col("solve_s")?,
        col("step_s")?,
    ];
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let cell = |i: usize| -> Result<f64> {
            let c = cells.get(idx[i]).copied().unwrap_or("");
            c.trim().parse::<f64>().with_context(|| {
                format!(
                    "{} line {}: column `{}` is `{c}`, not a number",
                    path.display(),
                    k + 2,
                    header[idx[i]]
                )
            })
        };
        rows.push(StepRow {
            step: cell(0)? as usize,
            ksp_its: cell(1)? as usize,
            setup_s: cell(2)?,
            solve_s: cell(3)?,
            step_s: cell(4)?,
        });
    }
    Ok(rows)
}

/// A name given to name a folder inside an output folder as it is (a
/// comparison's set, a variant): letters, digits, `-`, `_`, `.`, `+`, and
/// not only dots, so nothing that leads out of it.
pub fn is_folder_name(name: &str) -> bool {
    let ok = |c: char| c.is_ascii_alphanumeric() || "-_.+".contains(c);
    !name.is_empty() && name.chars().all(ok) && !name.chars().all(|c| c == '.')
}

/// A folder name from a label: letters, digits, `-`, `_`, `.`; others become `_`.
pub fn slug(label: &str) -> Result<PathBuf> {
    let s: String = label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.chars().all(|c| c == '.') {
        bail!("`{label}` cannot name a folder");
    }
    Ok(PathBuf::from(s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_and_commands_are_found_in_a_failure_message() {
        let m = "the run stopped: step 1 (t = 1e-4 s) failed: the pressure solve failed; its system is in \
                 r/ppe_failed_A.bin and r/ppe_failed_b.bin (re-solve with: mpsph resolve --matrix r/ppe_failed_A.bin \
                 --rhs r/ppe_failed_b.bin -- -ksp_type richardson): KSPSolve: the richardson + none solve did not \
                 converge: KSP_DIVERGED_ITS (-3) after 2 iterations";
        assert_eq!(ksp_reason(m).as_deref(), Some("KSP_DIVERGED_ITS"));
        assert_eq!(
            resolve_command(m).as_deref(),
            Some("mpsph resolve --matrix r/ppe_failed_A.bin --rhs r/ppe_failed_b.bin -- -ksp_type richardson")
        );
        assert_eq!(ksp_reason("particle 3 left the domain"), None);
        let m = "step 29 failed: the pressure solve failed (re-solve with: x): KSPSetUp failed with PETSc error 60: \
                 Cannot change local size";
        assert_eq!(petsc_error(m).as_deref(), Some("KSPSetUp: PETSc error 60"));
    }

    #[cfg(unix)]
    #[test]
    fn the_reason_is_the_error_block_without_the_traceback() {
        use std::os::unix::process::ExitStatusExt;
        let status = std::process::ExitStatus::from_raw(1 << 8);
        let stderr = "WARNING: option x unused\nerror: KSPSolve failed with PETSc error 83: preonly with a guess\n  \
                      you want Richardson\n    at KSPSolve (itfunc.c:1071)\n";
        assert_eq!(
            failure_reason(stderr, status),
            "KSPSolve failed with PETSc error 83: preonly with a guess you want Richardson"
        );
        assert_eq!(failure_reason("boom\n\n", status), "exit status 1: boom");
    }

    #[test]
    fn slugs_are_folder_names() {
        assert_eq!(slug("mps koshizuka/x").unwrap(), PathBuf::from("mps_koshizuka_x"));
        assert!(slug("..").is_err());
    }
}
