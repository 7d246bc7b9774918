//! The scene file (`cases/*.toml`): what a run computes, by name, with every
//! value checked before anything runs. Unknown keys and names are errors.

use serde::{Deserialize, Serialize};

/// A whole scene file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Free text shown in the summary.
    #[serde(default)]
    pub title: String,
    /// The geometry, initial condition and reference of the case.
    pub case: Case,
    pub fluid: Fluid,
    /// Particle spacing `l0` [m].
    pub spacing: f64,
    pub method: Method,
    #[serde(default)]
    pub pressure: Pressure,
    /// Free-surface detection; only scenes with a free surface may have it.
    #[serde(default)]
    pub free_surface: Option<FreeSurface>,
    pub time: Time,
    /// Particle shifting (Xu et al. 2009; Lind et al. 2012); off when absent.
    #[serde(default)]
    pub shifting: Option<Shifting>,
    /// Koshizuka's collision model; off when absent.
    #[serde(default)]
    pub collision: Option<Collision>,
    #[serde(default)]
    pub output: Output,
    /// A disordered start: fluid particles displaced from the lattice; off when absent.
    #[serde(default)]
    pub jitter: Option<Jitter>,
}

/// Each fluid particle moved by a uniform random offset in `[−a, a] l0` per
/// axis (a seeded SplitMix64 stream: the same seed gives the same start).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Jitter {
    /// `a`, in units of `l0`, in [0, 0.5).
    pub amplitude: f64,
    #[serde(default)]
    pub seed: u64,
}

/// Koshizuka & Oka (1996): particles closer than `distance · l0` bounce with restitution `restitution`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Collision {
    #[serde(default = "half")]
    pub distance: f64,
    #[serde(default = "restitution")]
    pub restitution: f64,
}

/// The cases mpsph knows, each with its own geometry and reference.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Case {
    /// Tank at rest: width × depth of water, open top.
    Hydrostatic(Hydrostatic),
    /// Koshizuka & Oka (1996) dam break: column in a tank.
    DamBreak(DamBreak),
    /// Periodic unit box, Re = U L / ν (Taylor & Green 1937).
    TaylorGreen(TaylorGreen),
    /// Body-force channel between two walls, periodic along it (Morris et al. 1997).
    Poiseuille(Poiseuille),
    /// A box filled with water, walls all round, no free surface.
    ClosedTank(ClosedTank),
    /// Any geometry: fluid and walls built from shapes, in 2D or 3D (no
    /// reference; the summary reports the fluid's integrals).
    Shapes(Box<Shapes>),
}

/// A scene made of shapes: fluid regions and walls filled on the lattice of
/// `spacing` (`scene::shapes`). Everything is in metres; a point or vector
/// has `dimension` components.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Shapes {
    /// 2 or 3.
    #[serde(default = "two")]
    pub dimension: usize,
    /// Layers of wall particles (1 carrying pressure, the rest dummies);
    /// default: enough for the operators' reach, `⌈r_e / l0⌉`.
    #[serde(default)]
    pub wall_layers: Option<usize>,
    /// A box tank: wall layers outside `[lo, hi]`, except on its `open` faces.
    #[serde(default)]
    pub container: Option<Container>,
    /// The fluid: the union of these shapes, in order (a `subtract = true`
    /// shape removes what the shapes before it filled).
    pub fluid: Vec<Shape>,
    /// Solid walls (obstacles): shapes combined the same way, filled with wall
    /// particles `wall_layers` deep below their surface.
    #[serde(default)]
    pub solid: Vec<Shape>,
    /// The computational box; needed when an axis is periodic. Default: the
    /// container with its walls, or the fluid's box widened by its own size,
    /// open above when there is gravity.
    #[serde(default)]
    pub domain: Option<DomainBox>,
    /// The fluid's velocity at t = 0.
    #[serde(default)]
    pub velocity: InitialVelocity,
    /// The fluid's pressure at t = 0.
    #[serde(default)]
    pub initial_pressure: InitialPressure,
    /// Pressure probes at points (a time-series column each).
    #[serde(default)]
    pub probe: Vec<Probe>,
    /// Water-height gauges: vertical lines through the fluid.
    #[serde(default)]
    pub gauge: Vec<Gauge>,
    /// Front trackers: how far the main body of water reaches along an axis.
    #[serde(default)]
    pub front: Vec<Front>,
    /// A reference the code knows, by the name and parameters of a built-in
    /// case (`kind = "dam_break"`, `"taylor_green"`, …): its error metrics
    /// come first in the summary, as that case's would.
    #[serde(default)]
    pub reference: Option<Case>,
}

