//! `mpsph variants`: what each stabilisation and option does to free-surface
//! flows, measured (issue 9). Every variant is the shipped method and
//! pressure settings with some keys changed (`cases/variants.txt`), run on
//! three scenes as child processes, like `mpsph stress`:
//!
//! - the dam break (`dam_break.toml`, l0 = a/40; `--quick` a/20): the front's
//!   RMS error against Koshizuka & Oka's MPS front and Martin & Moyce Table 2
//!   until the far wall, the residual height against Table 6, the largest
//!   spray fraction before the impact;
//! - the hydrostatic tank (`hydrostatic.toml`): bottom-pressure error and noise;
//! - Lobovský et al. (2014), H = 300 mm (`lobovsky_h300.toml`): P1's impact
//!   time and plateau (skipped with `--quick`);
//!
//! and whether each survived, with its wall time. Output (`--out`, default
//! `runs/variants`): `variants.csv`, `variants.md`, a folder per run.

use super::stress::{outputs_finite, run_child};
use crate::output::write_atomic;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct VariantsArgs {
    /// The variants, one a line: `name: key=value key=value …` (TOML values;
    /// `key=none` removes a table such as `shifting`). Default: the shipped
    /// `cases/variants.txt`, built in.
    #[arg(long)]
    pub file: Option<PathBuf>,
    /// Run only these variants (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// The dam break at a/20 and no Lobovský run.
    #[arg(long)]
    pub quick: bool,
    /// Output folder.
    #[arg(long, default_value = "runs/variants")]
    pub out: PathBuf,
    /// Replace an earlier table in that folder.
    #[arg(long)]
    pub force: bool,
}

/// One variant: a name and the keys it changes.
#[derive(Clone, Debug, PartialEq)]
pub struct Variant {
    pub name: String,
    pub changes: Vec<(String, String)>,
}

/// Parses a variants file; errors name the file and the line.
pub fn parse_variants(file: &str, text: &str) -> Result<Vec<Variant>> {
    let mut out: Vec<Variant> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let Some((name, rest)) = line.split_once(':') else {
            bail!("{file}:{}: expected `name: key=value …`, got `{line}`", k + 1);
        };
        let name = name.trim();
        // It names a folder inside `--out`: nothing that leads out of it.
        if !crate::study::point::is_folder_name(name) {
            bail!(
                "{file}:{}: a variant name is letters, digits, `-`, `_`, `.`, `+` (it names a folder), got `{name}`",
                k + 1
            );
        }
        if out.iter().any(|v| v.name == name) {
            bail!("{file}:{}: variant `{name}` given twice", k + 1);
        }
        let mut changes = Vec::new();
        for w in rest.split_whitespace() {
            let Some((key, value)) = w.split_once('=') else {
                bail!("{file}:{}: `{w}` is not key=value", k + 1);
            };
            changes.push((key.to_string(), value.to_string()));
        }
        out.push(Variant {
            name: name.to_string(),
            changes,
        });
    }
    if out.is_empty() {
        bail!("{file}: no variant");
    }
    Ok(out)
}

/// `scene` (TOML text) with `changes` applied: dotted keys set to TOML values
/// (a bare word is a string), `none` removes the key (a whole table).
pub fn apply(scene: &str, changes: &[(String, String)]) -> Result<String> {
    let mut doc: toml::Table = scene.parse().context("the base scene is not TOML")?;
    for (key, value) in changes {
        let parts: Vec<&str> = key.split('.').collect();
        let (last, path) = parts.split_last().expect("split gives one part at least");
        let mut t = &mut doc;
        for p in path {
            t = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .with_context(|| format!("`{key}`: `{p}` is not a table"))?;
        }
        if value == "none" {
            t.remove(*last);
            continue;
        }
        let v = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.clone()));
        t.insert(last.to_string(), v);
    }
    Ok(toml::to_string(&doc)?)
}

