//! `mpsph study`: one scene at several resolutions and with several
//! methods, weights, kernels or sources; a table of error against run time,
//! the observed order of convergence per line, and a work–precision plot.
//!
//! `--resolutions N` sets `l0 = L / N` with `L` the case's reference length
//! (`study::reference_length`: Taylor–Green box side, dam-break column
//! width a, hydrostatic depth, Poiseuille channel width). Each point is a
//! subprocess `mpsph run` (`study::run_point`).

use super::run::{MethodChoice, SourceChoice};
use crate::output::{write_atomic, OutputFolder};
use crate::plot::{line_plot, Series};
use crate::scene::Scene;
use crate::study::{self, cell, observed_order, run_point, slug, PointOutcome, Table};
use anyhow::{bail, Result};
use clap::ValueEnum;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Scene file (`cases/*.toml`).
    pub scene: PathBuf,
    /// Particles across the case's reference length, e.g. 16,25,40.
    #[arg(long, value_delimiter = ',', required = true)]
    pub resolutions: Vec<usize>,
    /// Methods, one line each (with each weight, kernel and source).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "mps,isph")]
    pub methods: Vec<MethodChoice>,
    /// MPS weights for mps and isph-twin (default: the scene's).
    #[arg(long, value_delimiter = ',')]
    pub weights: Vec<String>,
    /// SPH kernels for isph (default: the scene's, or Wendland C2).
    #[arg(long, value_delimiter = ',')]
    pub kernels: Vec<String>,
    /// PPE sources (default: the scene's).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub sources: Vec<SourceChoice>,
    /// Override the end time [s].
    #[arg(long, allow_negative_numbers = true)]
    pub end: Option<f64>,
    /// Stop each run after this many steps.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Output folder (default `runs/study_<scene name>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace the output of an earlier study in that folder.
    #[arg(long)]
    pub force: bool,
}

/// One line of the study: a method with its weight or kernel and source.
#[derive(Clone, Debug)]
struct Line {
    method: MethodChoice,
    variant: Option<String>,
    source: Option<SourceChoice>,
}

impl Line {
    fn label(&self) -> String {
        let mut s = name_of(self.method);
        if let Some(v) = &self.variant {
            s = format!("{s} {v}");
        }
        if let Some(src) = self.source {
            s = format!("{s} {}", name_of(src));
        }
        s
    }
    fn run_args(&self) -> Vec<String> {
        let mut a = vec!["--method".to_string(), name_of(self.method)];
        if let Some(v) = &self.variant {
            let flag = if self.method == MethodChoice::Isph {
                "--kernel"
            } else {
                "--weight"
            };
            a.extend([flag.to_string(), v.clone()]);
        }
        if let Some(src) = self.source {
            a.extend(["--source".to_string(), name_of(src)]);
        }
        a
    }
}

/// The command-line name of a clap value.
fn name_of<V: ValueEnum>(v: V) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

fn lines(args: &StudyArgs) -> Vec<Line> {
    let sources: Vec<Option<SourceChoice>> = if args.sources.is_empty() {
        vec![None]
    } else {
        args.sources.iter().copied().map(Some).collect()
    };
    let mut out = Vec::new();
    for &method in &args.methods {
        let list = if method == MethodChoice::Isph {
            &args.kernels
        } else {
            &args.weights
        };
        let variants: Vec<Option<String>> = if list.is_empty() {
            vec![None]
        } else {
            list.iter().cloned().map(Some).collect()
        };
        for v in &variants {
            for &source in &sources {
                out.push(Line {
                    method,
                    variant: v.clone(),
                    source,
                });
            }
        }
    }
    out
}

/// A point of the study and its outcome.
struct Point {
    line: usize,
    n: usize,
    spacing: f64,
    outcome: PointOutcome,
}

