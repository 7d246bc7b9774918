//! Discrete operators on particles: MPS and ISPH gradient, divergence and
//! Laplacian as pair coefficients (`pair_coefficients`), applied by `apply`
//! and assembled into the pressure matrix by the projection solver.

pub mod accuracy;
pub mod apply;
pub mod correction;
pub mod interpolation;
pub mod lsmps;
pub mod mps;
pub mod pair_coefficients;
pub mod particle_sets;
pub mod sph;

pub use accuracy::{observed_order, operator_errors, sine_field, OperatorErrors};
pub use apply::{
    add_divergence_terms, add_gradient_terms, add_pmin_term, cmps_gradient, directional_derivative, divergence,
    gradient, gradient_pmin, laplacian, local_minimum, symmetric_gradient, vector_laplacian,
};
pub use correction::{
    bounded_inverse, corrected_divergence, corrected_gradient, correction_matrices, invert_moments, moment_matrices,
    moment_matrices_at,
};
pub use interpolation::Interpolator;
pub use mps::{mps_constants, mps_constants_of, AsDynWeight, MpsOperators, Normalisation, OperatorConstants};
pub use pair_coefficients::{laplacian_entries, Factors, PairCoefficients};
pub use sph::{sph_density, SphOperators, Volumes};

/// Why an operator cannot be built or applied.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OperatorError {
    #[error("weight `{name}` is singular at q = 0: its W_Σ cannot interpolate (paper §6.2); pick a finite weight")]
    SingularWeight { name: &'static str },
    #[error("kernel `{name}` is infinite at q = 0: it cannot interpolate")]
    SingularKernel { name: String },
    #[error("neighbour search radius {radius} is smaller than the operator's support {needed}")]
    SearchRadiusTooSmall { radius: f64, needed: f64 },
}
