//! `mpsph compare`: one scene with several PETSc option sets for the
//! pressure solve; per set the KSP iterations, preconditioner setup and
//! solve time, run time, final error, and failures with their converged
//! reason and the `mpsph resolve` command for the dumped system.
//!
//! The solvers file holds one set a line, `name: options` (plain PETSc
//! options); `#` starts a comment, blank lines are skipped. Each set is a
//! subprocess `mpsph run` (`study::run_point`).

use super::run::MethodChoice;
use crate::output::{write_atomic, OutputFolder};
use crate::plot::{line_plot, Series};
use crate::scene::Scene;
use crate::study::{self, cell, run_point, slug, PointOutcome, Table};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// Scene file (`cases/*.toml`).
    pub scene: PathBuf,
    /// The option sets, one a line: `name: -ksp_type cg -pc_type hypre` (e.g. `cases/solvers/default.txt`).
    #[arg(long)]
    pub solvers: PathBuf,
    /// Run only these sets (names from the file).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Operators: MPS, ISPH, or the ISPH twin (default: the scene's).
    #[arg(long, value_enum)]
    pub method: Option<MethodChoice>,
    /// Override the particle spacing l0 [m].
    #[arg(long, allow_negative_numbers = true)]
    pub spacing: Option<f64>,
    /// Override the end time [s].
    #[arg(long, allow_negative_numbers = true)]
    pub end: Option<f64>,
    /// Stop each run after this many steps.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Output folder (default `runs/compare_<scene name>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the output of an earlier comparison in that folder.
    #[arg(long)]
    pub force: bool,
}

/// One option set of a solvers file.
#[derive(Clone, Debug, PartialEq)]
pub struct OptionSet {
    pub name: String,
    pub options: Vec<String>,
}

/// Parses a solvers file (see the module's doc); errors name the file and line.
pub fn parse_solvers(path: &Path, text: &str) -> Result<Vec<OptionSet>> {
    let mut sets: Vec<OptionSet> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let at = || format!("{} line {}", path.display(), k + 1);
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let Some((name, opts)) = line.split_once(':') else {
            bail!("{}: expected `name: PETSc options`, found `{line}`", at());
        };
        let name = name.trim();
        if !crate::study::point::is_folder_name(name) {
            bail!(
                "{}: the set name `{name}` must be letters, digits, `-`, `_`, `.`, `+`, not only dots (it names a folder)",
                at()
            );
        }
        // Each set's runs go in a folder of its name, beside the comparison's own files.
        if ["compare.md", "compare.csv"].contains(&name) || name.starts_with("plot_") {
            bail!(
                "{}: the set name `{name}` is taken by the comparison's own files (compare.md, compare.csv, plot_*.png)",
                at()
            );
        }
        if sets.iter().any(|s| s.name == name) {
            bail!("{}: the set `{name}` is named twice", at());
        }
        let options: Vec<String> = opts.split_whitespace().map(String::from).collect();
        if let Some(o) = options.first().filter(|o| !o.starts_with('-')) {
            bail!("{}: the options of `{name}` start with `{o}`, not a `-option`", at());
        }
        sets.push(OptionSet {
            name: name.to_string(),
            options,
        });
    }
    if sets.is_empty() {
        bail!("{} holds no option set (`name: PETSc options` lines)", path.display());
    }
    Ok(sets)
}

