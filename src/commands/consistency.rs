//! `mpsph consistency`: the study of Souto-Iglesias et al. (2013), "On the
//! consistency of MPS". Errors of the MPS gradient and Laplacian of a smooth
//! periodic field as `l0 → 0` at fixed `r_e/l0`, on regular and jittered
//! lattices; a CSV, a Markdown table, a PNG plot, and the observed orders.

use crate::geometry::Dim;
use crate::kernels::{weight_by_name, Weight};
use crate::neighbours::CellList;
use crate::operators::particle_sets::periodic_unit_lattice;
use crate::operators::{observed_order, operator_errors, MpsOperators, Normalisation, OperatorErrors};
use crate::output::atomic::write_atomic;
use crate::plot::{line_plot, Series};
use anyhow::{bail, Context};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `mpsph consistency`.
#[derive(clap::Args, Debug)]
pub struct ConsistencyArgs {
    /// MPS weight: koshizuka, kondo, cubic, quadratic.
    #[arg(long, default_value = "koshizuka")]
    pub weight: String,
    /// `r_e / l0` values, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "2.1,3.1,4.1")]
    pub re: Vec<f64>,
    /// Jitter amplitudes in units of `l0` (each coordinate uniform in ±jitter·l0), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.2")]
    pub jitter: Vec<f64>,
    /// Particles per unit length, comma separated, increasing (`l0 = 1/n`).
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,128,256")]
    pub sizes: Vec<usize>,
    /// Dimension, 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub dim: usize,
    /// Normalisation of `n0`, `λ`: lattice or integral.
    #[arg(long, value_enum, default_value_t = NormalisationArg::Lattice)]
    pub normalisation: NormalisationArg,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 2013)]
    pub seed: u64,
    /// Directory for the CSV, Markdown and PNG files.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Replace the files of an earlier study in `--out`.
    #[arg(long)]
    pub force: bool,
}

/// `--normalisation` by word.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum NormalisationArg {
    Lattice,
    Integral,
}

impl NormalisationArg {
    fn word(self) -> &'static str {
        match self {
            NormalisationArg::Lattice => "lattice",
            NormalisationArg::Integral => "integral",
        }
    }
}

impl From<NormalisationArg> for Normalisation {
    fn from(n: NormalisationArg) -> Normalisation {
        match n {
            NormalisationArg::Lattice => Normalisation::Lattice,
            NormalisationArg::Integral => Normalisation::Integral,
        }
    }
}

/// One measurement: `r_e/l0`, jitter, `n` and the errors.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub ratio: f64,
    pub jitter: f64,
    pub n: usize,
    pub errors: OperatorErrors,
}

pub fn run(args: &ConsistencyArgs) -> anyhow::Result<()> {
    let dim = Dim::new(args.dim).with_context(|| format!("--dim must be 2 or 3, not {}", args.dim))?;
    let weight: Arc<dyn Weight> = Arc::from(weight_by_name(&args.weight)?);
    check(args)?;
    let word = args.normalisation.word();
    let stem = format!("consistency_{}_{}d_{word}", weight.name(), dim.d());
    let csv_path = args.out.join(format!("{stem}.csv"));
    let md_path = args.out.join(format!("{stem}.md"));
    let png_path = |op: &str| args.out.join(format!("{stem}_{}.png", op.to_lowercase()));
    let ops = ["gradient", "Laplacian"];
    let mut files = vec![csv_path.clone(), md_path.clone()];
    files.extend(ops.map(png_path));
    super::keep_earlier(&files, args.force)?;
    let norm = Normalisation::from(args.normalisation);
    let samples = study(&weight, dim, &args.re, &args.jitter, &args.sizes, norm, args.seed)?;

    // Written only once the study has run: a bad argument leaves no directory behind.
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    write_atomic(&csv_path, csv(&samples).as_bytes())?;
    let title = format!(
        "MPS consistency, weight {} in {}D, {word} normalisation",
        weight.name(),
        dim.d()
    );
    let md = markdown(&title, &samples);
    write_atomic(&md_path, md.as_bytes())?;
    print!("{md}");
    for (pick, op) in ops.into_iter().enumerate() {
        let path = png_path(op);
        let series = plot_series(&samples, pick);
        line_plot(
            &path,
            &format!("{op}: {title}"),
            "l0",
            "relative RMS error",
            &series,
            true,
            true,
        )?;
        println!("wrote {}", path.display());
    }
    println!("wrote {}\nwrote {}", csv_path.display(), md_path.display());
    Ok(())
}

