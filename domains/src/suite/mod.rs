//! The benchmark suite's plants (docs/spec.md §2.4–§2.7), each written once as a
//! [`SmoothDynamics`](crate::SmoothDynamics): a mass–spring–damper, a planar quadrotor, a
//! two-link arm and a differential-drive robot, of graded size and structure. What they share is
//! here: diagonal matrices, and drawing the truth again until it is physical.

mod diff_drive;
mod mass_spring_damper;
mod quadrotor;
mod two_link_arm;

pub use diff_drive::DiffDrive;
pub use mass_spring_damper::MassSpringDamper;
pub use quadrotor::Quadrotor;
pub use two_link_arm::TwoLinkArm;

use nalgebra::{DMatrix, DVector};

use crate::plant::{PlantSpec, sample_gaussian, split_joint};

/// `diag(values)`.
fn diagonal(values: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_row_slice(values))
}

/// The first `ny` rows and columns of `diag(values)`: the noise of the leading `ny` observations.
fn leading_diagonal(values: &[f64], ny: usize) -> DMatrix<f64> {
    diagonal(&values[..ny])
}

/// Whether each of the first `k` states lies within `band` of the goal's: the success test of the
/// plants that succeed by position (the mass's, the quadrotor's, the arm's joints).
fn leading_states_within(x: &[f64], spec: &PlantSpec, k: usize, band: f64) -> bool {
    x[..k]
        .iter()
        .zip(spec.goal.iter())
        .all(|(xi, gi)| (xi - gi).abs() <= band)
}

/// A draw of `spec.prior` whose parameters each lie at or above `floor` (drawn again until they
/// do), split into `(x, θ)`: a negative mass, radius or stiffness is no plant.
fn sample_truth_above(
    spec: &PlantSpec,
    floor: &[f64],
    rng: &mut dyn rand::RngCore,
) -> (DVector<f64>, DVector<f64>) {
    let nx = spec.dims.nx;
    loop {
        let s = sample_gaussian(&spec.prior, rng);
        if floor.iter().enumerate().all(|(i, low)| s[nx + i] >= *low) {
            return split_joint(&s, nx);
        }
    }
}
