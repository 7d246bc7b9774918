//! What a study varies and measures per case: the reference length that
//! `--resolutions N` divides, and the error metrics of the case's summary.

use crate::scene::Case;

/// The length `L` with `l0 = L / N` for `--resolutions N`, and what it is.
pub fn reference_length(case: &Case) -> (f64, &'static str) {
    match case {
        // The periodic box is the unit square (cases::taylor_green).
        Case::TaylorGreen(_) => (1.0, "box side"),
        Case::DamBreak(c) => (c.column_width, "column width a"),
        Case::Hydrostatic(c) => (c.depth, "water depth H"),
        Case::Poiseuille(c) => (c.width, "channel width"),
        Case::ClosedTank(c) => (c.height, "tank height"),
        Case::Shapes(c) => match c.reference.as_ref() {
            Some(r) => reference_length(r),
            None => {
                let (lo, hi) = crate::scene::shapes::region_bounds(&c.fluid, c.dimension).unwrap_or_default();
                ((hi - lo).max(), "the fluid's largest extent")
            }
        },
    }
}

/// The error metrics (keys of the summary's `metrics`) of a case; the first
/// is the headline error. Empty for a case without a reference.
pub fn error_metrics(case: &Case) -> &'static [&'static str] {
    match case {
        Case::TaylorGreen(_) => &["l1_speed_error", "linf_velocity_error", "decay_rate_error"],
        Case::DamBreak(_) => &["front_rms_error", "front_rms_error_vs_ko1996_mps", "height_rms_error"],
        Case::Hydrostatic(_) => &[
            "mean_bottom_pressure_error",
            "pressure_gradient_error",
            "pressure_noise",
        ],
        Case::Poiseuille(_) => &["centreline_velocity_error", "profile_linf_error"],
        Case::ClosedTank(_) => &["pressure_gradient_error", "mean_pressure_drift"],
        // Without a known reference, nothing to measure an error against.
        Case::Shapes(c) => c.reference.as_ref().map_or(&[], error_metrics),
    }
}