/// The pressure at a point: the mean over the fluid and wall particles
/// within `radius · l0` of it (a sensor-sized patch, as the dam break's
/// wall probes; single particle pressures are noisy).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    /// The column's name in the time series and the summary.
    pub name: String,
    pub at: Vec<f64>,
    /// In units of `l0`: the patch's radius, or the kernel's support.
    #[serde(default = "two_f64")]
    pub radius: f64,
    #[serde(default)]
    pub method: ProbeMethod,
    #[serde(default)]
    pub reference: Option<Reference>,
}

/// How a probe reads the pressure at its point.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ProbeMethod {
    /// The mean over the fluid and wall particles within the radius.
    #[default]
    Patch,
    /// The paper's eq. (37), `⟨P⟩ = Σ_b (m/ρ_b) P_b W(x_b − x)` over the
    /// fluid, with the Wendland C2 kernel of support `radius · l0` and
    /// `m/ρ_b = l0^d`: unnormalised, so it reads low where the support
    /// is cut by a wall or the free surface.
    Kernel,
}

/// The water height over the floor at a horizontal position: the fluid
/// volume near the vertical line, weighted by a smooth profile of radius
/// `radius · l0` across it, divided by the profile's cross-section (a drop of
/// spray counts only with its volume).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Gauge {
    pub name: String,
    /// The horizontal coordinates: x in 2D, (x, y) in 3D.
    pub at: Vec<f64>,
    /// In units of `l0`; at 3 the profile's lattice sum is within 0.7 % of
    /// its integral whatever the line's place on the lattice (1.3 % at 2).
    #[serde(default = "three_f64")]
    pub radius: f64,
    #[serde(default)]
    pub reference: Option<Reference>,
}

/// The front of the main body of water along `axis`: the furthest fluid
/// particle with at least 4 fluid neighbours within 2.1 l0 (spray left out,
/// as the dam break's front), plus l0/2; `backward` tracks the smallest
/// coordinate instead (minus l0/2).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Front {
    pub name: String,
    pub axis: Axis,
    #[serde(default)]
    pub backward: bool,
    #[serde(default)]
    pub reference: Option<Reference>,
}

/// A measured signal to compare with: a CSV file (`#` lines are comments,
/// then a header; the first column is time in s), relative to the scene file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Reference {
    pub file: String,
    pub column: String,
    /// The time window of the RMS error [s]; default: the run's span.
    #[serde(default)]
    pub window: Option<[f64; 2]>,
    /// The RMS error is divided by this; default: the reference's largest |value| in the window.
    #[serde(default)]
    pub scale: Option<f64>,
    /// Arrival: the first time the signal exceeds this (run and reference alike).
    #[serde(default)]
    pub threshold: Option<f64>,
    /// A window [s] whose mean is the plateau (run and reference alike).
    #[serde(default)]
    pub plateau: Option<[f64; 2]>,
    /// The reference's times are multiplied by this (a dimensionless
    /// reference, `T = t √(2g/a)`, takes `1/√(2g/a)`).
    #[serde(default)]
    pub time_scale: Option<f64>,
    /// The reference's values are multiplied by this.
    #[serde(default)]
    pub value_scale: Option<f64>,
}

