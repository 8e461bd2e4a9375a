//! One-unit-in-the-last-place perturbations at named points of the computation, for the golden
//! fixtures' rounding spreads (docs/design.md, "Golden fixtures"). With the cargo feature
//! `perturb` a process-wide setting chooses the points; without it [`ulp`] is the identity.
//!
//! This crate owns the mechanism and its own point, the plant's step. The other points are
//! quantities that estimators compute from a plant's model; the crates that compute them mark
//! them with [`ulp_all`] and say what they are and what a fixture calls them
//! (`solvers::perturbation_name`).

/// A place where a value may be moved by one ulp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Point {
    /// Every state a plant's `step` returns.
    PlantStep = 1,
    /// A covariance predicted one step through the plant's model.
    PredictedCovariance = 2,
    /// An information matrix accumulated from the plant's regressors.
    RegressionInformation = 4,
    /// The values of a plant's transcendental functions (the cart-pole's `sin ψ` and `cos ψ`),
    /// which another platform's maths library may round differently.
    Transcendental = 8,
}

/// Every point, in the order of their bits.
pub const POINTS: [Point; 4] = [
    Point::PlantStep,
    Point::PredictedCovariance,
    Point::RegressionInformation,
    Point::Transcendental,
];

#[cfg(feature = "perturb")]
mod active {
    use super::Point;
    use std::sync::atomic::{AtomicI32, Ordering};

    /// Bits of the active points times the sign of the perturbation; 0 is off.
    static SETTING: AtomicI32 = AtomicI32::new(0);

    /// Moves every non-zero value one ulp up (`up`) or down at `points` from now on; `&[]` turns
    /// it off.
    pub fn set(points: &[Point], up: bool) {
        let bits: i32 = points.iter().map(|&p| p as i32).sum();
        SETTING.store(if up { bits } else { -bits }, Ordering::Relaxed);
    }

    /// `x` moved by one ulp when `point` is active.
    #[inline]
    pub fn ulp(point: Point, x: f64) -> f64 {
        let setting = SETTING.load(Ordering::Relaxed);
        if setting.abs() & point as i32 == 0 || x == 0.0 {
            x
        } else if setting > 0 {
            x.next_up()
        } else {
            x.next_down()
        }
    }
}

#[cfg(feature = "perturb")]
pub use active::{set, ulp};

/// The identity: the crate is built without the feature `perturb`.
#[cfg(not(feature = "perturb"))]
#[inline(always)]
pub fn ulp(_point: Point, x: f64) -> f64 {
    x
}

/// [`ulp`] on every element of `xs`.
#[inline(always)]
pub fn ulp_all(point: Point, xs: &mut [f64]) {
    if cfg!(feature = "perturb") {
        xs.iter_mut().for_each(|x| *x = ulp(point, *x));
    }
}

/// [`ulp`] on the value of a dual number, its derivatives kept; `d + (ulp(re) − re)` is exactly
/// `ulp(re)` in its value part.
#[inline(always)]
pub fn ulp_value<D: num_dual::DualNum<Primitive = f64> + Copy>(point: Point, d: D) -> D {
    if cfg!(feature = "perturb") {
        let re = d.re();
        d + (ulp(point, re) - re)
    } else {
        d
    }
}