fn check(args: &ConsistencyArgs) -> anyhow::Result<()> {
    if args.re.is_empty() || args.re.iter().any(|r| !(r.is_finite() && *r > 1.0 && *r <= 8.0)) {
        bail!(
            "--re {:?}: each r_e in lattice spacings must lie in (1, 8] (r_e ≤ l0 has no neighbours)",
            args.re
        );
    }
    if args.jitter.is_empty() || args.jitter.iter().any(|j| !(0.0..0.5).contains(j)) {
        bail!(
            "--jitter must list amplitudes in [0, 0.5) lattice spacings, not {:?}",
            args.jitter
        );
    }
    if args.sizes.len() < 2 || args.sizes.windows(2).any(|w| w[0] >= w[1]) || args.sizes[0] == 0 {
        bail!(
            "--sizes must list at least two increasing particle counts per unit length, not {:?}",
            args.sizes
        );
    }
    // The largest box: n^d particles (a guard against a mistyped size, the
    // allocation of which aborted the process: 10⁸ is 10 GB before the pairs).
    let n = args.sizes[args.sizes.len() - 1] as f64;
    let particles = n.powi(args.dim.clamp(2, 3) as i32);
    if particles > 1e8 {
        bail!(
            "--sizes {:?}: the largest, {n} a unit length, is {} particles in {}D; give at most 10⁸ ({} a unit length)",
            args.sizes,
            crate::scene::Shown(particles),
            args.dim,
            (1e8f64.powf(1.0 / args.dim.clamp(2, 3) as f64) + 1e-9).floor()
        );
    }
    Ok(())
}

/// Errors for every `r_e/l0`, jitter and size on the periodic unit box.
pub fn study(
    weight: &Arc<dyn Weight>,
    dim: Dim,
    ratios: &[f64],
    jitters: &[f64],
    sizes: &[usize],
    norm: Normalisation,
    seed: u64,
) -> anyhow::Result<Vec<Sample>> {
    let mut samples = Vec::new();
    let mut pairs = Vec::new();
    for &n in sizes {
        let l0 = 1.0 / n as f64;
        for &jitter in jitters {
            let (domain, x) = periodic_unit_lattice(dim, n, jitter, seed);
            for &ratio in ratios {
                let re = ratio * l0;
                CellList::new(&domain, re)
                    .with_context(|| format!("n = {n}, r_e = {ratio} l0: the box must hold 2 r_e"))?
                    .pairs(&x, &mut pairs)?;
                let ops = MpsOperators::with_normalisation(weight.clone(), dim, re, re, l0, norm);
                let errors = operator_errors(dim, &x, &pairs, &ops);
                samples.push(Sample {
                    ratio,
                    jitter,
                    n,
                    errors,
                });
            }
        }
    }
    samples.sort_by(|a, b| (a.ratio, a.jitter, a.n).partial_cmp(&(b.ratio, b.jitter, b.n)).unwrap());
    Ok(samples)
}

/// Samples grouped by `(r_e/l0, jitter)`, sizes increasing.
fn groups(samples: &[Sample]) -> Vec<&[Sample]> {
    samples
        .chunk_by(|a, b| a.ratio == b.ratio && a.jitter == b.jitter)
        .collect()
}

fn csv(samples: &[Sample]) -> String {
    let mut s = String::from("re_over_l0,jitter,n,l0,grad_error,div_error,lap_error\n");
    for p in samples {
        let e = p.errors;
        let _ = writeln!(
            s,
            "{},{},{},{:e},{:e},{:e},{:e}",
            p.ratio,
            p.jitter,
            p.n,
            1.0 / p.n as f64,
            e.grad,
            e.div,
            e.lap
        );
    }
    s
}

/// Observed order between the last two sizes of a group: (gradient, Laplacian).
fn last_orders(g: &[Sample]) -> (f64, f64) {
    let (c, f) = (&g[g.len() - 2], &g[g.len() - 1]);
    let (hc, hf) = (1.0 / c.n as f64, 1.0 / f.n as f64);
    (
        observed_order(c.errors.grad, f.errors.grad, hc, hf),
        observed_order(c.errors.lap, f.errors.lap, hc, hf),
    )
}

fn markdown(title: &str, samples: &[Sample]) -> String {
    let sizes: Vec<usize> = groups(samples)[0].iter().map(|s| s.n).collect();
    let mut s = format!("# {title}\n\nRelative RMS errors of ⟨∇φ⟩ and ⟨∇²φ⟩, φ = sin 2πx sin 2πy");
    s += " (cos 2πz in 3D), periodic unit box, l0 = 1/n; order from the two finest sizes.\n\n";
    s += "| r_e/l0 | jitter | operator |";
    for n in &sizes {
        let _ = write!(s, " n = {n} |");
    }
    s += " order |\n|---|---|---|";
    s += &"---|".repeat(sizes.len() + 1);
    s += "\n";
    for g in groups(samples) {
        let (og, ol) = last_orders(g);
        for (op, order, pick) in [("gradient", og, 0), ("Laplacian", ol, 1)] {
            let _ = write!(s, "| {} | {} | {op} |", g[0].ratio, g[0].jitter);
            for p in g {
                let e = if pick == 0 { p.errors.grad } else { p.errors.lap };
                let _ = write!(s, " {e:.3e} |");
            }
            let _ = writeln!(s, " {order:.2} |");
        }
    }
    s
}

