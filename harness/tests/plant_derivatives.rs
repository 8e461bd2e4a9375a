//! Every registered plant's derivatives (Jacobians, Hessians of each component of `f` and `g`,
//! and the contracted third derivatives where the plant has them) agree with central finite
//! differences at seeded random points. A plant joins by being registered:
//! examples/custom-plant runs the same check over its registry, pendulum included.

use harness::Registry;

#[test]
fn every_registered_plant_has_exact_derivatives() {
    let checked = Registry::builtin()
        .plants()
        .check_derivatives(20)
        .unwrap_or_else(|e| panic!("{e}"));
    for name in [
        "cartpole-full",
        "cartpole-partial",
        "cartpole-upright",
        "aircraft-full",
        "aircraft-partial",
        "mass-spring-damper-full",
        "mass-spring-damper-partial",
        "quadrotor-full",
        "quadrotor-partial",
        "two-link-arm-full",
        "two-link-arm-partial",
        "diff-drive-full",
        "diff-drive-partial",
    ] {
        assert!(
            checked.iter().any(|c| c == name),
            "{name} unchecked: {checked:?}"
        );
    }
}