/// A box tank's inside and the faces without a wall.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Container {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Faces left open: `"+y"` is the top of a 2D tank, `"+z"` of a 3D one.
    #[serde(default)]
    pub open: Vec<Face>,
}

/// A face of a box: the axis and the side.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
pub enum Face {
    #[serde(rename = "-x")]
    XLo,
    #[serde(rename = "+x")]
    XHi,
    #[serde(rename = "-y")]
    YLo,
    #[serde(rename = "+y")]
    YHi,
    #[serde(rename = "-z")]
    ZLo,
    #[serde(rename = "+z")]
    ZHi,
}

impl Face {
    /// (axis, +1 for the upper face, −1 for the lower).
    pub fn axis_side(self) -> (usize, f64) {
        match self {
            Face::XLo => (0, -1.0),
            Face::XHi => (0, 1.0),
            Face::YLo => (1, -1.0),
            Face::YHi => (1, 1.0),
            Face::ZLo => (2, -1.0),
            Face::ZHi => (2, 1.0),
        }
    }
}

/// The computational box and its periodic axes.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DomainBox {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Axes along which the box wraps round (a whole number of spacings long).
    #[serde(default)]
    pub periodic: Vec<Axis>,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// One shape of a fluid or solid region. `subtract = true` removes it from
/// what the shapes before it filled, instead of adding it.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// `[lo, hi]`, axis-aligned.
    Box {
        lo: Vec<f64>,
        hi: Vec<f64>,
        #[serde(default)]
        subtract: bool,
    },
    /// A disc in 2D, a ball in 3D.
    #[serde(alias = "circle")]
    Sphere {
        centre: Vec<f64>,
        radius: f64,
        #[serde(default)]
        subtract: bool,
    },
    /// Semi-axes along x, y (and z).
    #[serde(alias = "ellipse")]
    Ellipsoid {
        centre: Vec<f64>,
        semi_axes: Vec<f64>,
        #[serde(default)]
        subtract: bool,
    },
    /// 3D: a circular cylinder about `axis` through `centre`, `length` long
    /// (centred on `centre`).
    Cylinder {
        centre: Vec<f64>,
        axis: Axis,
        radius: f64,
        length: f64,
        #[serde(default)]
        subtract: bool,
    },
    /// 2D: a simple polygon, its vertices in order (either orientation).
    Polygon {
        vertices: Vec<[f64; 2]>,
        #[serde(default)]
        subtract: bool,
    },
    /// 3D: a closed triangle mesh (STL, ASCII or binary; the file relative
    /// to the scene's), inside by its winding number.
    Mesh {
        file: String,
        #[serde(default)]
        subtract: bool,
        /// The triangles, read when the scene is parsed.
        #[serde(skip)]
        mesh: Option<std::sync::Arc<super::shapes::TriMesh>>,
    },
}

/// The fluid's velocity at t = 0.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum InitialVelocity {
    #[default]
    Zero,
    Uniform {
        value: Vec<f64>,
    },
    /// `u = u0 + G (x − x0)`: `gradient` is `G` by rows (`G[i][j] = ∂u_i/∂x_j`);
    /// a rigid rotation at rate ω is `[[0, −ω], [ω, 0]]`, a pure strain is symmetric.
    Affine {
        #[serde(default)]
        u0: Option<Vec<f64>>,
        gradient: Vec<Vec<f64>>,
        #[serde(default)]
        x0: Option<Vec<f64>>,
    },
    /// 2D: `u = −U cos(2πx/L) sin(2πy/L)`, `v = U sin(2πx/L) cos(2πy/L)`.
    TaylorGreen {
        amplitude: f64,
        wavelength: f64,
    },
}