pub fn run(args: &CompareArgs, petsc: &[String]) -> Result<()> {
    let text = std::fs::read_to_string(&args.solvers)
        .with_context(|| format!("cannot read the solvers file {}", args.solvers.display()))?;
    let mut sets = parse_solvers(&args.solvers, &text)?;
    if !args.only.is_empty() {
        if let Some(m) = args.only.iter().find(|o| !sets.iter().any(|s| &&s.name == o)) {
            bail!("--only: no set `{m}` in {}", args.solvers.display());
        }
        sets.retain(|s| args.only.contains(&s.name));
    }
    // What every set's run is given: checked once, not failed by every set.
    for (what, v) in [("--spacing", args.spacing), ("--end", args.end)] {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
            bail!("{what} {v}: give a positive number");
        }
    }
    if args.max_steps == Some(0) {
        bail!("--max-steps 0: give a number of steps ≥ 1 (or leave it out to run to the end)");
    }
    let scene = Scene::load(&args.scene)?;
    let Some(&metric) = study::error_metrics(&scene.case).first() else {
        bail!(
            "{}: this scene has no reference, so there is no error to compare solvers on",
            args.scene.display()
        );
    };
    let stem = args
        .scene
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("compare_{stem}")));
    let folder = OutputFolder::create(&out, args.force)?;
    let mut run_args = Vec::new();
    if let Some(m) = args.method {
        let name = m
            .to_possible_value()
            .map(|p| p.get_name().to_string())
            .unwrap_or_default();
        run_args.extend(["--method".to_string(), name]);
    }
    for (flag, v) in [
        ("--spacing", args.spacing.map(|x| format!("{x:e}"))),
        ("--end", args.end.map(|x| x.to_string())),
        ("--max-steps", args.max_steps.map(|x| x.to_string())),
    ] {
        if let Some(v) = v {
            run_args.extend([flag.to_string(), v]);
        }
    }

    let mut results: Vec<(OptionSet, PointOutcome)> = Vec::new();
    for (k, set) in sets.iter().enumerate() {
        let mut opts = set.options.clone();
        opts.extend(petsc.iter().cloned());
        let o = run_point(&args.scene, &out.join(slug(&set.name)?), &run_args, &opts)?;
        eprintln!(
            "[{}/{}] {}: {}",
            k + 1,
            sets.len(),
            set.name,
            match &o.failure {
                None => format!(
                    "{:.2} s, {metric} = {}",
                    o.run_seconds(),
                    cell(o.number(&["metrics", metric]))
                ),
                Some(_) => format!("FAILED ({})", o.ksp_reason.as_deref().unwrap_or("see the table")),
            }
        );
        results.push((set.clone(), o));
    }

    let table = compare_table(&results, metric);
    write_atomic(&out.join("compare.csv"), table.to_csv().as_bytes())?;
    let mut md = format!(
        "# Solver comparison on {}\n\nPer set: KSP iterations per step (mean, max), summed PC setup and solve time, \
         time loop wall time, final {metric}.\n\n{}",
        args.scene.display(),
        table.to_markdown()
    );
    let failures: Vec<&(OptionSet, PointOutcome)> = results.iter().filter(|r| !r.1.ok()).collect();
    if !failures.is_empty() {
        md.push_str("\nFailures:\n\n");
        for (s, o) in failures {
            md.push_str(&format!("- `{}`: {}\n", s.name, o.failure.as_deref().unwrap_or("")));
            if let Some(c) = &o.resolve_command {
                md.push_str(&format!("  re-solve: `{c}`\n"));
            }
        }
    }
    let per_step = |f: &dyn Fn(&study::StepRow) -> f64| -> Vec<Series> {
        results
            .iter()
            .map(|(s, o)| Series {
                label: s.name.clone(),
                points: o.steps.iter().map(|r| (r.step as f64, f(r))).collect(),
                markers: false,
            })
            .collect()
    };
    let mut cumulative = per_step(&|r| r.step_s);
    for s in &mut cumulative {
        let mut acc = 0.0;
        for p in &mut s.points {
            acc += p.1;
            p.1 = acc;
        }
    }
    let plots: [(&str, &str, &str, Vec<Series>, bool); 3] = [
        (
            "step_time",
            "time per step",
            "step wall time [s]",
            per_step(&|r| r.step_s),
            true,
        ),
        (
            "cumulative_time",
            "time of the steps so far",
            "wall time [s]",
            cumulative,
            false,
        ),
        (
            "iterations",
            "KSP iterations per step",
            "KSP iterations",
            per_step(&|r| r.ksp_its as f64),
            true,
        ),
    ];
    for (name, title, ylabel, series, log_y) in plots {
        let path = folder.plot_path(name);
        match line_plot(
            &path,
            &format!("{stem}: {title}"),
            "step",
            ylabel,
            &series,
            false,
            log_y,
        ) {
            Ok(()) => md.push_str(&format!(
                "\n![{title}]({})\n",
                path.file_name().unwrap_or_default().to_string_lossy()
            )),
            Err(e) => eprintln!("WARNING: no plot of {title}: {e:#}"),
        }
    }
    write_atomic(&out.join("compare.md"), md.as_bytes())?;
    println!("{md}");
    if results.iter().all(|r| !r.1.ok()) {
        bail!("every option set failed (see {})", out.join("compare.md").display());
    }
    Ok(())
}

fn compare_table(results: &[(OptionSet, PointOutcome)], metric: &str) -> Table {
    let mut t = Table::new(&[
        "set", "status", "steps", "its_mean", "its_max", "setup_s", "solve_s", "run_s", metric, "reason", "options",
    ]);
    for (s, o) in results {
        let n = o.steps.len();
        let its: usize = o.steps.iter().map(|r| r.ksp_its).sum();
        let max = o.steps.iter().map(|r| r.ksp_its).max();
        let sum = |f: fn(&study::StepRow) -> f64| o.steps.iter().map(f).fold(0.0, |a, b| a + b);
        t.push(vec![
            s.name.clone(),
            if o.ok() { "ok" } else { "FAILED" }.into(),
            n.to_string(),
            if n > 0 {
                format!("{:.1}", its as f64 / n as f64)
            } else {
                "—".into()
            },
            max.map_or("—".into(), |m| m.to_string()),
            format!("{:.3}", sum(|r| r.setup_s)),
            format!("{:.3}", sum(|r| r.solve_s)),
            format!("{:.3}", o.run_seconds()),
            cell(o.number(&["metrics", metric])),
            match (&o.ksp_reason, &o.failure) {
                (Some(r), _) => r.clone(),
                (None, Some(f)) => study::point::petsc_error(f).unwrap_or_else(|| f.clone()),
                (None, None) => String::new(),
            },
            s.options.join(" "),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solvers_files_parse_and_errors_name_the_line() {
        let p = Path::new("sets.txt");
        let s = parse_solvers(
            p,
            "# sets\namg-cg: -ksp_type cg -pc_type hypre\n\n  mumps : -pc_type lu # direct\n",
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].options, ["-ksp_type", "cg", "-pc_type", "hypre"]);
        assert_eq!(s[1].name, "mumps");
        let e = parse_solvers(p, "a: -x\na: -y\n").unwrap_err().to_string();
        assert!(e.contains("sets.txt line 2") && e.contains("twice"), "{e}");
        let e = parse_solvers(p, "a -x\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("name: PETSc options"), "{e}");
        let e = parse_solvers(p, "a/b: -x\n").unwrap_err().to_string();
        assert!(e.contains("a/b"), "{e}");
        assert!(parse_solvers(p, "# nothing\n").is_err());
        // Names of the comparison's own files, or of no folder: refused at their line.
        for bad in ["compare.md", "compare.csv", "plot_iterations.png", "..", "."] {
            let e = parse_solvers(p, &format!("ok: -x\n{bad}: -y\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("sets.txt line 2") && e.contains(bad), "{bad}: {e}");
        }
    }
}
