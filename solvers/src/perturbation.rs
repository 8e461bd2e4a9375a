//! The estimators' points of the one-ulp perturbations of `domains::perturb`, with which the
//! golden fixtures' rounding spreads are measured: what each point moves here, and the name a
//! fixture file gives it. `domains` keeps the mechanism and does not know which estimator
//! computes the quantities its points stand for.

use domains::perturb::Point;

/// The name a fixture file gives `point`.
pub fn perturbation_name(point: Point) -> &'static str {
    match point {
        // Every state a plant's `step` returns.
        Point::PlantStep => "plant step",
        // The EKF's predicted covariance `Σp = A Σ Aᵀ + W` (`CovarianceStep::predict_cov`).
        Point::PredictedCovariance => "EKF predicted covariance",
        // The regression estimator's accumulated information matrix (`Regression::update`).
        Point::RegressionInformation => "regression information",
        // A plant's transcendental functions (the cart-pole's `sin ψ`, `cos ψ`): another
        // platform's maths library may round them differently.
        Point::Transcendental => "plant sin and cos",
    }
}
