//! Shared set-up of the benchmarks: the five plants, the paper's costs and realistic beliefs
//! (an EKF run under random inputs), so each layer is timed on the states it meets in a rollout.

use std::sync::Arc;
use std::time::{Duration, Instant};

use domains::{Domain, Observability, Plant, build_plant};
use harness::{
    Cell, Experiment, Registry, RolloutObserver, Seed, SeedStreams, SolverContext, SolverEntry,
    StepRecord, rollout,
};
use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Belief, Cost, Ekf, Estimator, Plan, Planner, RandomPlanner, UncertaintyMeasure};

pub fn plant(domain: Domain, observability: Observability) -> Arc<dyn Plant> {
    Arc::from(build_plant(domain, observability).expect("a catalogued plant"))
}

/// SPEC §3 SysID cost of a plant.
pub fn sysid_cost(plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    let spec = plant.spec();
    let (nx, na) = (spec.dims.nx, spec.dims.na);
    let weight = if spec.name.starts_with("cartpole") {
        1e-4
    } else {
        1e-5
    };
    Cost {
        goal: spec.goal.clone(),
        state_weight: DVector::zeros(nx),
        input_weight: DVector::from_element(na, weight),
        terminal_weight: DVector::zeros(nx),
        measure,
        lambda_theta: 1.0,
        lambda_rest: weight,
    }
}

/// SPEC §3 MIAC cost of a plant (the cart-pole row also serves cartpole-upright).
pub fn miac_cost(plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    let spec = plant.spec();
    let diagonal = |v: &[f64]| DVector::from_column_slice(v);
    let base = Cost {
        measure,
        goal: spec.goal.clone(),
        ..sysid_cost(plant, measure)
    };
    if spec.name.starts_with("cartpole") {
        Cost {
            state_weight: diagonal(&[1e-10, 0.1, 1e-10, 0.1]),
            input_weight: diagonal(&[0.05]),
            terminal_weight: diagonal(&[1e-4, 0.1, 1e-4, 0.1]),
            ..base
        }
    } else {
        Cost {
            state_weight: diagonal(&[10.0, 50.0, 100.0, 10.0]),
            input_weight: diagonal(&[1.0, 10.0]),
            terminal_weight: diagonal(&[10.0, 50.0, 100.0, 10.0]),
            lambda_theta: 10.0,
            lambda_rest: 0.1,
            ..base
        }
    }
}

/// Beliefs of one EKF episode under random inputs, without noise on the observations, so the
/// sequence is fixed and plausible.
pub fn belief_sequence(plant: &Arc<dyn Plant>, steps: usize) -> Vec<Belief> {
    let spec = plant.spec();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut x, theta) = plant.sample_truth(&mut rng);
    let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
    let mut random = RandomPlanner::new(spec.bounds.clone());
    let mut beliefs = vec![ekf.belief().clone()];
    let mut next = x.clone();
    let mut o = DVector::zeros(spec.dims.ny);
    for step in 0..steps {
        let a = random
            .plan(ekf.belief(), step, &mut rng)
            .expect("random plans")
            .action;
        plant.step(
            x.as_slice(),
            theta.as_slice(),
            a.as_slice(),
            next.as_mut_slice(),
        );
        x.copy_from(&next);
        plant.observe(x.as_slice(), o.as_mut_slice());
        if ekf.update(&a, &o).is_err() {
            break;
        }
        beliefs.push(ekf.belief().clone());
    }
    beliefs
}

/// An experiment file of Tables I and II (`harness/experiments/<cell>`), as `miac reproduce`
/// reads it.
pub fn experiment(cell: &str, registry: &Registry) -> Experiment {
    let experiments = concat!(env!("CARGO_MANIFEST_DIR"), "/../harness/experiments");
    let text = std::fs::read_to_string(format!("{experiments}/{cell}")).expect("experiment file");
    Experiment::from_toml(&text, registry).expect("valid experiment")
}

/// One seed's rollout as the harness ran it: the belief each step planned from and the input
/// it applied, so that its plans can be replayed and timed one by one.
pub struct ClosedLoopEpisode {
    pub seed: Seed,
    pub beliefs: Vec<Belief>,
    pub actions: Vec<DVector<f64>>,
}

impl RolloutObserver for ClosedLoopEpisode {
    fn on_start(&mut self, _state: &DVector<f64>, _theta: &DVector<f64>, belief: &Belief) {
        self.beliefs.push(belief.clone());
    }

    fn on_step(&mut self, _record: &StepRecord, belief: &Belief, plan: &Plan) {
        self.actions.push(plan.action.clone());
        self.beliefs.push(belief.clone());
    }
}

/// Seeds whose rollouts the closed-loop benchmarks replay: 116 warm-started plans a cell.
pub const CLOSED_LOOP_SEEDS: u32 = 4;

impl ClosedLoopEpisode {
    /// The episodes of seeds `0..CLOSED_LOOP_SEEDS` of a cell.
    pub fn record_seeds(cell: &Cell, solver: &SolverEntry) -> Vec<Self> {
        (0..CLOSED_LOOP_SEEDS)
            .map(|seed| Self::record(cell, solver, Seed(seed)))
            .collect()
    }

    pub fn record(cell: &Cell, solver: &SolverEntry, seed: Seed) -> Self {
        let mut episode = Self {
            seed,
            beliefs: Vec::new(),
            actions: Vec::new(),
        };
        rollout(cell, solver, seed, &mut episode).expect("the solver applies to the cell");
        // The belief after the last step, or after a failed one, was never planned from.
        episode.beliefs.truncate(episode.actions.len());
        episode
    }
}