/// The three scenes, built in (the command runs from any folder).
fn base(name: &str) -> &'static str {
    match name {
        "dam_break" => include_str!("../../cases/dam_break.toml"),
        "hydrostatic" => include_str!("../../cases/hydrostatic.toml"),
        _ => include_str!("../../cases/lobovsky_h300.toml"),
    }
}

/// What one variant measured.
#[derive(Clone, Debug, Default)]
struct Measured {
    ko: Option<f64>,
    mm: Option<f64>,
    height: Option<f64>,
    spray: Option<f64>,
    vmax: Option<f64>,
    hydro_error: Option<f64>,
    hydro_noise: Option<f64>,
    impact: Option<f64>,
    plateau: Option<f64>,
    /// Per scene: finished, or the diagnosis.
    status: Vec<(String, String)>,
    wall: f64,
}

fn get(s: &Option<Value>, path: &[&str]) -> Option<f64> {
    let mut v = s.as_ref()?;
    for k in path {
        v = v.get(k)?;
    }
    v.as_f64()
}

fn run_variant(v: &Variant, out: &Path, quick: bool) -> Result<Measured> {
    let mut m = Measured::default();
    let mut scenes = vec!["dam_break", "hydrostatic"];
    if !quick {
        scenes.push("lobovsky_h300");
    }
    for scene in scenes {
        let dir = out.join(&v.name).join(scene);
        let text = apply(base(scene), &v.changes).with_context(|| format!("variant `{}`", v.name))?;
        std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join("scene.toml");
        write_atomic(&path, text.as_bytes())?;
        let extra: &[&str] = if quick && scene == "dam_break" {
            &["--spacing", "0.0073"]
        } else {
            &[]
        };
        let c = run_child(&path, &dir.join("run"), extra)?;
        m.wall += c.wall;
        let status = match (c.ok, outputs_finite(&dir.join("run"))) {
            (true, Ok(())) => "finished".to_string(),
            (true, Err(e)) => format!("NaN on disk: {e}"),
            (false, _) => c.diagnosis(),
        };
        let finished = status == "finished";
        m.status.push((scene.to_string(), status));
        if !finished {
            // Its metrics cover only the time before the failure: not shown.
            continue;
        }
        let s = &c.summary;
        match scene {
            "dam_break" => {
                m.ko = get(s, &["metrics", "front_rms_error_vs_ko1996_mps"]);
                m.mm = get(s, &["metrics", "front_rms_error"]);
                m.height = get(s, &["metrics", "height_rms_error"]);
                m.spray = get(s, &["metrics", "spray_fraction_max_before_impact"]);
                m.vmax = get(s, &["metrics", "max_speed_before_impact"]);
            }
            "hydrostatic" => {
                m.hydro_error = get(s, &["metrics", "mean_bottom_pressure_error"]);
                m.hydro_noise = get(s, &["metrics", "pressure_noise"]);
            }
            _ => {
                let probe = s.as_ref().and_then(|s| s["metrics"]["pressure_probes"].get(0).cloned());
                m.impact = probe.as_ref().and_then(|p| p["impact_t_star"].as_f64());
                m.plateau = probe.as_ref().and_then(|p| p["plateau_p_star"].as_f64());
            }
        }
    }
    Ok(m)
}

/// A failure as the table shows it: `t = 0.035 s (blow-up)`, from a run's
/// diagnosis (`step 20 (t = 3.517698e-2 s): blow-up: …`, or `… s) failed:
/// the pressure Poisson equation has no unknowns (…)`); the diagnosis
/// itself where it has no such form.
fn short_failure(diagnosis: &str) -> String {
    let parsed = (|| {
        let at = diagnosis.find("(t = ")? + "(t = ".len();
        let end = at + diagnosis[at..].find(" s)")?;
        let t: f64 = diagnosis[at..end].parse().ok()?;
        let rest = diagnosis[end + " s)".len()..].trim_start_matches([':', ' ']);
        let rest = rest.strip_prefix("failed:").unwrap_or(rest).trim_start();
        let reason = rest.split([':', '(']).next()?.trim();
        (!reason.is_empty()).then(|| format!("t = {t:.3} s ({reason})"))
    })();
    parsed.unwrap_or_else(|| diagnosis.to_string())
}

