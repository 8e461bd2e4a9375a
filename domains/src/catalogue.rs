//! The named plants an experiment file can ask for (docs/spec.md §2): a domain and an observability.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::{Aircraft, CartPole, CartPoleVariant, Plant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Domain {
    Cartpole,
    CartpoleUpright,
    Aircraft,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Observability {
    Full,
    Partial,
}

#[derive(Debug, Error, PartialEq)]
#[error("{field}: {given:?} is not available; known: {known}")]
pub struct UnknownName {
    pub field: &'static str,
    pub given: String,
    pub known: String,
}

pub fn build_plant(
    domain: Domain,
    observability: Observability,
) -> Result<Box<dyn Plant>, UnknownName> {
    let full = observability == Observability::Full;
    Ok(match domain {
        Domain::Cartpole => Box::new(CartPole::new(CartPoleVariant::Paper {
            full_observation: full,
        })),
        Domain::CartpoleUpright if full => Box::new(CartPole::new(CartPoleVariant::Upright)),
        Domain::CartpoleUpright => {
            return Err(UnknownName {
                field: "observability",
                given: "partial".into(),
                known: "full (cartpole-upright is defined with full observation only)".into(),
            });
        }
        Domain::Aircraft => Box::new(Aircraft::new(full)),
    })
}