/// The fluid's pressure at t = 0.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum InitialPressure {
    #[default]
    Zero,
    /// `ρ |g| (h_top − h)`, `h` the height against gravity, `h_top` half a
    /// spacing above the highest fluid particle.
    Hydrostatic,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Hydrostatic {
    /// 2 or 3: the depth is along y in 2D, along z in 3D.
    #[serde(default = "two")]
    pub dimension: usize,
    /// Tank width [m] (along x).
    pub width: f64,
    /// 3D: the tank's breadth along y [m] (default: the width).
    #[serde(default)]
    pub breadth: Option<f64>,
    /// Water depth `H` [m].
    pub depth: f64,
    /// Wall layers (1 wall + the rest dummy).
    #[serde(default = "default_layers")]
    pub wall_layers: usize,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DamBreak {
    /// Column width `a` [m].
    pub column_width: f64,
    /// Column height [m] (`n² a`).
    pub column_height: f64,
    /// Tank width [m].
    pub tank_width: f64,
    /// Tank wall height [m].
    pub tank_height: f64,
    #[serde(default = "default_layers")]
    pub wall_layers: usize,
    /// Heights [m] of pressure probes on the downstream wall `x = tank_width`
    /// (Lobovský et al. 2014: P1 at 0.003 m); at most 4.
    #[serde(default)]
    pub pressure_probes: Vec<f64>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TaylorGreen {
    /// Velocity scale `U` [m/s]; box side `L` is 1 m; `ν = U L / Re` comes from `fluid.viscosity`.
    #[serde(default = "one")]
    pub velocity: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Poiseuille {
    /// Channel width `L` between the walls [m].
    pub width: f64,
    /// Periodic length along the channel [m].
    pub length: f64,
    /// Body force per unit mass `F` along the channel [m/s²].
    pub body_force: f64,
    #[serde(default = "default_layers")]
    pub wall_layers: usize,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedTank {
    pub width: f64,
    pub height: f64,
    #[serde(default = "default_layers")]
    pub wall_layers: usize,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// Density `ρ` [kg/m³].
    pub density: f64,
    /// Kinematic viscosity `ν` [m²/s]; 0 skips the viscous step.
    #[serde(default)]
    pub viscosity: f64,
    /// Speed of sound `c` [m/s] (the Kondo & Koshizuka source's compressibility `1/(ρ c²)`).
    #[serde(default = "sound_speed")]
    pub sound_speed: f64,
    /// Gravity [m/s²]: a number points down the last axis (−y in 2D, −z in
    /// 3D), 0 for none; or a vector of the scene's dimension.
    #[serde(default)]
    pub gravity: Gravity,
    /// Viscous term by backward Euler, `(I − Δt ν L) u* = u^n`, in a second
    /// PETSc solve (options prefix `viscous_`): no stability limit.
    #[serde(default)]
    pub implicit_viscosity: bool,
}

/// Gravity: its magnitude down the last axis, or a vector.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(
    untagged,
    expecting = "a number (m/s², pointing down the last axis) or a vector [gx, gy] / [gx, gy, gz]"
)]
pub enum Gravity {
    Down(f64),
    Vector(Vec<f64>),
}

impl Default for Gravity {
    fn default() -> Self {
        Gravity::Down(0.0)
    }
}

impl Gravity {
    /// The vector in `d` dimensions (components beyond `d` are zero).
    pub fn vector(&self, d: usize) -> crate::geometry::Vec3 {
        let mut g = crate::geometry::Vec3::zeros();
        match self {
            Gravity::Down(m) => g[d - 1] = -m,
            Gravity::Vector(v) => {
                for (k, c) in v.iter().enumerate().take(d) {
                    g[k] = *c;
                }
            }
        }
        g
    }
    /// `|g|`.
    pub fn magnitude(&self) -> f64 {
        match self {
            Gravity::Down(m) => m.abs(),
            Gravity::Vector(v) => v.iter().map(|c| c * c).sum::<f64>().sqrt(),
        }
    }
}

/// How the operators are built (paper §3–5).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Method {
    /// MPS with weight `w` (Koshizuka & Oka 1996).
    Mps(MpsMethod),
    /// ISPH with an SPH kernel.
    Isph(IsphMethod),
    /// ISPH built from an MPS weight by the paper's conversions (§5, §6.4):
    /// `W_∇`, `W_Δ` of `w`; reproduces the MPS run to solver tolerance.
    IsphTwin(MpsMethod),
}

/// The MPS weight and radii in units of `l0` (Koshizuka's 2.1 / 2.1 / 3.1).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MpsMethod {
    #[serde(default = "koshizuka")]
    pub weight: String,
    #[serde(default = "re_small")]
    pub re_number_density: f64,
    #[serde(default = "re_small")]
    pub re_gradient: f64,
    #[serde(default = "re_large")]
    pub re_laplacian: f64,
    #[serde(default)]
    pub normalisation: Normalisation,
    /// Consistency correction of gradient and divergence.
    #[serde(default)]
    pub gradient_correction: GradientCorrection,
    /// The Laplacian's pair weight: Koshizuka & Oka's `w`, or Khayyer & Gotoh's (2010) higher-order one.
    #[serde(default)]
    pub laplacian: LaplacianForm,
}