fn pct(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{:.2} %", 100.0 * v))
}
fn num(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.3}"))
}

pub fn run(args: &VariantsArgs) -> Result<()> {
    let (file, text) = match &args.file {
        Some(f) => {
            let file = f.display().to_string();
            let text = std::fs::read_to_string(f).with_context(|| format!("cannot read {file}"))?;
            (file, text)
        }
        // Its scenes are built in: so is its list, wherever it runs.
        None => (
            "cases/variants.txt (built in)".to_string(),
            include_str!("../../cases/variants.txt").to_string(),
        ),
    };
    let mut variants = parse_variants(&file, &text)?;
    if !args.only.is_empty() {
        for o in &args.only {
            if !variants.iter().any(|v| &v.name == o) {
                bail!("--only {o}: no such variant in {file}");
            }
        }
        variants.retain(|v| args.only.contains(&v.name));
    }
    // Every variant's scenes must parse before anything runs.
    for v in &variants {
        for scene in ["dam_break", "hydrostatic", "lobovsky_h300"] {
            let t = apply(base(scene), &v.changes).with_context(|| format!("{file}: variant `{}`", v.name))?;
            crate::scene::Scene::parse(&format!("{file}: variant `{}` ({scene})", v.name), &t)?;
        }
    }
    let out = &args.out;
    if out.join("variants.csv").exists() && !args.force {
        bail!("{} holds an earlier table; give --force to replace it", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut csv = String::from(
        "variant,changes,front_rms_ko1996,front_rms_mm1952,height_rms,spray_max_before_impact,max_speed_before_impact,\
         hydrostatic_error,hydrostatic_noise,p1_impact_t_star,p1_plateau,survived,wall_s\n",
    );
    let mut md = String::from(
        "| variant | changes | front vs KO1996 | front vs MM1952 | height vs MM1952 | spray before impact | v_max before impact [m/s] \
         | hydrostatic error | noise | P1 impact t* | P1 plateau | survived | wall s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for v in &variants {
        eprintln!("variant {} …", v.name);
        let m = run_variant(v, out, args.quick)?;
        let changes: Vec<String> = v.changes.iter().map(|(k, x)| format!("{k}={x}")).collect();
        let failed: Vec<&(String, String)> = m.status.iter().filter(|(_, s)| s != "finished").collect();
        // The CSV keeps each whole diagnosis, the table its time and reason.
        let (survived, survived_short) = if failed.is_empty() {
            ("yes".to_string(), "yes".to_string())
        } else {
            let whole: Vec<String> = failed.iter().map(|(n, s)| format!("{n}: {s}")).collect();
            let short: Vec<String> = failed
                .iter()
                .map(|(n, s)| format!("{n} {}", short_failure(s)))
                .collect();
            (whole.join("; "), format!("**no**: {}", short.join("; ")))
        };
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.1}",
            v.name,
            changes.join(" "),
            num(m.ko),
            num(m.mm),
            num(m.height),
            num(m.spray),
            num(m.vmax),
            num(m.hydro_error),
            num(m.hydro_noise),
            num(m.impact),
            num(m.plateau),
            survived.replace(',', ";"),
            m.wall
        );
        let _ = writeln!(
            md,
            "| {} | `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            v.name,
            if changes.is_empty() {
                "(shipped)".into()
            } else {
                changes.join(" ")
            },
            pct(m.ko),
            pct(m.mm),
            pct(m.height),
            pct(m.spray),
            num(m.vmax),
            pct(m.hydro_error),
            pct(m.hydro_noise),
            num(m.impact),
            num(m.plateau),
            survived_short.replace('|', "/"),
            m.wall
        );
        // Written after every variant: a long table is never lost to a late failure.
        write_atomic(&out.join("variants.csv"), csv.as_bytes())?;
        write_atomic(&out.join("variants.md"), md.as_bytes())?;
    }
    print!("{md}");
    eprintln!("table: {}", out.join("variants.md").display());
    Ok(())
}

