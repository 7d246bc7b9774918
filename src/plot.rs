//! PNG line plots (work-precision, convergence, kernel shapes) on `plotters`.
//!
//! Text needs a TrueType font: DejaVu Sans is read at run time from
//! [`FONT_PATH`] (Debian package `fonts-dejavu-core`) and registered once
//! with plotters' `ab_glyph` font table as the `sans-serif` family.

use anyhow::{anyhow, bail, Context};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where the font is read from.
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
const WIDTH: u32 = 1000;
const HEIGHT: u32 = 700;
/// Curve colours, distinguishable on white (then they repeat).
const COLOURS: [RGBColor; 9] = [
    RGBColor(200, 30, 45),
    RGBColor(30, 90, 200),
    RGBColor(20, 140, 60),
    RGBColor(0, 0, 0),
    RGBColor(160, 60, 170),
    RGBColor(230, 130, 0),
    RGBColor(0, 160, 170),
    RGBColor(140, 90, 30),
    RGBColor(130, 130, 130),
];

/// One curve of a plot.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Draw a marker at each point as well as the line.
    pub markers: bool,
}

/// Loads and registers the font once per process (plotters keeps its font
/// table process-wide; the bytes must live as long, hence the one leak).
fn ensure_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = std::fs::read(FONT_PATH).map_err(|e| {
                format!(
                    "cannot read the plot font {FONT_PATH} ({e}); \
                     install the Debian package `fonts-dejavu-core`"
                )
            })?;
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| format!("{FONT_PATH} is not a usable TrueType font"))
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// `[lo, hi]` of the finite (and, on a log axis, positive) values, padded.
fn extent(values: impl Iterator<Item = f64>, log: bool) -> anyhow::Result<(f64, f64)> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        bail!(
            "no plottable point (every value is non-finite{})",
            if log { " or ≤ 0" } else { "" }
        );
    }
    Ok(if log {
        let (lo, hi) = if lo == hi { (lo / 2.0, hi * 2.0) } else { (lo, hi) };
        (lo / 1.2, hi * 1.2)
    } else {
        let pad = if lo == hi {
            lo.abs().max(1.0) * 0.1
        } else {
            0.05 * (hi - lo)
        };
        (lo - pad, hi + pad)
    })
}

/// Writes a PNG line plot of `series` to `path` (via a temporary file in
/// the same directory, renamed when complete). Points that are not finite,
/// or not positive on a log axis, are left out.
pub fn line_plot(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    log_x: bool,
    log_y: bool,
) -> anyhow::Result<()> {
    ensure_font()?;
    let keep = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!log_x || x > 0.0) && (!log_y || y > 0.0);
    let clean: Vec<Series> = series
        .iter()
        .map(|s| Series {
            points: s.points.iter().copied().filter(keep).collect(),
            ..s.clone()
        })
        .collect();
    let all = || clean.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = extent(all().map(|p| p.0), log_x)?;
    let (y0, y1) = extent(all().map(|p| p.1), log_y)?;

    let tmp = temporary_name(path)?;
    let texts = Texts { title, xlabel, ylabel };
    let drawn = match (log_x, log_y) {
        (false, false) => draw(&tmp, &texts, &clean, x0..x1, y0..y1),
        (true, false) => draw(&tmp, &texts, &clean, (x0..x1).log_scale(), y0..y1),
        (false, true) => draw(&tmp, &texts, &clean, x0..x1, (y0..y1).log_scale()),
        (true, true) => draw(&tmp, &texts, &clean, (x0..x1).log_scale(), (y0..y1).log_scale()),
    };
    if let Err(e) = drawn {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("drawing {}", path.display()));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        // Not left behind: the drawing never reached its name.
        let _ = std::fs::remove_file(&tmp);
        anyhow!("renaming {} to {}: {e}", tmp.display(), path.display())
    })
}

/// `dir/.name.tmp.png`: same directory (so the rename is atomic), same extension.
fn temporary_name(path: &Path) -> anyhow::Result<PathBuf> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| anyhow!("no file name in {}", path.display()))?;
    Ok(path.with_file_name(format!(".{name}.tmp.png")))
}

struct Texts<'a> {
    title: &'a str,
    xlabel: &'a str,
    ylabel: &'a str,
}

