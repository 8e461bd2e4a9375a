//! The named plants an experiment file can ask for (docs/spec.md §2): a domain and an observability.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::suite::{DiffDrive, MassSpringDamper, Quadrotor, TwoLinkArm};
use crate::{Aircraft, CartPole, CartPoleVariant, Plant};

/// A plant family, named `domain` in an experiment file; [`Domain::all`] lists them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, strum::EnumIter, strum::IntoStaticStr,
)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Domain {
    /// `cartpole`, the paper's cart-pole preset (docs/spec.md §2.1).
    Cartpole,
    /// `cartpole-upright`, the cart-pole balancing near upright, full observation only
    /// (docs/spec.md §2.1).
    CartpoleUpright,
    /// `aircraft`, the longitudinal aircraft (docs/spec.md §2.2).
    Aircraft,
    /// `aircraft-trim`, the aircraft held at trim, full observation only (docs/spec.md §2.2).
    AircraftTrim,
    /// `mass-spring-damper`, unknown stiffness and damping (docs/spec.md §2.4).
    MassSpringDamper,
    /// `quadrotor`, the planar quadrotor with unknown mass and inertia (docs/spec.md §2.5).
    Quadrotor,
    /// `two-link-arm`, unknown payload and joint friction (docs/spec.md §2.6).
    TwoLinkArm,
    /// `diff-drive`, unknown wheel radius and axle length (docs/spec.md §2.7).
    DiffDrive,
}

/// What the plant's observation `g(x)` shows, named `observability` in an experiment file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, strum::IntoStaticStr)]
#[serde(rename_all = "kebab-case")]
#[strum(serialize_all = "kebab-case")]
pub enum Observability {
    /// Every state is observed.
    Full,
    /// Only the leading states are observed (the cart-pole's `[p, ψ]`, the aircraft's `x[0..3]`,
    /// the suite plants' positions or angles).
    Partial,
}

/// A plant that the catalogue does not define, named by the experiment field at fault.
#[derive(Debug, Error, PartialEq)]
#[error("{field}: {given:?} is not available; known: {known}")]
pub struct UnknownName {
    /// The experiment field at fault, e.g. `observability`.
    pub field: &'static str,
    /// The value the experiment gave.
    pub given: String,
    /// The values that field may take here.
    pub known: String,
}

impl Domain {
    /// Every domain, in the order of their declaration.
    pub fn all() -> impl Iterator<Item = Domain> {
        <Self as strum::IntoEnumIterator>::iter()
    }

    /// The name in experiment files, e.g. `cartpole-upright`.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

impl Observability {
    /// Both, full first.
    pub const ALL: [Observability; 2] = [Observability::Full, Observability::Partial];

    /// The name in experiment files: `full` or `partial`.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

/// The plant of `domain` with `observability`, with its default numbers (docs/spec.md §2); an
/// error for the combinations that are not defined (`cartpole-upright`, partial).
pub fn build_plant(
    domain: Domain,
    observability: Observability,
) -> Result<Box<dyn Plant>, UnknownName> {
    let full = observability == Observability::Full;
    Ok(match domain {
        Domain::Cartpole => Box::new(CartPole::plant(CartPoleVariant::Paper {
            full_observation: full,
        })),
        Domain::CartpoleUpright if full => Box::new(CartPole::plant(CartPoleVariant::Upright)),
        Domain::CartpoleUpright => {
            return Err(UnknownName {
                field: "observability",
                given: "partial".into(),
                known: "full (cartpole-upright is defined with full observation only)".into(),
            });
        }
        Domain::Aircraft => Box::new(Aircraft::new(full)),
        Domain::AircraftTrim if full => Box::new(Aircraft::trim()),
        Domain::AircraftTrim => {
            return Err(UnknownName {
                field: "observability",
                given: "partial".into(),
                known: "full (aircraft-trim is defined with full observation only)".into(),
            });
        }
        Domain::MassSpringDamper => Box::new(MassSpringDamper::plant(full)),
        Domain::Quadrotor => Box::new(Quadrotor::plant(full)),
        Domain::TwoLinkArm => Box::new(TwoLinkArm::plant(full)),
        Domain::DiffDrive => Box::new(DiffDrive::plant(full)),
    })
}
