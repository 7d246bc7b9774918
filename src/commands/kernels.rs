//! `mpsph kernels`: the moments and MPS constants of a weight (or of the
//! weights of an SPH kernel), the paper's derived kernels as a CSV table,
//! and a PNG plot of them.

use crate::geometry::Dim;
use crate::kernels::{
    kernel_by_name, w_grad, w_lap, weight_by_name, DerivedKernels, Kernel, MpsConstants, SelfTerm, Weight,
};
use crate::output::atomic::write_atomic;
use crate::plot::{line_plot, Series};
use anyhow::{bail, Context};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `mpsph kernels`.
#[derive(clap::Args, Debug)]
pub struct KernelsArgs {
    /// MPS weight: koshizuka, kondo, cubic, quadratic.
    #[arg(long, conflicts_with = "kernel", required_unless_present = "kernel")]
    pub weight: Option<String>,
    /// SPH kernel: cubic_spline, quintic_spline, wendland_c2, wendland_c4.
    #[arg(long)]
    pub kernel: Option<String>,
    /// Dimension, 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub dim: usize,
    /// `r_e / l0`, the cut-off in lattice spacings.
    #[arg(long, default_value_t = 2.1)]
    pub re: f64,
    /// Directory for the CSV table and the PNG plot.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Replace the CSV and PNG of an earlier run in `--out`.
    #[arg(long)]
    pub force: bool,
}

/// Samples of the tables: `q = i / N_Q`.
const N_Q: usize = 200;

pub fn run(args: &KernelsArgs) -> anyhow::Result<()> {
    let dim = Dim::new(args.dim).with_context(|| format!("--dim must be 2 or 3, not {}", args.dim))?;
    // As in a scene (`method.re_*`): r_e ≤ l0 reaches no neighbour on the lattice.
    if !(args.re.is_finite() && args.re > 1.0 && args.re <= 8.0) {
        bail!(
            "--re {}: r_e in lattice spacings must lie in (1, 8] (r_e ≤ l0 has no neighbours)",
            args.re
        );
    }
    let subject = match (&args.weight, &args.kernel) {
        (Some(name), None) => Subject::Weight(weight_by_name(name)?),
        (None, Some(name)) => Subject::Kernel(kernel_by_name(name, dim)?),
        _ => bail!("give exactly one of --weight NAME or --kernel NAME"),
    };
    let stem = match &subject {
        Subject::Weight(w) => format!("weight_{}_{}d", w.name(), dim.d()),
        Subject::Kernel(k) => format!("kernel_{}_{}d", k.name(), dim.d()),
    };
    let files = ["csv", "png"].map(|ext| args.out.join(format!("{stem}.{ext}")));
    super::keep_earlier(&files, args.force)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    match subject {
        Subject::Weight(w) => run_weight(w.as_ref(), dim, args.re, &args.out, &stem),
        Subject::Kernel(k) => run_kernel(k.as_ref(), dim, args.re, &args.out, &stem),
    }
}

/// What `mpsph kernels` tabulates: an MPS weight, or an SPH kernel and its weights.
enum Subject {
    Weight(Box<dyn Weight>),
    Kernel(Box<dyn Kernel>),
}

/// `A_0`, `A_2`, and `n0`, `λ` both ways with their ratios, as printed.
pub fn constants_report(w: &dyn Weight, dim: Dim, re: f64) -> String {
    let mut s = String::new();
    let (a0, a2) = (w.a0(dim), w.a2(dim));
    let int = MpsConstants::integral(w, dim, re, 1.0);
    let lat = MpsConstants::lattice(w, dim, re, 1.0);
    let own = match SelfTerm::paper(w) {
        SelfTerm::Include => "particle itself included, w(0) finite",
        SelfTerm::Exclude => "particle itself excluded, w singular at 0",
    };
    let _ = writeln!(s, "weight {} in {}D, r_e = {re} l0", w.name(), dim.d());
    let _ = writeln!(s, "  A_0 = {a0:.10}   A_2 = {a2:.10}");
    let _ = writeln!(s, "  {:<26} {:>14} {:>14}", "", "n0", "lambda/l0^2");
    let _ = writeln!(
        s,
        "  {:<26} {:>14.6} {:>14.6}",
        "integral (A_0, A_2)", int.n0, int.lambda
    );
    let _ = writeln!(
        s,
        "  {:<26} {:>14.6} {:>14.6}   ({own})",
        "lattice (sums)", lat.n0, lat.lambda
    );
    if SelfTerm::paper(w) == SelfTerm::Include {
        let ex = MpsConstants::lattice_with(w, dim, re, 1.0, SelfTerm::Exclude);
        let _ = writeln!(
            s,
            "  {:<26} {:>14.6} {:>14.6}",
            "lattice, itself left out", ex.n0, ex.lambda
        );
    }
    let _ = writeln!(
        s,
        "  {:<26} {:>14.6} {:>14.6}",
        "lattice / integral",
        lat.n0 / int.n0,
        lat.lambda / int.lambda
    );
    s
}

