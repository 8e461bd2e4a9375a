//! The EKF against the exact Kalman filter on a linear-Gaussian plant and against the exact
//! posterior where the simple covariance update loses definiteness, and its covariance staying
//! symmetric positive definite without repair on every rollout that does not diverge.

mod common;

use std::sync::Arc;

use common::{
    catalogue_plants, mean_and_standard_error, random_matrix, rollout, rollout_observed, spd,
};
use domains::{
    Bounds, Dims, Domain, Gaussian, LinearPlant, Observability, Plant, PlantSpec, build_plant,
};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use solvers::{
    Belief, BeliefDynamics, BeliefStep, Cost, Ekf, Estimator, EstimatorError, RandomPlanner,
    SquareRootEkf,
};

/// x' = F_x x + F_θ θ + F_a a with 3 states, 2 parameters, 2 inputs, 2 observations.
fn linear_plant(rng: &mut ChaCha8Rng) -> LinearPlant {
    let dims = Dims {
        nx: 3,
        ntheta: 2,
        na: 2,
        ny: 2,
    };
    let spec = PlantSpec {
        name: "linear".into(),
        dims,
        prior: Gaussian {
            mean: DVector::from_fn(5, |i, _| i as f64 * 0.3),
            cov: spd(rng, 5),
        },
        process_noise: spd(rng, 3),
        parameter_noise: DMatrix::identity(2, 2) * 1e-3,
        observation_noise: spd(rng, 2),
        bounds: Bounds::symmetric(1.0, 2),
        episode_length: 30,
        time_step: 1.0,
        goal: DVector::zeros(3),
    };
    LinearPlant::new(
        spec,
        random_matrix(rng, 3, 3, 0.4) + DMatrix::identity(3, 3) * 0.8,
        random_matrix(rng, 3, 2, 0.3),
        random_matrix(rng, 3, 2, 0.5),
        random_matrix(rng, 2, 3, 1.0),
    )
}

/// The textbook Kalman filter on the joint linear system, written independently of the EKF.
struct KalmanFilter {
    f: DMatrix<f64>,
    g: DMatrix<f64>,
    h: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    mean: DVector<f64>,
    cov: DMatrix<f64>,
}

impl KalmanFilter {
    fn new(
        plant: &LinearPlant,
        fx: &DMatrix<f64>,
        ftheta: &DMatrix<f64>,
        fa: &DMatrix<f64>,
        c: &DMatrix<f64>,
    ) -> Self {
        let spec = plant.spec();
        let (nx, nt) = (spec.dims.nx, spec.dims.ntheta);
        let mut f = DMatrix::identity(nx + nt, nx + nt);
        f.view_mut((0, 0), (nx, nx)).copy_from(fx);
        f.view_mut((0, nx), (nx, nt)).copy_from(ftheta);
        let mut g = DMatrix::zeros(nx + nt, fa.ncols());
        g.view_mut((0, 0), (nx, fa.ncols())).copy_from(fa);
        let mut h = DMatrix::zeros(c.nrows(), nx + nt);
        h.view_mut((0, 0), (c.nrows(), nx)).copy_from(c);
        Self {
            f,
            g,
            h,
            q: spec.joint_process_noise(),
            r: spec.observation_noise.clone(),
            mean: spec.prior.mean.clone(),
            cov: spec.prior.cov.clone(),
        }
    }

    fn update(&mut self, a: &DVector<f64>, o: &DVector<f64>) {
        let mean = &self.f * &self.mean + &self.g * a;
        let cov = &self.f * &self.cov * self.f.transpose() + &self.q;
        let s = &self.h * &cov * self.h.transpose() + &self.r;
        let k = &cov * self.h.transpose() * s.try_inverse().unwrap();
        self.mean = &mean + &k * (o - &self.h * &mean);
        self.cov = (DMatrix::identity(mean.len(), mean.len()) - &k * &self.h) * cov;
    }
}