/// The folder of a variant's run of a scene (for tests).
pub fn run_dir(out: &Path, variant: &str, scene: &str) -> PathBuf {
    out.join(variant).join(scene).join("run")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failure_is_shown_by_its_time_and_reason() {
        let blow_up = "step 20 (t = 3.517698e-2 s): blow-up: 7 fluid particle(s) faster than the speed limit (fastest 2.692e1 m/s)";
        assert_eq!(short_failure(blow_up), "t = 0.035 s (blow-up)");
        let empty = "step 831 (t = 3.712746e-1 s) failed: the pressure Poisson equation has no unknowns (every particle is free-surface)";
        assert_eq!(
            short_failure(empty),
            "t = 0.371 s (the pressure Poisson equation has no unknowns)"
        );
        assert_eq!(short_failure("killed by a signal"), "killed by a signal");
    }

    #[test]
    fn variants_parse_and_errors_name_the_line() {
        let v = parse_variants(
            "v.txt",
            "# comment\nshipped:\nno_shift: shifting=none pressure.source=hs\n",
        )
        .unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(
            v[1].changes,
            vec![
                ("shifting".into(), "none".into()),
                ("pressure.source".into(), "hs".into())
            ]
        );
        let e = parse_variants("v.txt", "a: x=1\nb x=2\n").unwrap_err().to_string();
        assert!(e.contains("v.txt:2"), "{e}");
        let e = parse_variants("v.txt", "a: x\n").unwrap_err().to_string();
        assert!(e.contains("v.txt:1") && e.contains("key=value"), "{e}");
        let e = parse_variants("v.txt", "a:\na:\n").unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
        // A name is a folder inside --out: none that leads out of it.
        for bad in ["..", ".", "a/b", "/tmp/x", "a\\b"] {
            let e = parse_variants("v.txt", &format!("{bad}: shifting=none\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("v.txt:1") && e.contains("names a folder"), "{bad}: {e}");
        }
    }

    #[test]
    fn changes_set_dotted_keys_remove_tables_and_keep_the_rest() {
        let base = "spacing = 0.1\n[pressure]\nsource = \"divergence\"\n[shifting]\ncoefficient = 1.0\n";
        let c = |k: &str, v: &str| (k.to_string(), v.to_string());
        let t = apply(
            base,
            &[
                c("pressure.source", "hs"),
                c("shifting", "none"),
                c("pressure.mixed_weight", "0.01"),
                c("method.laplacian", "hl"),
            ],
        )
        .unwrap();
        let doc: toml::Table = t.parse().unwrap();
        assert_eq!(doc["pressure"]["source"].as_str(), Some("hs"));
        assert_eq!(doc["pressure"]["mixed_weight"].as_float(), Some(0.01));
        assert_eq!(doc["method"]["laplacian"].as_str(), Some("hl"));
        assert!(!doc.contains_key("shifting"));
        assert_eq!(doc["spacing"].as_float(), Some(0.1));
        assert!(apply(base, &[c("spacing.x", "1")]).is_err());
    }

    #[test]
    fn the_shipped_variants_file_parses_against_every_scene() {
        let text = include_str!("../../cases/variants.txt");
        for v in parse_variants("cases/variants.txt", text).unwrap() {
            for scene in ["dam_break", "hydrostatic", "lobovsky_h300"] {
                let t = apply(base(scene), &v.changes).unwrap();
                crate::scene::Scene::parse(&format!("{} ({scene})", v.name), &t).unwrap();
            }
        }
    }
}