impl Default for MpsMethod {
    fn default() -> Self {
        MpsMethod {
            weight: koshizuka(),
            re_number_density: re_small(),
            re_gradient: re_small(),
            re_laplacian: re_large(),
            normalisation: Normalisation::default(),
            gradient_correction: GradientCorrection::None,
            laplacian: LaplacianForm::default(),
        }
    }
}

/// The MPS Laplacian's pair weight.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum LaplacianForm {
    /// `L_ij = 2d/(λ n0) w(r_ij)` (Koshizuka & Oka 1996).
    #[default]
    Mps,
    /// HL, Khayyer & Gotoh (2010): the divergence of the weight's gradient,
    /// `K(r) = w'' + (d − 3) w'/r` (`3 r_e/r³` in 2D for Koshizuka's weight),
    /// normalised on the lattice (`2d / Σ r² K`) so that it is exact there.
    Hl,
}

/// An SPH kernel and its support `h` in units of `l0` (density, gradient and Laplacian alike).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct IsphMethod {
    #[serde(default = "wendland")]
    pub kernel: String,
    #[serde(default = "re_large")]
    pub h: f64,
    /// Consistency correction of gradient and divergence.
    #[serde(default)]
    pub gradient_correction: GradientCorrection,
}

impl Default for IsphMethod {
    fn default() -> Self {
        IsphMethod {
            kernel: wendland(),
            h: re_large(),
            gradient_correction: GradientCorrection::None,
        }
    }
}