fn max_relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// Fifty random steps of `estimator` against the textbook Kalman filter on the linear plant.
fn assert_matches_kalman_filter(
    new_estimator: impl Fn(Arc<dyn Plant>, Belief) -> Box<dyn Estimator>,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let plant = linear_plant(&mut rng);
    let d = plant.spec().dims;
    let (mut fx, mut ft, mut fa, mut c) = (
        DMatrix::zeros(d.nx, d.nx),
        DMatrix::zeros(d.nx, d.ntheta),
        DMatrix::zeros(d.nx, d.na),
        DMatrix::zeros(d.ny, d.nx),
    );
    plant.dynamics_jacobians(&[0.0; 3], &[0.0; 2], &[0.0; 2], &mut fx, &mut ft, &mut fa);
    plant.observation_jacobian(&[0.0; 3], &mut c);
    let mut kf = KalmanFilter::new(&plant, &fx, &ft, &fa, &c);
    let prior = Belief::from_prior(&plant.spec().prior, d.nx);
    let mut ekf = new_estimator(Arc::new(plant), prior);
    for step in 0..50 {
        let a = DVector::from_fn(2, |_, _| rng.random_range(-1.0..1.0));
        let o = DVector::from_fn(2, |_, _| rng.sample::<f64, _>(StandardNormal));
        kf.update(&a, &o);
        ekf.update(&a, &o).unwrap();
        let b = ekf.belief();
        let mean_diff = max_relative_difference(b.mean.as_slice(), kf.mean.as_slice());
        let cov_diff = max_relative_difference(b.cov.as_slice(), kf.cov.as_slice());
        assert!(
            mean_diff < 1e-12,
            "step {step}: mean differs by {mean_diff:e}"
        );
        assert!(
            cov_diff < 1e-12,
            "step {step}: covariance differs by {cov_diff:e}"
        );
        assert!(b.cov.clone().cholesky().is_some(), "step {step}: Σ not SPD");
    }
}

#[test]
fn ekf_matches_kalman_filter_on_linear_plant() {
    assert_matches_kalman_filter(|plant, prior| Box::new(Ekf::new(plant, prior)));
}

#[test]
fn square_root_ekf_matches_kalman_filter_on_linear_plant() {
    assert_matches_kalman_filter(|plant, prior| Box::new(SquareRootEkf::new(plant, prior)));
}

/// docs/spec.md §1: a true state past this has diverged; below it no covariance may need repair.
const DIVERGENCE_THRESHOLD: f64 = 1e6;

/// The EKF symmetrises and repairs (`repair_positive_definite`), so "Σ stays symmetric positive
/// definite" alone cannot fail. Here, on random-input rollouts of every plant (150 seeds each),
/// no update may have needed a repair until the true state passes the divergence threshold, and
/// every Σ must be exactly symmetric with a Cholesky factor.
#[test]
fn ekf_needs_no_covariance_repair_while_the_state_stays_below_divergence() {
    let mut checked = 0;
    for (domain, plant) in catalogue_plants() {
        let spec = plant.spec();
        let name = spec.name.clone();
        let cost = Cost::miac(domain, spec.goal.clone());
        let mut diverged = 0;
        for seed in 0..150 {
            let mut planner = RandomPlanner::new(spec.bounds.clone());
            let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
            let mut largest = 0.0_f64;
            let mut on_update = |t: usize, x: &DVector<f64>, ekf: &dyn Estimator| {
                largest = largest.max(x.amax());
                if largest > DIVERGENCE_THRESHOLD {
                    return;
                }
                let cov = &ekf.belief().cov;
                assert_eq!(
                    ekf.covariance_repairs(),
                    0,
                    "{name} seed {seed} step {t}: Σ needed repair with |x| ≤ {largest:.2e}"
                );
                assert_eq!(
                    cov,
                    &cov.transpose(),
                    "{name} seed {seed} step {t}: Σ not symmetric"
                );
                assert!(
                    cov.clone().cholesky().is_some(),
                    "{name} seed {seed} step {t}: Σ not positive definite"
                );
                checked += 1;
            };
            let outcome = rollout_observed(
                plant.as_ref(),
                &mut planner,
                &mut ekf,
                &cost,
                seed,
                spec.episode_length,
                &mut on_update,
            );
            if outcome.max_abs_state > DIVERGENCE_THRESHOLD {
                diverged += 1;
            } else {
                assert!(
                    outcome.failure.is_none(),
                    "{name} seed {seed}: {:?} below the divergence threshold",
                    outcome.failure
                );
            }
        }
        println!("{name}: {diverged} of 150 seeds diverged");
    }
    println!("{checked} updates checked");
    assert!(checked > 5 * 150 * 25, "only {checked} updates checked");
}