fn run_weight(w: &dyn Weight, dim: Dim, re: f64, out: &Path, stem: &str) -> anyhow::Result<()> {
    print!("{}", constants_report(w, dim, re));
    let dk = DerivedKernels::new(w, dim);
    let mut csv = String::from("q,w,W_sigma,W_grad,W_lap,dW_grad,dW_lap\n");
    let qs: Vec<f64> = (0..=N_Q).map(|i| i as f64 / N_Q as f64).collect();
    for &q in &qs {
        let _ = writeln!(
            csv,
            "{q},{:e},{:e},{:e},{:e},{:e},{:e}",
            w.w(q),
            dk.sigma.value(q),
            dk.grad.value(q),
            dk.lap.value(q),
            dk.grad.derivative(q),
            dk.lap.derivative(q)
        );
    }
    write_csv(out, stem, &csv)?;
    // Koshizuka's W_∇ grows like 1/q: start the plot at q = 0.05.
    let curve = |label: &str, k: &dyn Kernel| Series {
        label: label.to_string(),
        points: qs.iter().filter(|&&q| q >= 0.05).map(|&q| (q, k.value(q))).collect(),
        markers: false,
    };
    let series = [
        curve("W_sigma = w/A_0", &dk.sigma),
        curve("W_grad", &dk.grad),
        curve("W_lap", &dk.lap),
    ];
    let title = format!("kernels of the MPS weight {} ({}D)", w.name(), dim.d());
    plot(out, stem, &title, &series)
}

fn run_kernel(k: &dyn Kernel, dim: Dim, re: f64, out: &Path, stem: &str) -> anyhow::Result<()> {
    let (wg, wl) = (w_grad(k), w_lap(k));
    println!(
        "kernel {} in {}D: MPS weights w_grad = -(q/d) W' (eq. 28), w_lap = -(d/q) W' (eq. 29)",
        k.name(),
        dim.d()
    );
    print!("{}", constants_report(&wg, dim, re));
    print!("{}", constants_report(&wl, dim, re));
    let mut csv = String::from("q,W,dW,w_grad,w_lap\n");
    let qs: Vec<f64> = (0..=N_Q).map(|i| i as f64 / N_Q as f64).collect();
    for &q in &qs {
        let _ = writeln!(
            csv,
            "{q},{:e},{:e},{:e},{:e}",
            k.value(q),
            k.derivative(q),
            wg.w(q),
            wl.w(q)
        );
    }
    write_csv(out, stem, &csv)?;
    // Each weight divided by its A_0, so the three curves are normalised alike.
    let curve = |label: &str, f: &dyn Fn(f64) -> f64| Series {
        label: label.to_string(),
        points: qs.iter().map(|&q| (q, f(q))).collect(),
        markers: false,
    };
    let (ag, al) = (wg.a0(dim), wl.a0(dim));
    let series = [
        curve("W", &|q| k.value(q)),
        curve("w_grad / A_0", &|q| wg.w(q) / ag),
        curve("w_lap / A_0", &|q| wl.w(q) / al),
    ];
    let title = format!("MPS weights of the SPH kernel {} ({}D)", k.name(), dim.d());
    plot(out, stem, &title, &series)
}