/// Consistency correction of the first-order operators.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum GradientCorrection {
    /// The method's own operators.
    #[default]
    None,
    /// Exact for linear fields: `M_i⁻¹` (Randles & Libersky 1996; Bonet & Lok 1999).
    Renormalised,
    /// Exact for quadratic fields: least squares (Tamai & Koshizuka 2014), 2D.
    Lsmps,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Normalisation {
    /// `n0`, `λ` summed on the initial lattice (what most MPS codes do).
    #[default]
    Lattice,
    /// `n0 = A_0 r_e^d / l0^d`, `λ = r_e² A_2 / A_0`.
    Integral,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Pressure {
    #[serde(default)]
    pub source: Source,
    /// Relaxation `γ` of the density source (Koshizuka's textbook: 0.2 … 1).
    #[serde(default = "relaxation")]
    pub relaxation: f64,
    /// Weight of the density term in the mixed source (0 = divergence only).
    #[serde(default = "half")]
    pub mixed_weight: f64,
    /// Artificial compressibility `α` [1/Pa] on the PPE diagonal (Ikeda et al. 2001); 0 for none.
    #[serde(default)]
    pub compressibility: f64,
    #[serde(default)]
    pub gradient: Gradient,
    /// Set negative pressures to zero before the gradient (Koshizuka's textbook).
    #[serde(default)]
    pub clamp_negative: bool,
    /// Relative tolerance of the pressure solve (`-ksp_rtol` overrides).
    #[serde(default = "rtol")]
    pub rtol: f64,
    /// Relaxes the interior's density error over this time τ [s]: the
    /// source of a fluid particle with no free-surface particle within the
    /// search radius gains `−(ρ/(Δt τ))(n*/n0 − 1)` (a mixed source of weight
    /// `Δt/τ`: Δt⁻¹ as Δt → 0, like the divergence term). Off when absent;
    /// the shipped free-surface scenes set 0.02 s (README, "The fluid's volume").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density_relaxation_time: Option<f64>,
    /// PETSc options for the pressure solve, as on the command line
    /// (`"-pc_type bjacobi -sub_pc_type icc"`): the scene's choice of solver,
    /// over mpsph's defaults and under any option the user gives.
    #[serde(default)]
    pub petsc_options: String,
    /// Where gravity enters: in the pressure (the PPE solves for `Π = P − ρ g·x`)
    /// or as a body force in the explicit stage.
    #[serde(default)]
    pub gravity: GravityForm,
    /// How walls enter the pressure operators.
    #[serde(default)]
    pub walls: WallModel,
    /// The source of a wall particle's PPE row (`walls = "rows"`).
    #[serde(default)]
    pub wall_rows: WallRows,
    /// Renormalise the pressure gradient at free-surface particles (where half
    /// the support is missing), `M_i⁻¹` with the eigenvalues of `M_i` kept ≥ 1/4.
    #[serde(default = "yes")]
    pub surface_correction: bool,
}

/// Where gravity enters the step.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum GravityForm {
    /// The modified pressure `Π = P − ρ g·x` (gravity as a potential): a fluid
    /// at rest is `Π` constant, exact for every operator that is exact for constants.
    #[default]
    Pressure,
    /// `u* = u^n + Δt g` in the explicit stage (Koshizuka & Oka 1996).
    BodyForce,
}

/// How wall and dummy particles enter the PPE, the gradient and the divergence.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum WallModel {
    /// Every wall and dummy particle is a ghost of the fluid particle nearest
    /// its mirror image in the wall: that particle's `Π` and its velocity with
    /// the normal part reversed, a wall with `∂Π/∂n = 0` and no flux through
    /// it (mirror particles: Takeda et al. 1994; Lind et al. 2012). No PPE rows.
    #[default]
    Mirror,
    /// Wall particles are PPE rows (`wall_rows` says their source) and dummies
    /// only complete the number density (Koshizuka & Oka 1996).
    Rows,
}

/// What a wall particle's PPE row says (`walls = "rows"`).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum WallRows {
    /// No source: the wall's pressure is the harmonic extension of its
    /// neighbours' (no fluid in a wall cell, no divergence or density error there).
    #[default]
    Neumann,
    /// The fluid's source evaluated at the wall particle (Koshizuka & Oka 1996).
    Source,
}

impl Pressure {
    /// `petsc_options` as (name, value) pairs: a name is a token `-x…` with a
    /// letter after the dash, its value the next token unless that is a name.
    pub fn petsc_option_pairs(&self) -> Result<Vec<(String, Option<String>)>, String> {
        let is_name = |t: &str| t.starts_with('-') && t[1..].starts_with(|c: char| c.is_ascii_alphabetic());
        let mut out: Vec<(String, Option<String>)> = Vec::new();
        for t in self.petsc_options.split_whitespace() {
            if is_name(t) {
                out.push((t.to_string(), None));
            } else {
                match out.last_mut() {
                    Some((_, v @ None)) => *v = Some(t.to_string()),
                    _ => return Err(format!("`{t}` is neither an option (`-name`) nor the value of one")),
                }
            }
        }
        Ok(out)
    }
}