/// Error against `l0` per `(r_e/l0, jitter)`: `pick` 0 for the gradient, 1 for the Laplacian.
fn plot_series(samples: &[Sample], pick: usize) -> Vec<Series> {
    groups(samples)
        .into_iter()
        .map(|g| Series {
            label: format!("r_e = {} l0, jitter {}", g[0].ratio, g[0].jitter),
            points: g
                .iter()
                .map(|p| (1.0 / p.n as f64, if pick == 0 { p.errors.grad } else { p.errors.lap }))
                .collect(),
            markers: true,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    fn args(out: PathBuf) -> ConsistencyArgs {
        ConsistencyArgs {
            weight: "koshizuka".into(),
            re: vec![2.1, 3.1],
            jitter: vec![0.0, 0.2],
            sizes: vec![16, 32, 64],
            dim: 2,
            normalisation: NormalisationArg::Lattice,
            seed: 1,
            out,
            force: false,
        }
    }

    #[test]
    fn run_writes_csv_markdown_and_plots() {
        let out = Scratch::unmade("consistency");
        run(&args(out.to_path_buf())).unwrap();
        let stem = out.join("consistency_koshizuka_2d_lattice");
        let csv = std::fs::read_to_string(stem.with_extension("csv")).unwrap();
        // Header and 2 ratios × 2 jitters × 3 sizes.
        assert_eq!(csv.lines().count(), 1 + 12);
        let md = std::fs::read_to_string(stem.with_extension("md")).unwrap();
        assert_eq!(
            md.lines()
                .filter(|l| l.starts_with("| 2.1") || l.starts_with("| 3.1"))
                .count(),
            8
        );
        for op in ["gradient", "laplacian"] {
            assert!(out.join(format!("consistency_koshizuka_2d_lattice_{op}.png")).is_file());
        }
        // A second study keeps the first one's files unless given --force.
        let mut again = args(out.to_path_buf());
        again.seed = 2;
        let e = run(&again).unwrap_err().to_string();
        assert!(
            e.contains("consistency_koshizuka_2d_lattice.csv") && e.contains("--force"),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(stem.with_extension("csv")).unwrap(), csv);
        again.force = true;
        run(&again).unwrap();
        assert_ne!(std::fs::read_to_string(stem.with_extension("csv")).unwrap(), csv);
    }

    #[test]
    fn orders_show_convergence_only_on_the_regular_lattice() {
        // Order 2 on the lattice with lattice constants; none under a fixed jitter.
        let w: Arc<dyn Weight> = Arc::from(weight_by_name("koshizuka").unwrap());
        let samples = study(&w, Dim::Two, &[3.1], &[0.0, 0.2], &[32, 64], Normalisation::Lattice, 1).unwrap();
        let g = groups(&samples);
        let (og, ol) = last_orders(g[0]);
        assert!(og > 1.8 && ol > 1.8, "{og} {ol}");
        let (og, ol) = last_orders(g[1]);
        assert!(og < 0.5 && ol < 0.5, "{og} {ol}");
    }

    #[test]
    fn bad_arguments_are_errors() {
        // Every one fails before anything is written, so `out` is never created.
        let _ = std::fs::remove_dir(std::env::temp_dir().join("mpsph-consistency-never-written"));
        let mut a = args(std::env::temp_dir().join("mpsph-consistency-never-written"));
        a.sizes = vec![32, 16];
        assert!(run(&a).is_err());
        let mut a = args(std::env::temp_dir().join("mpsph-consistency-never-written"));
        a.jitter = vec![0.7];
        assert!(run(&a).is_err());
        let mut a = args(std::env::temp_dir().join("mpsph-consistency-never-written"));
        a.weight = "nope".into();
        assert!(run(&a).unwrap_err().to_string().contains("koshizuka"));
        let mut a = args(std::env::temp_dir().join("mpsph-consistency-never-written"));
        a.sizes = vec![2, 4];
        assert!(run(&a).is_err(), "a box of 2 particles cannot hold 2 r_e");
        assert!(!std::env::temp_dir().join("mpsph-consistency-never-written").exists());
    }
}