fn write_csv(out: &Path, stem: &str, csv: &str) -> anyhow::Result<()> {
    let path = out.join(format!("{stem}.csv"));
    write_atomic(&path, csv.as_bytes())?;
    println!("wrote {}", path.display());
    Ok(())
}

fn plot(out: &Path, stem: &str, title: &str, series: &[Series]) -> anyhow::Result<()> {
    let path = out.join(format!("{stem}.png"));
    line_plot(&path, title, "q = r / r_e", "value", series, false, false)?;
    println!("wrote {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Koshizuka;
    use crate::scratch::Scratch;

    #[test]
    fn report_shows_lattice_against_integral() {
        // docs/MATH.md: Koshizuka 2D r_e = 2.1: n0 13.854 (integral) vs 6.5397 (lattice).
        let r = constants_report(&Koshizuka, Dim::Two, 2.1);
        // Printed to 6 decimals; the reference CSV: n0 6.539697, λ/l0² 1.3883509.
        assert!(r.contains("13.854424"), "{r}");
        assert!(r.contains("6.539697"), "{r}");
        assert!(r.contains("1.388351"), "{r}");
        assert!(r.contains("0.735000"), "{r}"); // r_e²/6
    }

    #[test]
    fn run_writes_csv_and_png_for_weight_and_kernel() {
        let dir = Scratch::unmade("kernels-run");
        let weight = KernelsArgs {
            weight: Some("koshizuka".into()),
            kernel: None,
            dim: 2,
            re: 2.1,
            out: dir.to_path_buf(),
            force: false,
        };
        run(&weight).unwrap();
        let kernel = KernelsArgs {
            weight: None,
            kernel: Some("wendland_c2".into()),
            dim: 3,
            re: 3.1,
            out: dir.to_path_buf(),
            force: false,
        };
        run(&kernel).unwrap();
        for (stem, cols) in [("weight_koshizuka_2d", 7), ("kernel_wendland_c2_3d", 5)] {
            let csv = std::fs::read_to_string(dir.join(format!("{stem}.csv"))).unwrap();
            let lines: Vec<&str> = csv.lines().collect();
            assert_eq!(lines.len(), N_Q + 2);
            assert!(lines.iter().all(|l| l.split(',').count() == cols));
            let png = std::fs::read(dir.join(format!("{stem}.png"))).unwrap();
            assert_eq!(&png[..4], b"\x89PNG");
        }
        // The last row is q = 1, where every kernel and weight vanishes.
        let csv = std::fs::read_to_string(dir.join("kernel_wendland_c2_3d.csv")).unwrap();
        let last: Vec<f64> = csv
            .lines()
            .last()
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(last, vec![1.0, 0.0, 0.0, 0.0, 0.0]);
        // A second run keeps the first one's files unless given --force.
        let before = std::fs::read(dir.join("weight_koshizuka_2d.csv")).unwrap();
        let again = KernelsArgs { re: 3.1, ..weight };
        let e = run(&again).unwrap_err().to_string();
        assert!(e.contains("weight_koshizuka_2d.csv") && e.contains("--force"), "{e}");
        assert_eq!(std::fs::read(dir.join("weight_koshizuka_2d.csv")).unwrap(), before);
        run(&KernelsArgs { force: true, ..again }).unwrap();
    }

    #[test]
    fn bad_arguments_are_errors() {
        let dir = Scratch::unmade("kernels-bad");
        let a = KernelsArgs {
            weight: Some("nope".into()),
            kernel: None,
            dim: 2,
            re: 2.1,
            out: dir.to_path_buf(),
            force: false,
        };
        assert!(run(&a).unwrap_err().to_string().contains("koshizuka"));
        let a = KernelsArgs {
            weight: Some("cubic".into()),
            kernel: None,
            dim: 4,
            re: 2.1,
            out: dir.to_path_buf(),
            force: false,
        };
        assert!(run(&a).unwrap_err().to_string().contains("--dim"));
        let a = KernelsArgs {
            weight: None,
            kernel: None,
            dim: 2,
            re: 2.1,
            out: dir.to_path_buf(),
            force: false,
        };
        assert!(run(&a).is_err());
    }
}