/// Two states observed through the first, `x' = x`, no process noise, one parameter that
/// nothing depends on: prior variances 1e12 with correlation 0.6 against observation noise 1e-8.
fn huge_prior_plant() -> LinearPlant {
    let (big, v) = (1e12, 1e-8);
    #[rustfmt::skip]
    let prior_cov = DMatrix::from_row_slice(3, 3, &[
        big,       0.6 * big, 0.0,
        0.6 * big, big,       0.0,
        0.0,       0.0,       1.0,
    ]);
    let spec = PlantSpec {
        name: "huge-prior".into(),
        dims: Dims {
            nx: 2,
            ntheta: 1,
            na: 1,
            ny: 1,
        },
        prior: Gaussian {
            mean: DVector::from_vec(vec![1.0, 2.0, 0.5]),
            cov: prior_cov,
        },
        process_noise: DMatrix::zeros(2, 2),
        parameter_noise: DMatrix::zeros(1, 1),
        observation_noise: DMatrix::from_element(1, 1, v),
        bounds: Bounds::symmetric(1.0, 1),
        episode_length: 1,
        time_step: 1.0,
        goal: DVector::zeros(2),
    };
    LinearPlant::new(
        spec,
        DMatrix::identity(2, 2),
        DMatrix::zeros(2, 1),
        DMatrix::zeros(2, 1),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
    )
}

/// Entry by entry, relative to each exact entry: Σ spans 1e-8 to 1e12 here.
fn assert_entrywise_close(what: &str, got: &[f64], exact: &[f64]) {
    for (k, (g, e)) in got.iter().zip(exact).enumerate() {
        assert!(
            (g - e).abs() <= 1e-12 * e.abs(),
            "{what} entry {k}: {g:e}, exact {e:e}"
        );
    }
}

/// With `S = σ₁² + v` rounding to `σ₁²`, the gain on the observed state is exactly 1, and the
/// simple update `(I − K C) Σp` leaves its posterior variance exactly 0, which no repair can
/// mend. Joseph's form keeps `K V Kᵀ` and gives the exact posterior: `σ₁² v / S`, `σ₁₂ v / S`
/// and `σ₂² − σ₁₂² / S`, to rounding, with no repair; so does BiLQR's belief step, which shares it.
#[test]
fn joseph_update_is_exact_where_the_simple_form_loses_definiteness() {
    let plant = huge_prior_plant();
    let prior = plant.spec().prior.clone();
    let (s11, s12, s22) = (prior.cov[(0, 0)], prior.cov[(0, 1)], prior.cov[(1, 1)]);
    let v = plant.spec().observation_noise[(0, 0)];
    let s = s11 + v;
    #[rustfmt::skip]
    let exact_cov = DMatrix::from_row_slice(3, 3, &[
        s11 * v / s, s12 * v / s,         0.0,
        s12 * v / s, s22 - s12 * s12 / s, 0.0,
        0.0,         0.0,                 1.0,
    ]);
    let observation = 3.0;
    let innovation = observation - prior.mean[0];
    let exact_mean = [
        prior.mean[0] + s11 / s * innovation,
        prior.mean[1] + s12 / s * innovation,
        prior.mean[2],
    ];

    let plant = Arc::new(plant);
    let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&prior, 2));
    let updated = ekf.update(&DVector::zeros(1), &DVector::from_element(1, observation));
    assert_eq!(updated, Ok(()));
    assert_eq!(ekf.covariance_repairs(), 0);
    let belief = ekf.belief();
    assert_entrywise_close("Σ", belief.cov.as_slice(), exact_cov.as_slice());
    assert_entrywise_close("μ", belief.mean.as_slice(), &exact_mean);
    assert!(belief.cov.clone().cholesky().is_some());

    // The belief step predicts the observation, so its mean stays at the prior's.
    let dynamics = BeliefDynamics::new(plant.as_ref());
    let layout = dynamics.layout();
    let mut b = DVector::zeros(dynamics.belief_len());
    b.rows_mut(0, 3).copy_from(&prior.mean);
    layout.pack(&prior.cov, &mut b.as_mut_slice()[3..]);
    let mut next = DVector::from_element(dynamics.belief_len(), f64::NAN);
    let mut transition = BeliefStep::new(plant.as_ref());
    dynamics
        .step(plant.as_ref(), &mut transition, &b, &[0.0], &mut next)
        .unwrap();
    let mut cov = DMatrix::zeros(3, 3);
    layout.unpack(&next.as_slice()[3..], &mut cov);
    assert_entrywise_close("belief step Σ", cov.as_slice(), exact_cov.as_slice());
    assert_entrywise_close(
        "belief step μ",
        &next.as_slice()[..3],
        prior.mean.as_slice(),
    );
}

