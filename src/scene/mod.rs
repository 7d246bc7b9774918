//! Scenes: the TOML file a run reads, checked in full before anything runs,
//! and the particles it starts from.

mod build;
pub mod config;
pub mod shapes;

pub use build::{build, geometry, particle_count, Setup};
pub use config::*;

use shapes::Geometry;
use std::fmt;
use std::path::Path;

/// The built-in default scene: the dam break (`cases/dam_break.toml`).
pub const DEFAULT_SCENE: (&str, &str) = ("cases/dam_break.toml", include_str!("../../cases/dam_break.toml"));

/// Every scene file shipped in this checkout's `cases/` (its `*.toml`, and
/// those of its subfolders), sorted: what the tests load, so that a new scene
/// is checked without being listed anywhere.
pub fn shipped_scene_files() -> Vec<std::path::PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for entry in entries {
            let path = entry.unwrap_or_else(|e| panic!("{}: {e}", dir.display())).path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "toml") {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(&Path::new(env!("CARGO_MANIFEST_DIR")).join("cases"), &mut out);
    out.sort();
    out
}

/// A scene that cannot run, naming the file, the key and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    pub file: String,
    pub key: String,
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: `{}`: {}", self.file, self.key, self.message)
        }
    }
}

impl std::error::Error for SceneError {}

/// A number as an error message shows it: plainly where that is short,
/// in exponent form otherwise (`1e300`, not its 301 digits).
pub struct Shown(pub f64);

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if !self.0.is_finite() || a == 0.0 || (1e-4..1e7).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// The most a scene file may hold: a scene is geometry and settings, a few kB.
pub const SCENE_BYTES: u64 = 4 << 20;

/// The bytes of the input file `path`, refused once they pass `limit`
/// (`what` says what the file should be): a path such as `/dev/zero` or a
/// wrong file is an error, not a read that fills the memory. The message
/// names neither the file nor the field; the caller's error does.
pub fn read_bounded(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    if f.metadata().is_ok_and(|m| m.is_dir()) {
        return Err("cannot read: it is a folder".into());
    }
    let mut bytes = Vec::new();
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(format!("more than {} MiB: too large for {what}", limit >> 20));
    }
    Ok(bytes)
}