impl Default for Pressure {
    fn default() -> Self {
        Pressure {
            source: Source::default(),
            relaxation: relaxation(),
            mixed_weight: half(),
            compressibility: 0.0,
            gradient: Gradient::default(),
            clamp_negative: false,
            rtol: rtol(),
            density_relaxation_time: None,
            petsc_options: String::new(),
            gravity: GravityForm::default(),
            walls: WallModel::default(),
            wall_rows: WallRows::default(),
            surface_correction: true,
        }
    }
}

/// The right-hand side of the PPE (paper eqs. 8, 31 and §6.3).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// `(ρ/Δt) ∇·u*` (eq. 8; Cummins & Rudman 1999).
    #[default]
    Divergence,
    /// `−γ (ρ/Δt²)(n* − n0)/n0` (eq. 31; Koshizuka & Oka 1996).
    Density,
    /// Weighted sum of both (Zhou 2010; Tanaka & Masunaga 2010).
    Mixed,
    /// HS, Khayyer & Gotoh (2009): `−(ρ/(n0 Δt)) Dn*/Dt`, the number density's
    /// time derivative taken from the weight's gradient and `u*`.
    Hs,
    /// ECS, Khayyer & Gotoh (2011): HS plus `−(ρ/(n0 Δt))[α Dn/Dt + β (n* − n0)/Δt]`
    /// with `α = |n* − n0|/n0`, `β = |Δt Dn/Dt|/n0`: coefficients from the state, none to tune.
    Ecs,
    /// Kondo & Koshizuka (2011): `−(ρ/Δt²)[(n* − n^n)/n0 + γ (n* − n0)/n0]`, the
    /// step's density change plus a relaxed deviation (`relaxation` = γ), with
    /// the compressibility `1/(ρ c²)` of `fluid.sound_speed` on the diagonal.
    KondoKoshizuka,
}

/// The pressure-gradient form of the velocity correction (eqs. 9, 13, 17).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Gradient {
    /// Koshizuka & Oka's `P_j − P_min,i` (stable for free surfaces).
    #[default]
    Pmin,
    /// `P_j − P_i`, the plain difference form.
    Difference,
    /// Monaghan's symmetric form.
    Symmetric,
    /// CMPS, Khayyer & Gotoh (2008): `(P_i − P̂_i) + (P_j − P̂_j)`, antisymmetric
    /// pair forces (momentum conserved), every pair repulsive.
    Cmps,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FreeSurface {
    /// `n_i < β n0` marks a free-surface particle (Koshizuka & Oka: 0.97).
    #[serde(default = "beta")]
    pub beta: f64,
    /// Second criterion: fewer than this fraction of the lattice neighbour count (Tanaka & Masunaga 2010).
    #[serde(default = "neighbour_ratio")]
    pub neighbour_ratio: f64,
    /// Radius of both criteria's sums, in units of `l0` (Koshizuka & Oka's 2.1),
    /// whatever the operators' radii: a wider support would mark rows below the surface.
    #[serde(default = "re_small")]
    pub radius: f64,
    /// A candidate whose neighbours' weighted centroid lies within
    /// `asymmetry · l0` of it stays inside (Wang et al. 2016: 0.2); 0 turns the test off.
    #[serde(default = "asymmetry")]
    pub asymmetry: f64,
    /// When a wall particle is dry (free-surface, `P = 0`).
    #[serde(default)]
    pub dry_wall: DryWall,
}

