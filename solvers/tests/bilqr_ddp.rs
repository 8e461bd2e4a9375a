//! BiLQR's models of the belief dynamics under the trace and logdet measures: closed-loop
//! cart-pole SysID plans stay short with the default (adaptive) model, where the Gauss–Newton
//! model, which has no curvature for them, takes several times as many iterations; the adaptive
//! model keeps Gauss–Newton's plans where Gauss–Newton's steps are whole; and `auto` picks
//! Gauss–Newton for the quadratic measure, so its plans are those of `gauss-newton` to the bit.

mod common;

use std::sync::Arc;

use common::rollout;
use domains::{Domain, Observability, Plant, build_plant};
use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{
    Belief, Bilqr, BilqrModel, BilqrSettings, Cost, Ekf, Planner, Termination, UncertaintyMeasure,
};

/// docs/spec.md §3, "SysID · cart-pole" or "SysID · aircraft", under `measure`.
fn sysid_cost(domain: Domain, plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    Cost {
        measure,
        ..Cost::sysid(domain, plant.spec().goal.clone())
    }
}

/// Iterations a plan, plans at the cap and the inputs applied over `SEEDS` closed-loop SysID
/// episodes.
fn warm_plans(
    domain: Domain,
    observability: Observability,
    measure: UncertaintyMeasure,
    model: BilqrModel,
) -> (f64, usize, Vec<DVector<f64>>) {
    const SEEDS: u64 = 2;
    const STEPS: usize = 30;
    let plant: Arc<dyn Plant> = Arc::from(build_plant(domain, observability).unwrap());
    let spec = plant.spec().clone();
    let cost = sysid_cost(domain, plant.as_ref(), measure);
    let settings = BilqrSettings {
        model,
        ..BilqrSettings::default()
    };
    let (mut iterations, mut capped, mut actions) = (0, 0, vec![]);
    for seed in 0..SEEDS {
        let mut bilqr = CountingCaps {
            bilqr: Bilqr::new(plant.clone(), cost.clone(), settings.clone()),
            capped: 0,
        };
        let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
        let outcome = rollout(plant.as_ref(), &mut bilqr, &mut ekf, &cost, seed, STEPS);
        assert!(
            outcome.failure.is_none(),
            "seed {seed}: {:?}",
            outcome.failure
        );
        iterations += outcome.planner_iterations;
        capped += bilqr.capped;
        actions.extend(outcome.actions);
    }
    let mean = iterations as f64 / (SEEDS as usize * STEPS) as f64;
    (mean, capped, actions)
}

/// BiLQR, counting its plans that stopped at the iteration cap.
struct CountingCaps {
    bilqr: Bilqr,
    capped: usize,
}

impl Planner for CountingCaps {
    fn plan(
        &mut self,
        belief: &Belief,
        step: usize,
        rng: &mut dyn rand::RngCore,
    ) -> Result<solvers::Plan, solvers::PlanError> {
        let plan = self.bilqr.plan(belief, step, rng)?;
        self.capped += usize::from(plan.report.termination == Termination::MaxIterations);
        Ok(plan)
    }
}

/// Measured on these two seeds, iterations a plan with the default (adaptive) model, then DDP's
/// and Gauss–Newton's: full observation trace 8.82 (8.22, 24.7), logdet 8.25 (7.98, 43.6);
/// partial trace 11.7 (9.13, 20.2), logdet 13.0 (10.3, 17.4). No plan stopped at the cap but 3,
/// 17, 3 and 0 of Gauss–Newton's. Without `F`'s second derivatives every bound below fails.
#[test]
fn cartpole_sysid_plans_stay_short_under_trace_and_logdet() {
    for (observability, measure, most) in [
        (Observability::Full, UncertaintyMeasure::Trace, 12.0),
        (Observability::Full, UncertaintyMeasure::Logdet, 12.0),
        (Observability::Partial, UncertaintyMeasure::Trace, 15.0),
        (Observability::Partial, UncertaintyMeasure::Logdet, 15.5),
    ] {
        let (mean, capped, _) =
            warm_plans(Domain::Cartpole, observability, measure, BilqrModel::Auto);
        assert!(
            mean <= most && capped <= 1,
            "{observability:?} {measure:?}: {mean} iterations a plan, {capped} at the cap"
        );
    }
}

/// On the fully observed aircraft Gauss–Newton's steps are accepted whole, so the adaptive model
/// never takes `F`'s second derivatives there and plans as Gauss–Newton does; DDP plans otherwise.
#[test]
fn adaptive_model_keeps_gauss_newton_where_its_steps_are_whole() {
    let plans = |model| {
        let measure = UncertaintyMeasure::Trace;
        warm_plans(Domain::Aircraft, Observability::Full, measure, model).2
    };
    let gauss_newton = plans(BilqrModel::GaussNewton);
    assert_eq!(plans(BilqrModel::Adaptive), gauss_newton);
    assert_ne!(plans(BilqrModel::Ddp), gauss_newton);
}

/// `auto` is Gauss–Newton under the quadratic measure and adaptive under the others.
#[test]
fn auto_is_gauss_newton_for_the_quadratic_measure_and_adaptive_otherwise() {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::Cartpole, Observability::Full).unwrap());
    let spec = plant.spec().clone();
    let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
    for (measure, same_as) in [
        (UncertaintyMeasure::Quadratic, BilqrModel::GaussNewton),
        (UncertaintyMeasure::Trace, BilqrModel::Adaptive),
        (UncertaintyMeasure::Logdet, BilqrModel::Adaptive),
    ] {
        let plans = |model| {
            let settings = BilqrSettings {
                model,
                ..BilqrSettings::default()
            };
            let cost = sysid_cost(Domain::Cartpole, plant.as_ref(), measure);
            let mut bilqr = Bilqr::new(plant.clone(), cost, settings);
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            (0..3)
                .map(|step| bilqr.plan(&prior, step, &mut rng).unwrap().action)
                .collect::<Vec<_>>()
        };
        assert_eq!(plans(BilqrModel::Auto), plans(same_as), "{measure:?}");
    }
}
