//! Shared set-up of the benchmarks: the five plants, the paper's costs, plausible beliefs (an
//! EKF run under random inputs) for timing one layer on its own, and the replay of the harness's
//! own rollouts, which times BiLQR's plans on exactly the beliefs and warm starts they met there.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use domains::{Domain, Observability, Plant, build_plant};
use harness::load_experiment;
use harness::{
    Cell, Experiment, Registry, RolloutObserver, Seed, SeedStreams, SolverEntry, StepRecord,
    rollout,
};
use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{
    Belief, Cost, Ekf, Estimator, Plan, Planner, RandomPlanner, UncertaintyMeasure, VechLayout,
};

pub fn plant(domain: Domain, observability: Observability) -> Arc<dyn Plant> {
    Arc::from(build_plant(domain, observability).expect("a catalogued plant"))
}

/// docs/spec.md §3 SysID cost of a plant of `domain`, under `measure`.
pub fn sysid_cost(domain: Domain, plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    Cost {
        measure,
        ..Cost::sysid(domain, plant.spec().goal.clone())
    }
}

/// docs/spec.md §3 MIAC cost of a plant of `domain`, under `measure`.
pub fn miac_cost(domain: Domain, plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    Cost {
        measure,
        ..Cost::miac(domain, plant.spec().goal.clone())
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

/// An experiment file under `harness/experiments/`, as `miac reproduce` reads it.
pub fn load_cell(file: &str, registry: &Registry) -> Experiment {
    let experiments = Path::new(env!("CARGO_MANIFEST_DIR")).join("../harness/experiments");
    load_experiment(&experiments.join(file), registry, None).expect("a valid experiment file")
}

/// `n=… nb=…`: a joint size and its belief size `n + n(n+1)/2`, for benchmark names.
pub fn sizes(n: usize) -> String {
    format!("n={n} nb={}", n + VechLayout::new(n).len())
}

/// The seeds whose rollouts the closed-loop benchmarks replay: 4 × 29 warm plans a cell.
pub const CLOSED_LOOP_SEEDS: Range<u32> = 0..4;

/// One seed's rollout as the harness ran it: the belief each step planned from, the input it
/// applied and the iterations its plan took, so that its plans can be replayed one by one.
pub struct ClosedLoopEpisode {
    pub seed: Seed,
    pub beliefs: Vec<Belief>,
    pub actions: Vec<DVector<f64>>,
    pub iterations: Vec<usize>,
}

impl RolloutObserver for ClosedLoopEpisode {
    fn on_start(&mut self, _state: &DVector<f64>, _theta: &DVector<f64>, belief: &Belief) {
        self.beliefs.push(belief.clone());
    }

    fn on_step(&mut self, _record: &StepRecord, belief: &Belief, plan: &Plan) {
        self.actions.push(plan.action.clone());
        self.iterations.push(plan.report.iterations);
        self.beliefs.push(belief.clone());
    }
}

impl ClosedLoopEpisode {
    /// The rollout of `solver` on `seed` of `cell`, which must apply and run to the end.
    pub fn record(cell: &Cell, solver: &SolverEntry, seed: Seed) -> Self {
        let mut episode = Self {
            seed,
            beliefs: Vec::new(),
            actions: Vec::new(),
            iterations: Vec::new(),
        };
        let rollout =
            rollout(cell, solver, seed, &mut episode).expect("the solver applies to the cell");
        assert!(
            rollout.failure.is_none(),
            "seed {seed:?} failed: {:?}",
            rollout.failure
        );
        // The belief after the last step was never planned from.
        episode.beliefs.truncate(episode.actions.len());
        episode
    }

    pub fn record_seeds(cell: &Cell, solver: &SolverEntry, seeds: Range<u32>) -> Vec<Self> {
        seeds
            .map(|seed| Self::record(cell, solver, Seed(seed)))
            .collect()
    }

    /// Plans after the first, cold one.
    pub fn warm_plans(&self) -> usize {
        self.actions.len() - 1
    }

    pub fn warm_iterations(&self) -> usize {
        self.iterations[1..].iter().sum()
    }
}

/// Replays closed-loop episodes in turn, each with a fresh planner whose first, cold plan is not
/// timed, and times the warm-started plans that follow: exactly the plans the rollouts made,
/// which `plan_checked` checks input by input and iteration by iteration.
pub struct WarmPlanReplay<'a> {
    cell: &'a Cell,
    solver: &'a SolverEntry,
    episodes: &'a [ClosedLoopEpisode],
    episode: usize,
    step: usize,
    planner: Box<dyn Planner>,
    streams: SeedStreams,
    /// Warm plans timed so far, criterion's warm-up included.
    pub plans: usize,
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
        };
        // Made here rather than by `start_episode`, whose callgrind toggle (see
        // `time_warm_plans`) would turn the count on outside `time_warm_plans`.
        replay.plan_checked();
        replay
    }

    /// Warm-started plans in one pass over the episodes.
    pub fn warm_plans_per_pass(&self) -> u64 {
        self.episodes.iter().map(|e| e.warm_plans() as u64).sum()
    }

    /// The iterations of those plans, as the rollouts recorded them.
    pub fn warm_iterations_per_pass(&self) -> usize {
        self.episodes.iter().map(|e| e.warm_iterations()).sum()
    }

    /// The total time of the next `count` warm-started plans, wrapping to the first episode after
    /// the last. Not inlined, nor is `start_episode`, so that callgrind can count the one without
    /// the other (`--toggle-collect='*time_warm_plans*' --toggle-collect='*start_episode*'`: each
    /// flips the count on entry and exit).
    #[inline(never)]
    pub fn time_warm_plans(&mut self, count: u64) -> Duration {
        let mut total = Duration::ZERO;
        for _ in 0..count {
            if self.step == self.episodes[self.episode].actions.len() {
                self.start_episode((self.episode + 1) % self.episodes.len());
            }
            total += self.plan_checked();
            self.plans += 1;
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

    /// Plans the current step from its belief, checks that the rollout applied the same input
    /// after as many iterations, and returns the time of the plan alone, as the rollout timed it.
    fn plan_checked(&mut self) -> Duration {
        let episode = &self.episodes[self.episode];
        let started = Instant::now();
        let plan = self.planner.plan(
            &episode.beliefs[self.step],
            self.step,
            &mut self.streams.planner,
        );
        let elapsed = started.elapsed();
        let plan = plan.expect("the rollout's plan succeeded");
        let here = format!("seed {:?}, step {}", episode.seed, self.step);
        assert_eq!(
            plan.action, episode.actions[self.step],
            "the replay left the rollout at {here}"
        );
        assert_eq!(
            plan.report.iterations, episode.iterations[self.step],
            "the replay took other iterations than the rollout at {here}"
        );
        self.step += 1;
        elapsed
    }
}

fn fresh_planner(cell: &Cell, solver: &SolverEntry) -> Box<dyn Planner> {
    cell.build_solver(solver)
        .expect("the solver applies to the cell")
        .planner
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cartpole_episodes(registry: &Registry) -> (Experiment, Vec<ClosedLoopEpisode>) {
        let experiment = load_cell("table1/cartpole-full.toml", registry);
        let solver = registry.get("bilqr").expect("BiLQR is registered");
        let episodes = ClosedLoopEpisode::record_seeds(&experiment.cell, solver, 0..2);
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
        // Into the second pass: every episode restarts cold, untimed, and each plan is checked.
        replay.time_warm_plans(per_pass + 3);
        assert_eq!(replay.plans as u64, per_pass + 3);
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

/// Draws a figure with `draw` into `$CARGO_TARGET_DIR/criterion/<group>/<file>`, beside the
/// group's criterion reports, and says where (or why not) on the console.
pub fn write_figure(
    group: &str,
    file: &str,
    draw: impl FnOnce(&Path) -> Result<(), Box<dyn std::error::Error>>,
) {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"),
        PathBuf::from,
    );
    let path = target.join("criterion").join(group).join(file);
    let drawn = path
        .parent()
        .map_or(Ok(()), std::fs::create_dir_all)
        .map_err(Into::into)
        .and_then(|()| draw(&path));
    match drawn {
        Ok(()) => println!("drew {}", path.display()),
        Err(error) => eprintln!("error: cannot draw {}: {error}", path.display()),
    }
}