pub fn run(args: &StudyArgs, petsc: &[String]) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    let name = args.scene.display().to_string();
    scene.validate(&name)?;
    if args.resolutions.contains(&0) {
        bail!("--resolutions: every resolution must be at least 1 particle across");
    }
    // A repeat would be a second point in the same folder, overwriting the first.
    for (what, repeated) in [
        ("--resolutions", has_repeat(&args.resolutions)),
        ("--methods", has_repeat(&args.methods)),
        ("--weights", has_repeat(&args.weights)),
        ("--kernels", has_repeat(&args.kernels)),
        ("--sources", has_repeat(&args.sources)),
    ] {
        if repeated {
            bail!("{what}: a value is given twice (each would be a run in the same folder)");
        }
    }
    // A list no chosen method reads would be ignored without a word.
    let isph = args.methods.contains(&MethodChoice::Isph);
    if !args.kernels.is_empty() && !isph {
        bail!("--kernels: no method of --methods uses a kernel (isph does; mps and isph-twin take --weights)");
    }
    if !args.weights.is_empty() && args.methods.iter().all(|&m| m == MethodChoice::Isph) {
        bail!("--weights: no method of --methods uses an MPS weight (mps and isph-twin do; isph takes --kernels)");
    }
    // What every point is given: checked once, not failed by every point.
    if let Some(t) = args.end.filter(|t| !(t.is_finite() && *t > 0.0)) {
        bail!("--end {t}: give a positive time in seconds");
    }
    if args.max_steps == Some(0) {
        bail!("--max-steps 0: give a number of steps ≥ 1 (or leave it out to run to the end)");
    }
    let (length, what) = study::reference_length(&scene.case);
    let metrics = study::error_metrics(&scene.case);
    if metrics.is_empty() {
        bail!("{name}: this scene has no reference, so a study has no error to converge");
    }
    let lines = lines(args);
    let stem = args
        .scene
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("study_{stem}")));
    let folder = OutputFolder::create(&out, args.force)?;
    eprintln!(
        "study of {name}: {} line(s) × {} resolution(s), l0 = {length} m ({what}) / N; output in {}",
        lines.len(),
        args.resolutions.len(),
        out.display()
    );

    let mut points = Vec::new();
    let total = lines.len() * args.resolutions.len();
    for (li, line) in lines.iter().enumerate() {
        for &n in &args.resolutions {
            let spacing = length / n as f64;
            let mut run_args = line.run_args();
            run_args.extend(["--spacing".to_string(), format!("{spacing:e}")]);
            if let Some(t) = args.end {
                run_args.extend(["--end".to_string(), t.to_string()]);
            }
            if let Some(m) = args.max_steps {
                run_args.extend(["--max-steps".to_string(), m.to_string()]);
            }
            let dir = out.join(slug(&line.label())?).join(format!("n{n}"));
            let outcome = run_point(&args.scene, &dir, &run_args, petsc)?;
            let headline = outcome.number(&["metrics", metrics[0]]);
            eprintln!(
                "[{}/{total}] {} N = {n}: {}",
                points.len() + 1,
                line.label(),
                match &outcome.failure {
                    None => format!("{:.2} s, {} = {}", outcome.run_seconds(), metrics[0], cell(headline)),
                    Some(f) => format!("FAILED: {f}"),
                }
            );
            points.push(Point {
                line: li,
                n,
                spacing,
                outcome,
            });
        }
    }

    let table = points_table(&lines, &points, metrics);
    let orders = orders_table(&lines, &points, metrics);
    write_atomic(&out.join("study.csv"), table.to_csv().as_bytes())?;
    write_atomic(&out.join("orders.csv"), orders.to_csv().as_bytes())?;
    let mut md = format!(
        "# Study of {name}\n\nl0 = {length} m ({what}) / N; error against wall time of the time loop.\n\n{}\n\
         Observed order p of error ~ l0^p (least squares over the successful points of a line):\n\n{}",
        table.to_markdown(),
        orders.to_markdown()
    );
    for m in metrics {
        let series: Vec<Series> = lines
            .iter()
            .enumerate()
            .map(|(li, l)| Series {
                label: l.label(),
                points: points
                    .iter()
                    .filter(|p| p.line == li)
                    .filter_map(|p| Some((p.outcome.run_seconds(), p.outcome.number(&["metrics", m])?)))
                    .collect(),
                markers: true,
            })
            .collect();
        let path = folder.plot_path(&format!("work_precision_{}", slug(m)?.display()));
        match line_plot(
            &path,
            &format!("{stem}: {m} against run time"),
            "wall time [s]",
            m,
            &series,
            true,
            true,
        ) {
            Ok(()) => md.push_str(&format!("\n![{m}]({})\n", file_name(&path))),
            Err(e) => eprintln!("WARNING: no plot of {m}: {e:#}"),
        }
    }
    write_atomic(&out.join("study.md"), md.as_bytes())?;
    println!("{md}");
    let failed = points.iter().filter(|p| !p.outcome.ok()).count();
    eprintln!(
        "study: {} of {total} point(s) ran, {failed} failed; table {}",
        total - failed,
        out.join("study.md").display()
    );
    if failed == total {
        bail!(
            "every point of the study failed (see {})",
            out.join("study.csv").display()
        );
    }
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn points_table(lines: &[Line], points: &[Point], metrics: &[&str]) -> Table {
    let mut cols: Vec<String> = [
        "line",
        "N",
        "l0",
        "particles",
        "steps",
        "wall_s",
        "ksp_its_mean",
        "status",
    ]
    .map(String::from)
    .to_vec();
    cols.extend(metrics.iter().map(|m| m.to_string()));
    let mut t = Table::new(&cols);
    for p in points {
        let o = &p.outcome;
        let int = |k: &str| o.number(&[k]).map_or("—".to_string(), |v| format!("{v:.0}"));
        let mut row = vec![
            lines[p.line].label(),
            p.n.to_string(),
            format!("{:.4e}", p.spacing),
            int("particles"),
            int("steps"),
            format!("{:.3}", o.run_seconds()),
            o.number(&["ksp_iterations_mean"])
                .map_or("—".into(), |v| format!("{v:.1}")),
            o.failure.as_ref().map_or("ok".into(), |f| format!("failed: {f}")),
        ];
        row.extend(metrics.iter().map(|m| cell(o.number(&["metrics", m]))));
        t.push(row);
    }
    t
}

fn orders_table(lines: &[Line], points: &[Point], metrics: &[&str]) -> Table {
    let mut cols = vec!["line".to_string()];
    cols.extend(metrics.iter().map(|m| format!("order {m}")));
    let mut t = Table::new(&cols);
    for (li, l) in lines.iter().enumerate() {
        let mut row = vec![l.label()];
        for m in metrics {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.line == li)
                .filter_map(|p| Some((p.spacing, p.outcome.number(&["metrics", m])?)))
                .collect();
            row.push(observed_order(&pts).map_or("—".into(), |o| format!("{o:.2}")));
        }
        t.push(row);
    }
    t
}

/// Whether a value of `v` comes twice.
fn has_repeat<T: PartialEq>(v: &[T]) -> bool {
    v.iter().enumerate().any(|(k, a)| v[..k].contains(a))
}