/// When a wall particle counts as dry, above the water.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum DryWall {
    /// No fluid particle within the criterion's radius.
    #[default]
    NoFluid,
    /// `n_i < β n0`, as a fluid particle (Koshizuka & Oka 1996).
    Density,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    /// End time [s].
    pub end: f64,
    /// Courant number `C = u_max Δt / l0` (default 0.2).
    #[serde(default = "courant")]
    pub courant: f64,
    /// Viscous number `ν Δt / l0²` limit of the explicit viscous step.
    #[serde(default = "diffusion")]
    pub diffusion: f64,
    /// A fixed step [s]; when given, the Courant and viscous limits are only checked.
    #[serde(default)]
    pub dt: Option<f64>,
    /// Largest step [s] (the first steps of a flow at rest).
    #[serde(default)]
    pub dt_max: Option<f64>,
    /// Positions by eq. (10) (`implicit`) or Crank–Nicolson eq. (11).
    #[serde(default)]
    pub positions: Positions,
    /// What a step beyond the explicit viscous stability limit `C l0²/ν` does.
    #[serde(default)]
    pub viscous_limit: ViscousLimit,
    /// A fluid particle faster than this [m/s] stops the run (a blow-up, however
    /// slowly Δt shrinks). Default: ten times the scene's velocity scale, the
    /// largest initial speed or the free-fall speed √(2 |g| L) over the fluid's
    /// initial extent `L` along the body force, whichever is larger.
    #[serde(default)]
    pub speed_limit: Option<f64>,
}

/// A time step longer than the explicit viscous limit (`solver::viscous`).
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ViscousLimit {
    /// Stop before the run starts, naming the limit.
    #[default]
    Refuse,
    /// Split the viscous stage into equal sub-steps within the limit.
    Substep,
    /// Take the step anyway (stability studies: the run then blows up).
    Ignore,
}

#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Positions {
    /// `r^{n+1} = r^n + Δt u^{n+1}` (eq. 10).
    #[default]
    Implicit,
    /// `r^{n+1} = r^n + Δt (u^{n+1} + u^n)/2` (eq. 11).
    CrankNicolson,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Shifting {
    /// `D = coefficient · r_e · u_max Δt` in `δr = −D ∇C` (Skillen et al. 2013, A = 2).
    #[serde(default = "shift_coefficient")]
    pub coefficient: f64,
    /// Keep a shift from carrying a particle past a wall's limit, where the
    /// wall would put it back, so that the velocity's correction `(δr·∇)u`
    /// reads the shift that is made (README, "Resolution, Courant number,
    /// round-off": without it, mirror walls let the fluid's first column run
    /// up the wall, and the fluid next to every wall thins to 0.95–0.98 n0
    /// at l0 = H/120). On by default; `false` gives the scheme before it.
    #[serde(default = "yes")]
    pub limit_at_walls: bool,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Simulated time between VTU frames [s]; 0 writes only the last one.
    #[serde(default)]
    pub frame_interval: f64,
}

impl Default for Output {
    fn default() -> Self {
        Output { frame_interval: 0.0 }
    }
}

impl Default for FreeSurface {
    fn default() -> Self {
        FreeSurface {
            beta: beta(),
            neighbour_ratio: neighbour_ratio(),
            radius: re_small(),
            asymmetry: asymmetry(),
            dry_wall: DryWall::default(),
        }
    }
}

fn three_f64() -> f64 {
    3.0
}
fn two_f64() -> f64 {
    2.0
}
fn two() -> usize {
    2
}
fn default_layers() -> usize {
    3
}
fn one() -> f64 {
    1.0
}
fn koshizuka() -> String {
    "koshizuka".into()
}
fn wendland() -> String {
    "wendland_c2".into()
}
fn re_small() -> f64 {
    2.1
}
fn re_large() -> f64 {
    3.1
}
fn relaxation() -> f64 {
    0.2
}
fn restitution() -> f64 {
    0.2
}
fn half() -> f64 {
    0.5
}
fn rtol() -> f64 {
    crate::petsc::PRESSURE_RTOL
}
fn beta() -> f64 {
    0.97
}
fn sound_speed() -> f64 {
    1500.0
}
fn yes() -> bool {
    true
}
fn asymmetry() -> f64 {
    0.2
}
fn neighbour_ratio() -> f64 {
    0.8
}
fn courant() -> f64 {
    0.2
}
fn diffusion() -> f64 {
    0.125
}
fn shift_coefficient() -> f64 {
    2.0
}