/// The harness's check of this cell asks only for `tr(Σθθ)` below the prior's 2.0. Measured
/// here over 150 seeds: 0.0225 (standard error 0.0018), largest 0.12, one seed failed (the pole
/// spins past double precision). The bound 0.03 sits four standard errors above the mean; an
/// EKF that counts the process noise twice ends at 0.035.
#[test]
fn ekf_identifies_cartpole_pole_mass_from_random_inputs() {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::Cartpole, Observability::Full).unwrap());
    let spec = plant.spec();
    let cost = Cost::miac(Domain::Cartpole, spec.goal.clone());
    let traces: Vec<f64> = (0..150)
        .filter_map(|seed| {
            let mut planner = RandomPlanner::new(spec.bounds.clone());
            let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
            let outcome = rollout(
                plant.as_ref(),
                &mut planner,
                &mut ekf,
                &cost,
                seed,
                spec.episode_length,
            );
            outcome
                .failure
                .is_none()
                .then(|| outcome.belief.theta_trace())
        })
        .collect();
    let (mean, se) = mean_and_standard_error(&traces);
    println!("{} seeds: tr(Σθθ) {mean:.4} ± {se:.4}", traces.len());
    assert!(
        traces.len() >= 148,
        "{} of 150 seeds completed",
        traces.len()
    );
    assert!(mean < 0.03, "tr(Σθθ) {mean} ± {se}");
}

/// Both filters fed the same actions and observations; the belief is the Joseph EKF's.
struct Paired {
    joseph: Ekf,
    square_root: SquareRootEkf,
    /// The first error of each.
    joseph_failure: Option<EstimatorError>,
    square_root_failure: Option<EstimatorError>,
    /// Per update while the Joseph form has needed no repair: [`Self::difference`] and whether
    /// the square-root Σ has a Cholesky factor.
    compared: Vec<(f64, bool)>,
    /// Updates after which the square-root belief was not positive definite by its factor.
    square_root_indefinite: usize,
}

impl Paired {
    fn new(plant: &Arc<dyn Plant>, prior: Belief) -> Self {
        Self {
            joseph: Ekf::new(plant.clone(), prior.clone()),
            square_root: SquareRootEkf::new(plant.clone(), prior),
            joseph_failure: None,
            square_root_failure: None,
            compared: Vec::new(),
            square_root_indefinite: 0,
        }
    }

    /// The largest difference of the two beliefs in their own scale: each mean entry against
    /// `|μᵢ| + σᵢ`, each covariance entry against `σᵢ σⱼ` (the Joseph EKF's).
    fn difference(&self) -> f64 {
        let (j, s) = (self.joseph.belief(), self.square_root.belief());
        let sigma = j.cov.diagonal().map(|v| v.max(0.0).sqrt());
        let mut worst = 0.0_f64;
        for i in 0..sigma.len() {
            let scale = j.mean[i].abs() + sigma[i];
            if scale > 0.0 {
                worst = worst.max((j.mean[i] - s.mean[i]).abs() / scale);
            }
            for k in 0..sigma.len() {
                let scale = sigma[i] * sigma[k];
                let d = (j.cov[(i, k)] - s.cov[(i, k)]).abs();
                if scale > 0.0 {
                    worst = worst.max(d / scale);
                } else {
                    assert_eq!(d, 0.0, "a component known exactly moved");
                }
            }
        }
        worst
    }
}

impl Estimator for Paired {
    fn belief(&self) -> &Belief {
        self.joseph.belief()
    }

    fn update(&mut self, a: &DVector<f64>, o: &DVector<f64>) -> Result<(), EstimatorError> {
        if self.joseph_failure.is_none() {
            self.joseph_failure = self.joseph.update(a, o).err();
        }
        if self.square_root_failure.is_none() {
            self.square_root_failure = self.square_root.update(a, o).err();
            self.square_root_indefinite +=
                usize::from(!self.square_root.belief().is_positive_definite());
        }
        if self.joseph_failure.is_none()
            && self.square_root_failure.is_none()
            && self.joseph.covariance_repairs() == 0
        {
            let spd = self.square_root.belief().cov.clone().cholesky().is_some();
            self.compared.push((self.difference(), spd));
        }
        match (&self.joseph_failure, &self.square_root_failure) {
            (Some(_), Some(e)) => Err(e.clone()),
            _ => Ok(()),
        }
    }

    fn covariance_repairs(&self) -> usize {
        self.joseph.covariance_repairs()
    }
}