impl Scene {
    /// Reads and checks a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let file = path.display().to_string();
        let error = |message: String| SceneError {
            file: file.clone(),
            key: String::new(),
            message,
        };
        let bytes = read_bounded(
            path,
            SCENE_BYTES,
            "a scene file (TOML; meshes go in files of their own)",
        )
        .map_err(error)?;
        let text = String::from_utf8(bytes).map_err(|e| error(format!("cannot read: not UTF-8 text ({e})")))?;
        Scene::parse_in(&file, &text, path.parent())
    }

    /// Parses and checks scene text; `file` names it in errors; relative
    /// reference files are relative to the working directory.
    pub fn parse(file: &str, text: &str) -> Result<Scene, SceneError> {
        Scene::parse_in(file, text, None)
    }

    /// As [`Scene::parse`], with relative reference files taken relative to
    /// `dir` (the scene file's directory) and stored resolved.
    pub fn parse_in(file: &str, text: &str, dir: Option<&Path>) -> Result<Scene, SceneError> {
        let mut scene: Scene = toml::from_str(text).map_err(|e| SceneError {
            file: file.to_string(),
            key: String::new(),
            message: e.to_string().trim_end().replace('\n', "\n  "),
        })?;
        if let Case::Shapes(c) = &mut scene.case {
            // Meshes are read now, once: their triangles are the shape.
            for (group, shapes) in [("case.fluid", &mut c.fluid), ("case.solid", &mut c.solid)] {
                for (i, s) in shapes.iter_mut().enumerate() {
                    if let Shape::Mesh { file: f, mesh, .. } = s {
                        if let (Some(dir), true) = (dir, Path::new(f.as_str()).is_relative()) {
                            *f = dir.join(f.as_str()).display().to_string();
                        }
                        let m = shapes::TriMesh::read(Path::new(f.as_str())).map_err(|message| SceneError {
                            file: file.to_string(),
                            key: format!("{group}[{i}].file"),
                            message,
                        })?;
                        *mesh = Some(std::sync::Arc::new(m));
                    }
                }
            }
        }
        if let (Case::Shapes(c), Some(dir)) = (&mut scene.case, dir) {
            let refs = c
                .probe
                .iter_mut()
                .filter_map(|p| p.reference.as_mut())
                .chain(c.gauge.iter_mut().filter_map(|g| g.reference.as_mut()))
                .chain(c.front.iter_mut().filter_map(|f| f.reference.as_mut()));
            for r in refs {
                if Path::new(&r.file).is_relative() {
                    r.file = dir.join(&r.file).display().to_string();
                }
            }
        }
        scene.validate(file)?;
        Ok(scene)
    }

    /// Whether the case has a free surface (and so free-surface detection).
    pub fn has_free_surface(&self) -> bool {
        match &self.case {
            Case::Hydrostatic(_) | Case::DamBreak(_) => true,
            // A scene of shapes detects a free surface when it asks for it.
            Case::Shapes(_) => self.free_surface.is_some(),
            _ => false,
        }
    }

    /// The spatial dimension.
    pub fn dim(&self) -> crate::geometry::Dim {
        match &self.case {
            Case::Shapes(c) => crate::geometry::Dim::new(c.dimension).unwrap_or(crate::geometry::Dim::Two),
            Case::Hydrostatic(c) => crate::geometry::Dim::new(c.dimension).unwrap_or(crate::geometry::Dim::Two),
            _ => crate::geometry::Dim::Two,
        }
    }

    /// The consistency correction of gradient and divergence.
    pub fn gradient_correction(&self) -> GradientCorrection {
        match &self.method {
            Method::Mps(m) | Method::IsphTwin(m) => m.gradient_correction,
            Method::Isph(m) => m.gradient_correction,
        }
    }

    /// The largest operator radius in units of `l0`.
    pub fn max_radius(&self) -> f64 {
        match &self.method {
            Method::Mps(m) | Method::IsphTwin(m) => m.re_number_density.max(m.re_gradient).max(m.re_laplacian),
            Method::Isph(m) => m.h,
        }
    }

    /// Checks every value against its allowed range.
    pub fn validate(&self, file: &str) -> Result<(), SceneError> {
        let err = |key: &str, message: String| SceneError {
            file: file.into(),
            key: key.into(),
            message,
        };
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(key, format!("= {}: must be a positive number", Shown(v))))
            }
        };
        // `v` in the interval from `lo` to `hi`, each end open or closed.
        let between = |key: &str, v: f64, (lo, open_lo): (f64, bool), (hi, open_hi): (f64, bool)| {
            let above = if open_lo { v > lo } else { v >= lo };
            let below = if open_hi { v < hi } else { v <= hi };
            if v.is_finite() && above && below {
                Ok(())
            } else {
                let (l, h) = (if open_lo { "(" } else { "[" }, if open_hi { ")" } else { "]" });
                Err(err(
                    key,
                    format!("= {}: must lie in {l}{}, {}{h}", Shown(v), Shown(lo), Shown(hi)),
                ))
            }
        };
        let within = |key: &str, v: f64, lo: f64, hi: f64, open_lo: bool| between(key, v, (lo, open_lo), (hi, false));
        positive("spacing", self.spacing)?;
        // Wide of any liquid's, in SI or in units of the flow: beyond, ρ/Δt²
        // and ρ c² overflow or vanish in the pressure's terms.
        within("fluid.density", self.fluid.density, 1e-6, 1e6, false)?;
        within("fluid.viscosity", self.fluid.viscosity, 0.0, 1e3, false)?;
        let dimension = match &self.case {
            Case::Shapes(c) => Some(c.dimension),
            Case::Hydrostatic(c) => Some(c.dimension),
            _ => None,
        };
        if let Some(d) = dimension.filter(|d| *d != 2 && *d != 3) {
            return Err(err("case.dimension", format!("= {d}: must be 2 or 3")));
        }
        match &self.fluid.gravity {
            config::Gravity::Down(g) => within("fluid.gravity", *g, 0.0, 1e3, false)?,
            config::Gravity::Vector(v) => {
                let d = self.dim().d();
                if v.len() != d || v.iter().any(|c| !c.is_finite()) {
                    return Err(err(
                        "fluid.gravity",
                        format!("= {v:?}: a gravity vector needs {d} finite components (the scene's dimension)"),
                    ));
                }
                within("fluid.gravity (|g|)", self.fluid.gravity.magnitude(), 0.0, 1e3, false)?;
            }
        }
        within("fluid.sound_speed", self.fluid.sound_speed, 1e-6, 1e8, false)?;
        match &self.method {
            Method::Mps(m) | Method::IsphTwin(m) => {
                for (k, v) in [
                    ("method.re_number_density", m.re_number_density),
                    ("method.re_gradient", m.re_gradient),
                    ("method.re_laplacian", m.re_laplacian),
                ] {
                    if !(v.is_finite() && v > 1.0 && v <= 8.0) {
                        return Err(err(
                            k,
                            format!(
                                "= {}: r_e is in units of l0 and must lie in (1, 8] (r_e ≤ l0 has no neighbours)",
                                Shown(v)
                            ),
                        ));
                    }
                }
                crate::kernels::mps_weights(&m.weight, self.dim()).map_err(|e| err("method.weight", e.to_string()))?;
            }
            Method::Isph(m) => {
                if !(m.h.is_finite() && m.h > 1.0 && m.h <= 8.0) {
                    return Err(err(
                        "method.h",
                        format!("= {}: h is in units of l0 and must lie in (1, 8]", m.h),
                    ));
                }
                crate::kernels::sph::kernel_by_name(&m.kernel, self.dim())
                    .map_err(|e| err("method.kernel", e.to_string()))?;
            }
        }
        if self.gradient_correction() == GradientCorrection::Lsmps && self.dim() == crate::geometry::Dim::Three {
            return Err(err(
                "method.gradient_correction",
                "= \"lsmps\": the least squares are built in 2D; in 3D use \"renormalised\"".into(),
            ));
        }
        let p = &self.pressure;
        within("pressure.relaxation", p.relaxation, 0.0, 1.0, true)?;
        within("pressure.mixed_weight", p.mixed_weight, 0.0, 1.0, false)?;
        within("pressure.compressibility", p.compressibility, 0.0, 1e-3, false)?;
        within("pressure.rtol", p.rtol, 0.0, 0.1, true)?;
        if let Some(tau) = p.density_relaxation_time {
            within("pressure.density_relaxation_time", tau, 0.0, 1e6, true)?;
            // It is the divergence source's density term; another source has its own.
            if p.source != Source::Divergence {
                return Err(err(
                    "pressure.density_relaxation_time",
                    format!(
                        "= {tau}: relaxes the density under source = \"divergence\" only; with source = {} remove it",
                        serde_json::to_string(&p.source).unwrap_or_default()
                    ),
                ));
            }
        }
        p.petsc_option_pairs()
            .map_err(|e| err("pressure.petsc_options", format!("= {:?}: {e}", p.petsc_options)))?;
        match (&self.free_surface, self.has_free_surface()) {
            (Some(fs), true) => {
                between("free_surface.beta", fs.beta, (0.0, true), (1.0, true))?;
                within("free_surface.neighbour_ratio", fs.neighbour_ratio, 0.0, 1.0, false)?;
                within("free_surface.asymmetry", fs.asymmetry, 0.0, 1.0, false)?;
                if !(fs.radius.is_finite() && fs.radius > 1.0 && fs.radius <= 8.0) {
                    return Err(err(
                        "free_surface.radius",
                        format!("= {}: in units of l0, must lie in (1, 8]", fs.radius),
                    ));
                }
            }
            (Some(_), false) => {
                return Err(err(
                    "free_surface",
                    "this case has no free surface; remove the [free_surface] table".into(),
                ))
            }
            (None, _) => {}
        }
        let t = &self.time;
        positive("time.end", t.end)?;
        within("time.courant", t.courant, 0.0, 2.0, true)?;
        within("time.diffusion", t.diffusion, 0.0, 1.0, true)?;
        if let Some(dt) = t.dt {
            positive("time.dt", dt)?;
            // A run of more steps than any machine takes is a typing error.
            if t.end / dt > 1e9 {
                return Err(err(
                    "time.dt",
                    format!(
                        "= {} s: time.end / time.dt = {} steps; give at most 10⁹ steps (a larger dt or an earlier end)",
                        Shown(dt),
                        Shown(t.end / dt)
                    ),
                ));
            }
        }
        if let Some(dt) = t.dt_max {
            positive("time.dt_max", dt)?;
        }
        if let Some(v) = t.speed_limit {
            positive("time.speed_limit", v)?;
        }
        if let Some(s) = &self.shifting {
            within("shifting.coefficient", s.coefficient, 0.0, 10.0, false)?;
        }
        if let Some(c) = &self.collision {
            within("collision.distance", c.distance, 0.0, 1.0, true)?;
            within("collision.restitution", c.restitution, 0.0, 1.0, false)?;
        }
        if let Some(j) = &self.jitter {
            between("jitter.amplitude", j.amplitude, (0.0, false), (0.5, true))?;
        }
        let every = self.output.frame_interval;
        if !(every.is_finite() && every >= 0.0) {
            return Err(err(
                "output.frame_interval",
                format!("= {}: must be a finite time in seconds, 0 or more", Shown(every)),
            ));
        }
        self.validate_case(file)
    }

    fn validate_case(&self, file: &str) -> Result<(), SceneError> {
        let err = |key: &str, message: String| SceneError {
            file: file.into(),
            key: key.into(),
            message,
        };
        let l0 = self.spacing;
        let at_least = |key: &str, v: f64, cells: f64| {
            if v.is_finite() && v >= cells * l0 {
                Ok(())
            } else {
                Err(err(
                    key,
                    format!(
                        "= {}: must be at least {cells} particle spacings ({} m)",
                        Shown(v),
                        Shown(cells * l0)
                    ),
                ))
            }
        };
        let need_layers = self.max_radius().ceil() as usize;
        let layers = |key: &str, n: usize| {
            if n >= need_layers && n <= 10 {
                Ok(())
            } else {
                Err(err(
                    key,
                    format!(
                        "= {n}: the operators reach {} l0, so walls need {need_layers} to 10 layers",
                        self.max_radius()
                    ),
                ))
            }
        };
        match &self.case {
            Case::Hydrostatic(c) => {
                at_least("case.width", c.width, 4.0)?;
                at_least("case.depth", c.depth, 4.0)?;
                if let Some(b) = c.breadth {
                    if c.dimension != 3 {
                        return Err(err(
                            "case.breadth",
                            "the breadth along y is a 3D tank's (case.dimension = 3)".into(),
                        ));
                    }
                    at_least("case.breadth", b, 4.0)?;
                }
                layers("case.wall_layers", c.wall_layers)?;
            }
            Case::DamBreak(c) => {
                at_least("case.column_width", c.column_width, 4.0)?;
                at_least("case.column_height", c.column_height, 4.0)?;
                at_least("case.tank_width", c.tank_width, 4.0)?;
                at_least("case.tank_height", c.tank_height, 4.0)?;
                if c.column_width > c.tank_width {
                    return Err(err(
                        "case.column_width",
                        format!(
                            "= {}: the column lies outside the tank (tank_width = {})",
                            c.column_width, c.tank_width
                        ),
                    ));
                }
                if c.column_height > c.tank_height {
                    return Err(err(
                        "case.column_height",
                        format!(
                            "= {}: the column lies outside the tank (tank_height = {})",
                            c.column_height, c.tank_height
                        ),
                    ));
                }
                layers("case.wall_layers", c.wall_layers)?;
                if c.pressure_probes.len() > 4 {
                    return Err(err(
                        "case.pressure_probes",
                        format!("{} probes: at most 4", c.pressure_probes.len()),
                    ));
                }
                for &h in &c.pressure_probes {
                    if !(h.is_finite() && h >= 0.0 && h <= c.tank_height) {
                        return Err(err(
                            "case.pressure_probes",
                            format!("= {h}: a probe height must lie in [0, tank_height = {}]", c.tank_height),
                        ));
                    }
                }
            }
            Case::TaylorGreen(c) => {
                positive_or(file, "case.velocity", c.velocity)?;
                if (1.0 / l0).fract().min(1.0 - (1.0 / l0).fract()) > 1e-6 {
                    return Err(err(
                        "spacing",
                        format!("= {l0}: must divide the unit box into a whole number of particles"),
                    ));
                }
                at_least("spacing (box side 1 m)", 1.0, 2.0 * self.max_radius() + 1.0)?;
                if self.fluid.viscosity <= 0.0 {
                    return Err(err(
                        "fluid.viscosity",
                        "= 0: Taylor–Green needs ν > 0 (Re = U L / ν)".into(),
                    ));
                }
            }
            Case::Poiseuille(c) => {
                at_least("case.width", c.width, 4.0)?;
                at_least("case.length", c.length, 2.0 * self.max_radius() + 1.0)?;
                positive_or(file, "case.body_force", c.body_force)?;
                if ((c.length / l0).round() - c.length / l0).abs() > 1e-6 {
                    return Err(err(
                        "case.length",
                        format!("= {}: must be a whole number of spacings (periodic)", c.length),
                    ));
                }
                if self.fluid.viscosity <= 0.0 {
                    return Err(err("fluid.viscosity", "= 0: Poiseuille flow needs ν > 0".into()));
                }
                layers("case.wall_layers", c.wall_layers)?;
            }
            Case::ClosedTank(c) => {
                at_least("case.width", c.width, 4.0)?;
                at_least("case.height", c.height, 4.0)?;
                layers("case.wall_layers", c.wall_layers)?;
            }
            Case::Shapes(c) => {
                self.validate_shapes(file, c)?;
                if let (Some(n), true) = (c.wall_layers, c.container.is_some() || !c.solid.is_empty()) {
                    layers("case.wall_layers", n)?;
                }
            }
        }
        if let Case::Shapes(_) = &self.case {
            // Each lattice site is visited: a mistyped spacing (billions of
            // sites) is left to the run's memory estimate, which refuses it.
            let geo = geometry(self);
            if geo.sites_bound() <= 2e8 {
                geo.check().map_err(|(key, message)| err(&key, message))?;
                if let Some(b) = match &self.case {
                    Case::Shapes(c) => c.domain.as_ref(),
                    _ => None,
                } {
                    let open_top = build::open_above(b, self.fluid.gravity.vector(geo.d), geo.d);
                    geo.check_inside(&shapes::point(&b.lo), &shapes::point(&b.hi), open_top)
                        .map_err(|(key, message)| err(&key, message))?;
                }
            }
        }
        Ok(())
    }

    /// The shapes, boxes and fields of a scene of shapes: sizes, dimensions
    /// and what each is allowed in 2D and 3D.
    fn validate_shapes(&self, file: &str, c: &Shapes) -> Result<(), SceneError> {
        let err = |key: String, message: String| SceneError {
            file: file.into(),
            key,
            message,
        };
        let d = c.dimension;
        let vector = |key: String, v: &[f64]| {
            if v.len() == d && v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(err(
                    key,
                    format!("= {v:?}: needs {d} finite components (case.dimension = {d})"),
                ))
            }
        };
        let positive = |key: String, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(key, format!("= {}: must be a positive length", Shown(v))))
            }
        };
        let ordered = |key: &str, lo: &[f64], hi: &[f64]| {
            vector(format!("{key}.lo"), lo)?;
            vector(format!("{key}.hi"), hi)?;
            match (0..d).find(|&k| hi[k] <= lo[k]) {
                Some(k) => Err(err(
                    format!("{key}.hi"),
                    format!("= {hi:?}: must exceed lo = {lo:?} along every axis (axis {k} does not: a negative or zero size)"),
                )),
                None => Ok(()),
            }
        };
        if c.fluid.is_empty() {
            return Err(err(
                "case.fluid".into(),
                "no fluid: give at least one [[case.fluid]] shape".into(),
            ));
        }
        for (group, shapes) in [("case.fluid", &c.fluid), ("case.solid", &c.solid)] {
            if shapes.first().is_some_and(|s| s.subtracts()) {
                return Err(err(
                    format!("{group}[0].subtract"),
                    "the first shape cannot subtract (nothing is filled before it)".into(),
                ));
            }
            for (i, s) in shapes.iter().enumerate() {
                let key = format!("{group}[{i}]");
                match s {
                    Shape::Box { lo, hi, .. } => ordered(&key, lo, hi)?,
                    Shape::Sphere { centre, radius, .. } => {
                        vector(format!("{key}.centre"), centre)?;
                        positive(format!("{key}.radius"), *radius)?;
                    }
                    Shape::Ellipsoid { centre, semi_axes, .. } => {
                        vector(format!("{key}.centre"), centre)?;
                        vector(format!("{key}.semi_axes"), semi_axes)?;
                        for a in semi_axes {
                            positive(format!("{key}.semi_axes"), *a)?;
                        }
                    }
                    Shape::Cylinder {
                        centre,
                        axis,
                        radius,
                        length,
                        ..
                    } => {
                        if d != 3 {
                            return Err(err(
                                format!("{key}.shape"),
                                "a cylinder is a 3D shape: in 2D give a box (a cylinder seen side on) or a circle (end on)".into(),
                            ));
                        }
                        vector(format!("{key}.centre"), centre)?;
                        positive(format!("{key}.radius"), *radius)?;
                        positive(format!("{key}.length"), *length)?;
                        let _ = axis;
                    }
                    Shape::Mesh { .. } => {
                        if d != 3 {
                            return Err(err(format!("{key}.shape"), "a mesh is a 3D shape".into()));
                        }
                    }
                    Shape::Polygon { vertices, .. } => {
                        if d != 2 {
                            return Err(err(format!("{key}.shape"), "a polygon is a 2D shape".into()));
                        }
                        if vertices.len() < 3 || vertices.iter().flatten().any(|x| !x.is_finite()) {
                            return Err(err(
                                format!("{key}.vertices"),
                                format!("{} vertices: a polygon needs at least 3, all finite", vertices.len()),
                            ));
                        }
                        let n = vertices.len();
                        let area: f64 = (0..n)
                            .map(|i| {
                                let ([a, b], [c, e]) = (vertices[i], vertices[(i + 1) % n]);
                                a * e - c * b
                            })
                            .sum::<f64>()
                            * 0.5;
                        if area.abs() < self.spacing * self.spacing {
                            return Err(err(
                                format!("{key}.vertices"),
                                format!("encloses {area:.3e} m²: less than one particle's area"),
                            ));
                        }
                    }
                }
            }
        }
        if let Some(k) = &c.container {
            ordered("case.container", &k.lo, &k.hi)?;
            for f in &k.open {
                if f.axis_side().0 >= d {
                    return Err(err(
                        "case.container.open".into(),
                        format!("{f:?}: a face along z in a 2D scene"),
                    ));
                }
            }
        }
        if let Some(b) = &c.domain {
            ordered("case.domain", &b.lo, &b.hi)?;
            for a in &b.periodic {
                let k = a.index();
                if k >= d {
                    return Err(err(
                        "case.domain.periodic".into(),
                        format!("{a:?}: not an axis of a {d}D scene"),
                    ));
                }
                let n = (b.hi[k] - b.lo[k]) / self.spacing;
                if (n - n.round()).abs() > 1e-6 {
                    return Err(err(
                        "case.domain.periodic".into(),
                        format!("the box is {n:.4} spacings long along {a:?}: a periodic axis needs a whole number"),
                    ));
                }
                if let Some(k2) = &c.container {
                    let walled = Geometry::container_of(k2, d).2;
                    if walled[2 * k] || walled[2 * k + 1] {
                        return Err(err(
                            "case.container.open".into(),
                            format!("the domain is periodic along {a:?}: open the container's faces along it"),
                        ));
                    }
                }
            }
        }
        match &c.velocity {
            InitialVelocity::Zero => {}
            InitialVelocity::Uniform { value } => vector("case.velocity.value".into(), value)?,
            InitialVelocity::Affine { u0, gradient, x0 } => {
                if let Some(u) = u0 {
                    vector("case.velocity.u0".into(), u)?;
                }
                if let Some(x) = x0 {
                    vector("case.velocity.x0".into(), x)?;
                }
                if gradient.len() != d
                    || gradient
                        .iter()
                        .any(|r| r.len() != d || r.iter().any(|g| !g.is_finite()))
                {
                    return Err(err(
                        "case.velocity.gradient".into(),
                        format!("must be {d} rows of {d} finite numbers (G[i][j] = ∂u_i/∂x_j)"),
                    ));
                }
            }
            InitialVelocity::TaylorGreen { amplitude, wavelength } => {
                if d != 2 {
                    return Err(err("case.velocity.kind".into(), "taylor_green is a 2D field".into()));
                }
                if !amplitude.is_finite() {
                    return Err(err(
                        "case.velocity.amplitude".into(),
                        format!("= {amplitude}: must be finite"),
                    ));
                }
                positive("case.velocity.wavelength".into(), *wavelength)?;
            }
        }
        let mut names = std::collections::BTreeSet::new();
        let measures = c
            .probe
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("case.probe[{i}]"), &p.name, &p.at, d, p.radius, &p.reference))
            .chain(c.gauge.iter().enumerate().map(|(i, g)| {
                (
                    format!("case.gauge[{i}]"),
                    &g.name,
                    &g.at,
                    d - 1,
                    g.radius,
                    &g.reference,
                )
            }))
            .chain(
                c.front
                    .iter()
                    .enumerate()
                    .map(|(i, f)| (format!("case.front[{i}]"), &f.name, &NO_POINT, 0, 1.0, &f.reference)),
            );
        for (key, name, at, n, radius, reference) in measures {
            if name.is_empty() || !name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_') {
                return Err(err(
                    format!("{key}.name"),
                    format!("= {name:?}: a name is letters, digits and `_` (it names a CSV column and a PNG)"),
                ));
            }
            if !names.insert(name.clone()) {
                return Err(err(
                    format!("{key}.name"),
                    format!("= {name:?}: another probe or gauge has this name"),
                ));
            }
            if at.len() != n || at.iter().any(|x| !x.is_finite()) {
                return Err(err(
                    format!("{key}.at"),
                    format!("= {at:?}: needs {n} finite components (a gauge's are the horizontal ones)"),
                ));
            }
            if !(radius.is_finite() && radius > 0.0 && radius <= 10.0) {
                return Err(err(
                    format!("{key}.radius"),
                    format!("= {radius}: in units of l0, must lie in (0, 10]"),
                ));
            }
            if let Some(r) = reference {
                crate::cases::measure::load_reference(Path::new(&r.file), &r.column)
                    .map_err(|m| err(format!("{key}.reference"), m))?;
                for (k, w) in [("window", r.window), ("plateau", r.plateau)] {
                    if let Some([a, b]) = w {
                        if !(a.is_finite() && b.is_finite() && a < b) {
                            return Err(err(
                                format!("{key}.reference.{k}"),
                                format!("= [{a}, {b}]: must be [start, end] with start < end"),
                            ));
                        }
                    }
                }
                for (k, v) in [
                    ("scale", r.scale),
                    ("time_scale", r.time_scale),
                    ("value_scale", r.value_scale),
                ] {
                    if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
                        return Err(err(
                            format!("{key}.reference.{k}"),
                            format!("= {}: must be positive", Shown(v)),
                        ));
                    }
                }
            }
        }
        for (i, f) in c.front.iter().enumerate() {
            if f.axis.index() >= d {
                return Err(err(
                    format!("case.front[{i}].axis"),
                    format!("{:?}: not an axis of a {d}D scene", f.axis),
                ));
            }
        }
        if let Some(r) = c.reference.as_ref() {
            if matches!(r, Case::Shapes(_)) {
                return Err(err(
                    "case.reference.kind".into(),
                    "a reference is a built-in case, not shapes".into(),
                ));
            }
            // The references' metrics read y as the vertical; only the
            // hydrostatic one knows 3D, and its dimension must be the scene's.
            let ref_d = match r {
                Case::Hydrostatic(h) => h.dimension,
                _ => 2,
            };
            if ref_d != d {
                return Err(err(
                    "case.reference.kind".into(),
                    format!("this reference's metrics are {ref_d}D and the scene is {d}D (`dimension` of the reference, where it has one)"),
                ));
            }
            let mut known = self.clone();
            known.case = r.clone();
            known.validate_case(file).map_err(|e| SceneError {
                key: e.key.replacen("case.", "case.reference.", 1),
                ..e
            })?;
        }
        if !c.solid.is_empty() && self.pressure.walls == WallModel::Mirror {
            return Err(err(
                "pressure.walls".into(),
                "= \"mirror\": mirror walls are the container's planes; solid walls (case.solid) need `walls = \"rows\"`"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// The point of a measurement that has none (a front).
static NO_POINT: Vec<f64> = Vec::new();

fn positive_or(file: &str, key: &str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SceneError {
            file: file.into(),
            key: key.into(),
            message: format!("= {}: must be a positive number", Shown(v)),
        })
    }
}
