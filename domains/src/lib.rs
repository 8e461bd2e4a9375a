//! Plants of miac-bench (docs/spec.md §2): deterministic dynamics `f(x, a, θ)` and observations `g(x)`
//! with their exact first and second derivatives, priors over the joint state `s = [x, θ]`, noise
//! covariances, input bounds, goals and success tests. Nothing here knows a solver.

#![warn(missing_docs)]

mod aircraft;
mod bilinear;
mod cartpole;
mod catalogue;
mod derivative_check;
mod linear;
pub mod perturb;
mod plant;
mod smooth;
mod suite;

pub use aircraft::Aircraft;
pub use bilinear::BilinearPlant;
pub use cartpole::{CartPole, CartPoleVariant};
pub use catalogue::{Domain, Observability, UnknownName, build_plant};
pub use derivative_check::{DerivativeMismatch, check_derivatives};
pub use linear::LinearPlant;
pub use plant::{
    Bounds, Description, Dims, Gaussian, Plant, PlantSpec, Quantity, Sketch,
    ThirdDerivativesUnavailable, sample_gaussian,
};
pub use smooth::{DualNumber, SmoothDynamics, SmoothPlant};
pub use suite::{DiffDrive, MassSpringDamper, Quadrotor, TwoLinkArm};