fn draw<X, Y>(tmp: &Path, t: &Texts, series: &[Series], xr: X, yr: Y) -> anyhow::Result<()>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let root = BitMapBackend::new(tmp, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(t.title, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(xr, yr)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc(t.xlabel)
        .y_desc(t.ylabel)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, s) in series.iter().enumerate() {
        let color = COLOURS[i % COLOURS.len()];
        let style = color.stroke_width(2);
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), style))
            .map_err(|e| anyhow!("{e}"))?
            .label(s.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        if s.markers {
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// One particle of a snapshot: position, and a value to colour it by (`None`: grey, a wall).
pub struct Dot {
    pub x: f64,
    pub y: f64,
    pub value: Option<f64>,
}

/// A colour for `v` in `[0, 1]` (clamped): a perceptually ordered blue →
/// green → yellow → red ramp (piecewise linear through five stops).
fn ramp(v: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [48.0, 18.0, 160.0]),
        (0.25, [30.0, 130.0, 230.0]),
        (0.5, [40.0, 190.0, 90.0]),
        (0.75, [250.0, 200.0, 30.0]),
        (1.0, [210.0, 20.0, 20.0]),
    ];
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    let k = STOPS.iter().position(|s| s.0 >= v).unwrap_or(4).max(1);
    let ((a, ca), (b, cb)) = (STOPS[k - 1], STOPS[k]);
    let f = if b > a { (v - a) / (b - a) } else { 0.0 };
    let c = |i: usize| (ca[i] + f * (cb[i] - ca[i])).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// Writes a PNG snapshot of particles of spacing `l0` in the box
/// `[x0, x1] × [y0, y1]`, coloured by value over `[0, vmax]` (with a colour
/// bar labelled `legend`), via a temporary file renamed when complete.
pub fn particle_plot(
    path: &Path,
    (title, legend): (&str, &str),
    dots: &[Dot],
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    l0: f64,
    vmax: f64,
) -> anyhow::Result<()> {
    ensure_font()?;
    let width = 1000u32;
    let plot_w = f64::from(width - 190);
    let height = ((plot_w * (y1 - y0) / (x1 - x0)) as u32 + 90).clamp(200, 1400);
    let tmp = temporary_name(path)?;
    let drawn = (|| -> anyhow::Result<()> {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let (main, bar) = root.split_horizontally(width - 110);
        let mut chart = ChartBuilder::on(&main)
            .caption(title, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        let px = (plot_w / (x1 - x0)).max(1.0);
        let radius = ((0.5 * px * l0).round() as i32).clamp(1, 6);
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(dots.iter().map(|d| {
                let c = d.value.map_or(grey, |v| ramp(v / vmax));
                Circle::new((d.x, d.y), radius, c.filled())
            }))
            .map_err(|e| anyhow!("{e}"))?;
        // Colour bar: 0 … vmax.
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(45)
            .margin_right(10)
            .y_label_area_size(60)
            .caption(legend, ("sans-serif", 14))
            .build_cartesian_2d(0.0..1.0, 0.0..vmax)
            .map_err(|e| anyhow!("{e}"))?;
        cb.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_formatter(&|v| tick(*v))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        let n = 100;
        cb.draw_series((0..n).map(|k| {
            let (a, b) = (vmax * k as f64 / n as f64, vmax * (k + 1) as f64 / n as f64);
            Rectangle::new([(0.0, a), (1.0, b)], ramp((k as f64 + 0.5) / n as f64).filled())
        }))
        .map_err(|e| anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow!("{e}"))?;
        Ok(())
    })();
    if let Err(e) = drawn {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("drawing {}", path.display()));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        // Not left behind: the drawing never reached its name.
        let _ = std::fs::remove_file(&tmp);
        anyhow!("renaming {} to {}: {e}", tmp.display(), path.display())
    })
}

/// An axis label: up to 3 decimals without trailing zeros, or scientific
/// notation for small and large magnitudes (log axes give 0.6000000001).
fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-2..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn ticks_are_short() {
        assert_eq!(tick(0.6000000001), "0.6");
        assert_eq!(tick(20.0), "20");
        assert_eq!(tick(0.125), "0.125");
        assert_eq!(tick(2.5e-4), "2.5e-4");
        assert_eq!(tick(0.0), "0");
    }

    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

    #[test]
    fn writes_a_png_linear_and_log() {
        let dir = Scratch::new("plot-png");
        let s = vec![
            Series {
                label: "q²".into(),
                points: (1..50).map(|i| (i as f64 / 50.0, (i as f64 / 50.0).powi(2))).collect(),
                markers: false,
            },
            Series {
                label: "√q".into(),
                points: (0..50).map(|i| (i as f64 / 50.0, (i as f64 / 50.0).sqrt())).collect(),
                markers: true,
            },
        ];
        for (lx, ly) in [(false, false), (true, true), (true, false), (false, true)] {
            let p = dir.join(format!("plot_{lx}_{ly}.png"));
            line_plot(&p, "test", "q", "f", &s, lx, ly).unwrap();
            let bytes = std::fs::read(&p).unwrap();
            assert_eq!(bytes[..8], PNG_SIGNATURE);
            // A 1000×700 RGB image with lines and text: more than a blank header.
            assert!(bytes.len() > 5_000, "{} bytes", bytes.len());
            assert!(!temporary_name(&p).unwrap().exists());
        }
    }

    #[test]
    fn a_plot_that_cannot_take_its_name_leaves_no_temporary() {
        let dir = Scratch::new("plot-blocked");
        let p = dir.join("blocked.png");
        std::fs::create_dir(&p).unwrap();
        let s = [Series {
            label: "x".into(),
            points: vec![(0.0, 1.0), (1.0, 2.0)],
            markers: false,
        }];
        let e = line_plot(&p, "t", "x", "y", &s, false, false).unwrap_err();
        assert!(format!("{e:#}").contains("renaming"), "{e:#}");
        assert!(!temporary_name(&p).unwrap().exists());
    }

    #[test]
    fn nothing_plottable_is_an_error() {
        let dir = Scratch::new("plot-empty");
        let p = dir.join("empty.png");
        let s = [Series {
            label: "x".into(),
            points: vec![(0.0, -1.0), (f64::NAN, 1.0)],
            markers: false,
        }];
        let e = line_plot(&p, "t", "x", "y", &s, true, true).unwrap_err();
        assert!(e.to_string().contains("no plottable point"), "{e}");
        assert!(!p.exists());
    }
}