/// On random-input rollouts of every plant (150 seeds each, the episode length and twice it),
/// the square-root EKF equals the Joseph EKF to 1e-10 in the beliefs' own scale at every step of
/// an episode where the Joseph form needed no repair and the true state stays below divergence;
/// its Σ has a
/// Cholesky factor at every step of those, and it fails only where the true state itself has
/// left double precision.
#[test]
fn square_root_ekf_equals_joseph_ekf_on_healthy_seeds_and_never_fails() {
    let (mut compared, mut worst, mut worst_longer) = (0, 0.0_f64, 0.0_f64);
    let (mut joseph_failed, mut square_root_failed) = (Vec::new(), Vec::new());
    for (domain, plant) in catalogue_plants() {
        let spec = plant.spec();
        let name = spec.name.clone();
        let cost = Cost::miac(domain, spec.goal.clone());
        for steps in [spec.episode_length, 2 * spec.episode_length] {
            for seed in 0..150 {
                let mut planner = RandomPlanner::new(spec.bounds.clone());
                let mut paired = Paired::new(&plant, Belief::from_prior(&spec.prior, spec.dims.nx));
                let mut largest = Vec::new();
                let mut on_update = |_: usize, x: &DVector<f64>, _: &dyn Estimator| {
                    largest.push(x.amax().max(largest.last().copied().unwrap_or(0.0)));
                };
                let _ = rollout_observed(
                    plant.as_ref(),
                    &mut planner,
                    &mut paired,
                    &cost,
                    seed,
                    steps,
                    &mut on_update,
                );
                let healthy = largest.iter().take_while(|x| **x <= DIVERGENCE_THRESHOLD);
                for (t, ((d, spd), _)) in paired.compared.iter().zip(healthy).enumerate() {
                    assert!(spd, "{name} seed {seed} step {t}: Σ not positive definite");
                    if steps == spec.episode_length {
                        assert!(*d <= 1e-10, "{name} seed {seed} step {t}: differ by {d:e}");
                        worst = worst.max(*d);
                        compared += 1;
                    } else {
                        worst_longer = worst_longer.max(*d);
                    }
                }
                let largest = largest.last().copied().unwrap_or(0.0);
                if let Some(e) = &paired.square_root_failure {
                    assert!(
                        largest > DIVERGENCE_THRESHOLD,
                        "{name} {steps} steps seed {seed}: the square-root EKF failed ({e}) with \
                         |x| ≤ {largest:.1e}"
                    );
                    square_root_failed.push(format!("{name} {steps} steps seed {seed}: {e}"));
                }
                if paired.joseph_failure.is_some() || paired.joseph.covariance_repairs() > 0 {
                    joseph_failed.push(format!(
                        "{name} {steps} steps seed {seed}: {:?}, {} repairs, |x| ≤ {largest:.1e}",
                        paired.joseph_failure,
                        paired.joseph.covariance_repairs()
                    ));
                }
            }
        }
    }
    println!("{compared} updates compared, largest difference {worst:e}");
    // Twice as long, a spun-up pole amplifies the two forms' rounding further; reported only.
    println!("over twice the episode length, largest difference {worst_longer:e}");
    println!("the Joseph EKF repaired or failed on: {joseph_failed:?}");
    println!("the square-root EKF failed on: {square_root_failed:?}");
    assert!(compared > 5 * 150 * 25, "only {compared} updates compared");
}

/// A seed where the Joseph form needs its repair and the square-root form does not: the
/// partially observed aircraft, random inputs, seed 84 over 60 steps, whose states grow to 3.6e8
/// (diverged, still scored). The Joseph update leaves Σ indefinite in its last bits and is
/// repaired; the square-root EKF's factor stays finite and triangular with a non-zero diagonal
/// at every step, with no repair and no failure.
#[test]
fn square_root_ekf_needs_no_repair_where_the_joseph_form_does() {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::Aircraft, Observability::Partial).unwrap());
    let spec = plant.spec();
    let mut planner = RandomPlanner::new(spec.bounds.clone());
    let mut paired = Paired::new(&plant, Belief::from_prior(&spec.prior, spec.dims.nx));
    let mut on_update = |_: usize, _: &DVector<f64>, _: &dyn Estimator| {};
    let outcome = rollout_observed(
        plant.as_ref(),
        &mut planner,
        &mut paired,
        &Cost::miac(Domain::Aircraft, spec.goal.clone()),
        84,
        60,
        &mut on_update,
    );
    assert_eq!(paired.square_root_failure, None);
    assert_eq!(paired.square_root_indefinite, 0);
    assert!(
        paired.joseph.covariance_repairs() > 0,
        "the Joseph form needed no repair"
    );
    assert!(outcome.max_abs_state > DIVERGENCE_THRESHOLD);
    assert_eq!(paired.square_root.covariance_repairs(), 0);
}
