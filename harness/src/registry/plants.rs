//! Plant names (docs/spec.md §2): what an experiment file's `domain` and `observability` build.
//! Every domain of the `domains` crate is here under its name; a crate outside the workspace adds
//! its own plant with one [`Registry::with_plant`](super::Registry::with_plant) line, as it
//! adds a solver.

use std::sync::Arc;

use domains::{
    DerivativeMismatch, Domain, Observability, Plant, UnknownName, build_plant, check_derivatives,
};

/// Builds a plant with its default numbers for an observability, or `None` if the plant does not
/// define that observability.
pub type BuildPlant = dyn Fn(Observability) -> Option<Box<dyn Plant>> + Send + Sync;

/// The plants an experiment file may name, in registration order; by default every domain of
/// the `domains` crate.
#[derive(Clone)]
pub struct Plants {
    entries: Vec<(String, Arc<BuildPlant>)>,
}

impl Default for Plants {
    /// Every domain of the `domains` crate, under its name in experiment files.
    fn default() -> Self {
        let none = Self {
            entries: Vec::new(),
        };
        Domain::all().fold(none, |plants, domain| {
            plants.with(domain.name(), move |observability| {
                build_plant(domain, observability).ok()
            })
        })
    }
}

impl Plants {
    /// Adds `name`, replacing an earlier plant of that name.
    pub fn with(
        mut self,
        name: &str,
        build: impl Fn(Observability) -> Option<Box<dyn Plant>> + Send + Sync + 'static,
    ) -> Self {
        self.entries.retain(|(n, _)| n != name);
        self.entries.push((name.to_owned(), Arc::new(build)));
        self
    }

    /// The plant `domain` with `observability`; an error names the field at fault and what it
    /// may be.
    pub fn build(
        &self,
        domain: &str,
        observability: Observability,
    ) -> Result<Box<dyn Plant>, UnknownName> {
        let Some((_, build)) = self.entries.iter().find(|(n, _)| n == domain) else {
            return Err(UnknownName {
                field: "domain",
                given: domain.to_owned(),
                known: self.names().collect::<Vec<_>>().join(", "),
            });
        };
        build(observability).ok_or_else(|| {
            let defined: Vec<&str> = Observability::ALL
                .into_iter()
                .filter(|o| build(*o).is_some())
                .map(Observability::name)
                .collect();
            UnknownName {
                field: "observability",
                given: observability.name().to_owned(),
                known: format!("{} ({domain} defines no other)", defined.join(", ")),
            }
        })
    }

    /// Every name, in registration order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.entries.iter().map(|(n, _)| n.as_str())
    }

    /// Checks every derivative of every plant, with every observability it defines, against
    /// central differences at random points drawn from `seed` ([`check_derivatives`]); the
    /// names of the plants it checked. A plant joins the check by being registered.
    pub fn check_derivatives(&self, seed: u64) -> Result<Vec<String>, DerivativeMismatch> {
        self.every_plant()
            .map(|(_, plant)| {
                check_derivatives(plant.as_ref(), seed)?;
                Ok(plant.spec().name.clone())
            })
            .collect()
    }

    /// Every plant with every observability it defines, with its domain's name.
    pub fn every_plant(&self) -> impl Iterator<Item = (&str, Box<dyn Plant>)> {
        self.entries.iter().flat_map(|(name, build)| {
            Observability::ALL
                .into_iter()
                .filter_map(move |o| build(o).map(|plant| (name.as_str(), plant)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_every_registered_plant() {
        let plants = Plants::default().with("pendulum", |_| None);
        let err = plants
            .build("pendulm", Observability::Full)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.starts_with("domain: \"pendulm\" is not available; known: cartpole,"),
            "{err}"
        );
        assert!(err.ends_with(", pendulum"), "{err}");
        let err = plants
            .build("cartpole-upright", Observability::Partial)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.starts_with("observability: \"partial\" is not available; known: full"),
            "{err}"
        );
    }

    #[test]
    fn names_are_those_of_experiment_files() {
        use crate::experiment::file_name_of;
        for domain in Domain::all() {
            assert_eq!(domain.name(), file_name_of(&domain));
        }
        for observability in Observability::ALL {
            assert_eq!(observability.name(), file_name_of(&observability));
        }
    }

    #[test]
    fn every_domain_is_there_by_default_under_its_file_name() {
        let plants = Plants::default();
        let names: Vec<&str> = plants.names().collect();
        assert_eq!(&names[..3], ["cartpole", "cartpole-upright", "aircraft"]);
        let plant = plants.build("cartpole", Observability::Partial).unwrap();
        assert_eq!(plant.spec().name, "cartpole-partial");
    }
}