/// Replays closed-loop episodes in turn, each with a fresh planner whose first, cold plan is made
/// untimed by `start_episode`, and times the warm-started plans that follow: exactly the plans
/// the rollouts made, which `plan_checked` checks input by input.
pub struct WarmPlanReplay<'a> {
    cell: &'a Cell,
    solver: &'a SolverEntry,
    episodes: &'a [ClosedLoopEpisode],
    episode: usize,
    step: usize,
    planner: Box<dyn Planner>,
    streams: SeedStreams,
    pub plans: usize,
    pub iterations: usize,
}

impl<'a> WarmPlanReplay<'a> {
    pub fn new(cell: &'a Cell, solver: &'a SolverEntry, episodes: &'a [ClosedLoopEpisode]) -> Self {
        assert!(
            episodes.iter().all(|e| e.actions.len() > 1),
            "an episode without a warm-started plan"
        );
        let mut replay = Self {
            cell,
            solver,
            episodes,
            episode: 0,
            step: 0,
            planner: fresh_planner(cell, solver),
            streams: SeedStreams::new(&cell.streams, episodes[0].seed),
            plans: 0,
            iterations: 0,
        };
        replay.plan_checked();
        replay
    }

    /// Warm-started plans in one pass over the episodes.
    pub fn warm_plans_per_pass(&self) -> u64 {
        self.episodes
            .iter()
            .map(|e| e.actions.len() as u64 - 1)
            .sum()
    }

    /// The total time of the next `count` warm-started plans. Not inlined, nor is
    /// `start_episode`, so that a profiler can count this one without that one
    /// (`valgrind --tool=callgrind --toggle-collect='*time_warm_plans*'
    /// --toggle-collect='*start_episode*'`).
    #[inline(never)]
    pub fn time_warm_plans(&mut self, count: u64) -> Duration {
        let mut total = Duration::ZERO;
        for _ in 0..count {
            if self.step == self.episodes[self.episode].actions.len() {
                self.start_episode((self.episode + 1) % self.episodes.len());
            }
            let started = Instant::now();
            let iterations = self.plan_checked();
            total += started.elapsed();
            self.plans += 1;
            self.iterations += iterations;
        }
        total
    }

    /// A fresh planner on `episode`, and its cold first plan.
    #[inline(never)]
    fn start_episode(&mut self, episode: usize) {
        self.episode = episode;
        self.step = 0;
        self.planner = fresh_planner(self.cell, self.solver);
        self.streams = SeedStreams::new(&self.cell.streams, self.episodes[episode].seed);
        self.plan_checked();
    }

    /// Plans the current step from its belief, checks the rollout applied the same input, and
    /// returns the plan's iterations.
    fn plan_checked(&mut self) -> usize {
        let episode = &self.episodes[self.episode];
        let plan = self
            .planner
            .plan(
                &episode.beliefs[self.step],
                self.step,
                &mut self.streams.planner,
            )
            .expect("the rollout's plan succeeded");
        assert_eq!(
            plan.action, episode.actions[self.step],
            "the replay left the rollout at seed {:?}, step {}",
            episode.seed, self.step
        );
        self.step += 1;
        plan.report.iterations
    }
}

fn fresh_planner(cell: &Cell, solver: &SolverEntry) -> Box<dyn Planner> {
    let spec = cell.plant.spec();
    let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
    let context = SolverContext {
        plant: &cell.plant,
        cost: &cell.cost,
        settings: &cell.settings,
        prior: &prior,
    };
    solver
        .build(&context)
        .expect("the solver applies to the cell")
        .planner
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cartpole_episodes(registry: &Registry) -> (Experiment, Vec<ClosedLoopEpisode>) {
        let experiment = experiment("table1/cartpole-full.toml", registry);
        let solver = registry.get("bilqr").expect("BiLQR is registered");
        let episodes = (0..2)
            .map(|seed| ClosedLoopEpisode::record(&experiment.cell, solver, Seed(seed)))
            .collect();
        (experiment, episodes)
    }

    #[test]
    fn replay_makes_the_rollouts_warm_plans_across_episodes() {
        let registry = Registry::builtin();
        let (experiment, episodes) = cartpole_episodes(&registry);
        let solver = registry.get("bilqr").expect("BiLQR is registered");
        let mut replay = WarmPlanReplay::new(&experiment.cell, solver, &episodes);
        let per_pass = replay.warm_plans_per_pass();
        assert_eq!(per_pass, 2 * 29);
        // Into the second pass: every episode restarts cold, untimed, and each input is checked.
        replay.time_warm_plans(per_pass + 3);
        assert_eq!(replay.plans as u64, per_pass + 3);
        assert!(replay.iterations >= replay.plans);
    }

    #[test]
    #[should_panic(expected = "the replay left the rollout")]
    fn replay_notices_a_plan_the_rollout_did_not_make() {
        let registry = Registry::builtin();
        let (experiment, mut episodes) = cartpole_episodes(&registry);
        episodes[1].actions[4][0] += 1e-12;
        let solver = registry.get("bilqr").expect("BiLQR is registered");
        let mut replay = WarmPlanReplay::new(&experiment.cell, solver, &episodes);
        replay.time_warm_plans(replay.warm_plans_per_pass());
    }
}
