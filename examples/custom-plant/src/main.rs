//! A plant of your own, run by the whole `miac` command line beside the built-in ones: the
//! pendulum of `pendulum.rs`, registered as `domain = "pendulum"`. From this folder:
//!
//! ```sh
//! cargo run --release -- run pendulum-sysid.toml
//! cargo run --release -- run pendulum-miac.toml --record recordings --record-seeds 0
//! ```

mod pendulum;

use harness::Registry;

/// The built-in solvers and plants, and the pendulum.
fn registry() -> Registry {
    Registry::builtin().with_plant("pendulum", pendulum::build)
}

fn main() -> std::process::ExitCode {
    harness::cli::main(registry())
}

#[cfg(test)]
mod tests {
    /// The derivative test every registered plant passes: Jacobians, Hessians and third
    /// derivatives against central differences, here with the pendulum among them.
    #[test]
    fn every_registered_plant_has_exact_derivatives() {
        let checked = super::registry()
            .plants()
            .check_derivatives(20)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(checked.contains(&"pendulum-full".to_owned()), "{checked:?}");
    }
}
