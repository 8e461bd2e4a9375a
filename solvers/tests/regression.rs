//! Regression against the closed-form Bayesian posterior and the Kalman filter's marginal on a
//! linear-Gaussian plant, and on the cart-pole against the truth and the naive h-scaled fit.

mod common;

use std::sync::Arc;

use common::{LinearModel, linear_plant, mean, rollout, streams};
use domains::{Domain, Gaussian, LinearPlant, Observability, Plant, build_plant, sample_gaussian};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{
    Belief, Cost, Ekf, Estimator, EstimatorError, NotApplicable, RandomPlanner, Regression,
};

const SEEDS: u64 = 150;

fn max_relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1e-300_f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// `μθ` and `Σθθ` of `belief` equal `mean` and `cov` to 1e-9 relative.
fn assert_theta_posterior(belief: &Belief, mean: &[f64], cov: &[f64], step: usize) {
    let mean_diff = max_relative_difference(belief.theta_mean().as_slice(), mean);
    let cov_diff = max_relative_difference(belief.theta_cov().into_owned().as_slice(), cov);
    assert!(mean_diff < 1e-9, "step {step}: μθ differs by {mean_diff:e}");
    assert!(cov_diff < 1e-9, "step {step}: Σθθ differs by {cov_diff:e}");
}

/// A simulated episode of the linear plant under random inputs: `(inputs, observations)`.
fn linear_episode(
    plant: &dyn Plant,
    model: &LinearModel,
    steps: usize,
) -> (Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let spec = plant.spec();
    let [mut truth, mut process, mut observation, mut inputs] = streams(11);
    let (mut x, theta) = plant.sample_truth(&mut truth);
    let zero_mean = |cov: &DMatrix<f64>| Gaussian {
        mean: DVector::zeros(cov.nrows()),
        cov: cov.clone(),
    };
    let (w, v) = (
        zero_mean(&spec.process_noise),
        zero_mean(&spec.observation_noise),
    );
    let mut data = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let a = DVector::from_fn(2, |_, _| inputs.random_range(-1.0..=1.0));
        x = &model.fx * &x
            + &model.ftheta * &theta
            + &model.fa * &a
            + sample_gaussian(&w, &mut process);
        data.1.push(&x + sample_gaussian(&v, &mut observation));
        data.0.push(a);
    }
    data
}

/// The posterior of θ for the stacked residuals `y = Φ θ + e`, `e ~ N(0, C)` with `C` block
/// tridiagonal, by dense inversion: `Λ = Σ₀⁻¹ + Φᵀ C⁻¹ Φ`, `μ = Λ⁻¹ (Σ₀⁻¹ μ₀ + Φᵀ C⁻¹ y)`.
fn batch_posterior(
    plant: &dyn Plant,
    model: &LinearModel,
    inputs: &[DVector<f64>],
    observations: &[DVector<f64>],
) -> (DVector<f64>, DMatrix<f64>) {
    let spec = plant.spec();
    let (nx, nt, steps) = (3, 2, inputs.len());
    let (w, v) = (&spec.process_noise, &spec.observation_noise);
    let prior_x = spec.prior.mean.rows(0, nx).into_owned();
    let prior_state_cov = spec.prior.cov.view((0, 0), (nx, nx)).into_owned();
    let prior_theta = spec.prior.mean.rows(nx, nt).into_owned();
    let prior_theta_cov = spec.prior.cov.view((nx, nx), (nt, nt)).into_owned();
    let mut y = DVector::zeros(steps * nx);
    let mut phi = DMatrix::zeros(steps * nx, nt);
    let mut c = DMatrix::zeros(steps * nx, steps * nx);
    for t in 0..steps {
        let previous = if t == 0 {
            &prior_x
        } else {
            &observations[t - 1]
        };
        let p = if t == 0 { &prior_state_cov } else { v };
        y.rows_mut(t * nx, nx)
            .copy_from(&(&observations[t] - &model.fx * previous - &model.fa * &inputs[t]));
        phi.view_mut((t * nx, 0), (nx, nt)).copy_from(&model.ftheta);
        c.view_mut((t * nx, t * nx), (nx, nx))
            .copy_from(&(w + v + &model.fx * p * model.fx.transpose()));
        if t > 0 {
            let coupling = -v * model.fx.transpose();
            c.view_mut(((t - 1) * nx, t * nx), (nx, nx))
                .copy_from(&coupling);
            c.view_mut((t * nx, (t - 1) * nx), (nx, nx))
                .copy_from(&coupling.transpose());
        }
    }
    let c_inv = c.try_inverse().unwrap();
    let prior_information = prior_theta_cov.try_inverse().unwrap();
    let information = &prior_information + phi.transpose() * &c_inv * &phi;
    let cov = information.try_inverse().unwrap();
    let mean = &cov * (&prior_information * prior_theta + phi.transpose() * &c_inv * y);
    (mean, cov)
}

type Episode = (
    Arc<LinearPlant>,
    LinearModel,
    Vec<DVector<f64>>,
    Vec<DVector<f64>>,
);

/// A random linear plant and one simulated episode of it.
fn linear_case(seed: u64, steps: usize) -> Episode {
    let (plant, model) = linear_plant(&mut ChaCha8Rng::seed_from_u64(seed), 1.0);
    let (inputs, observations) = linear_episode(plant.as_ref(), &model, steps);
    (plant, model, inputs, observations)
}

#[test]
fn regression_matches_closed_form_posterior_on_linear_gaussian_plant() {
    let (plant, model, inputs, observations) = linear_case(21, 20);
    let prior = Belief::from_prior(&plant.spec().prior, 3);
    let mut regression = Regression::new(plant.clone(), prior).unwrap();
    for t in 0..inputs.len() {
        regression.update(&inputs[t], &observations[t]).unwrap();
        let (mean, cov) =
            batch_posterior(plant.as_ref(), &model, &inputs[..=t], &observations[..=t]);
        let b = regression.belief();
        assert_theta_posterior(b, mean.as_slice(), cov.as_slice(), t);
        assert_eq!(b.state_mean(), observations[t].rows(0, 3));
    }
}

#[test]
fn regression_equals_kalman_filter_marginal_on_linear_gaussian_plant() {
    let (plant, _, inputs, observations) = linear_case(22, 30);
    let prior = Belief::from_prior(&plant.spec().prior, 3);
    let mut regression = Regression::new(plant.clone(), prior.clone()).unwrap();
    let mut kalman = Ekf::new(plant.clone(), prior);
    for (t, (a, o)) in inputs.iter().zip(&observations).enumerate() {
        regression.update(a, o).unwrap();
        kalman.update(a, o).unwrap();
        let k = kalman.belief();
        assert_theta_posterior(
            regression.belief(),
            k.theta_mean().into_owned().as_slice(),
            k.theta_cov().into_owned().as_slice(),
            t,
        );
    }
}

#[test]
fn regression_is_not_applicable_to_partial_observation() {
    for domain in [Domain::Cartpole, Domain::Aircraft] {
        let plant: Arc<dyn Plant> = Arc::from(build_plant(domain, Observability::Partial).unwrap());
        let prior = Belief::from_prior(&plant.spec().prior, plant.spec().dims.nx);
        let name = plant.spec().name.clone();
        assert_eq!(
            Regression::new(plant, prior).err(),
            Some(NotApplicable::PartialObservation { plant: name })
        );
    }
}

/// Largest true `|x|` past which docs/spec.md §1 calls a seed diverged.
const DIVERGED: f64 = 1e6;

/// `(|μθ − θ|, μθ − θ, log p)` of each seed after `steps` random inputs, `None` for seeds whose
/// true state diverged: the explicit-Euler pole can spin up without bound (docs/spec.md §2.1), and
/// once the states overflow no estimator stays finite. Every other seed must succeed.
fn cartpole_scores(
    steps: usize,
    estimator: impl Fn(Arc<dyn Plant>, Belief) -> Box<dyn Estimator>,
) -> Vec<Option<(f64, f64, f64)>> {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::Cartpole, Observability::Full).unwrap());
    // Random inputs ignore the cost; the rollout only records it.
    let cost = Cost::sysid(Domain::Cartpole, plant.spec().goal.clone());
    (0..SEEDS)
        .map(|seed| {
            let prior = Belief::from_prior(&plant.spec().prior, 4);
            let mut estimator = estimator(plant.clone(), prior);
            let mut random = RandomPlanner::new(plant.spec().bounds.clone());
            let outcome = rollout(
                plant.as_ref(),
                &mut random,
                estimator.as_mut(),
                &cost,
                seed,
                steps,
            );
            if outcome.max_abs_state > DIVERGED {
                return None;
            }
            assert!(
                outcome.failure.is_none(),
                "seed {seed}: {:?}",
                outcome.failure
            );
            let error = outcome.belief.theta_mean()[0] - outcome.theta_true[0];
            let log_p = outcome
                .belief
                .theta_log_density(outcome.theta_true.as_slice())
                .unwrap();
            assert!(log_p.is_finite(), "seed {seed}: log p = {log_p}");
            Some((error.abs(), error, log_p))
        })
        .collect()
}

/// Mean `(|error|, error, log p)` over the seeds that did not diverge, and how many did.
fn summary(scores: &[Option<(f64, f64, f64)>]) -> ((f64, f64, f64), usize) {
    let kept: Vec<_> = scores.iter().flatten().collect();
    (
        (
            mean(kept.iter().map(|v| v.0)),
            mean(kept.iter().map(|v| v.1)),
            mean(kept.iter().map(|v| v.2)),
        ),
        scores.len() - kept.len(),
    )
}

fn regression(plant: Arc<dyn Plant>, prior: Belief) -> Box<dyn Estimator> {
    Box::new(Regression::new(plant, prior).unwrap())
}

#[test]
fn regression_on_cartpole_stays_finite_and_its_error_shrinks_with_steps() {
    let (short, short_diverged) = summary(&cartpole_scores(10, regression));
    let (long, long_diverged) = summary(&cartpole_scores(30, regression));
    println!(
        "cartpole-full regression (|error|, error, log p): T = 10 {short:.3?} ({short_diverged} \
         diverged), T = 30 {long:.3?} ({long_diverged} diverged)"
    );
    assert!(
        long_diverged * 20 < SEEDS as usize,
        "too many seeds diverged"
    );
    assert!(long.0 < short.0);
}

/// The naive fit of the h-multiplied relation (see `solvers::regression`), whose regressor
/// holds the observed velocity increments; the same noise model, rows scaled by `h(μθ)`.
struct HScaledLeastSquares {
    belief: Belief,
    previous: DVector<f64>,
    information: f64,
    information_mean: f64,
    plant: Arc<dyn Plant>,
}

impl Estimator for HScaledLeastSquares {
    fn belief(&self) -> &Belief {
        &self.belief
    }

    fn update(&mut self, a: &DVector<f64>, o: &DVector<f64>) -> Result<(), EstimatorError> {
        let (dt, cart, gravity, length) = (0.1, 1.0, 9.81, 1.0);
        let x = &self.previous;
        let (s, c) = (x[1].sin(), x[1].cos());
        let (dv, dw) = (o[2] - x[2], o[3] - x[3]);
        let y = [
            cart * dv - dt * a[0],
            -(cart * length * dw + dt * (cart * gravity * s + a[0] * c)),
        ];
        let phi = [
            dt * s * (length * x[3] * x[3] + gravity * c) - s * s * dv,
            s * s * length * dw + dt * s * (gravity + length * x[3] * x[3] * c),
        ];
        let spec = self.plant.spec();
        let theta = self.belief.theta_mean().into_owned();
        let (mut fx, mut ft, mut fa) = (
            DMatrix::zeros(4, 4),
            DMatrix::zeros(4, 1),
            DMatrix::zeros(4, 1),
        );
        self.plant.dynamics_jacobians(
            x.as_slice(),
            theta.as_slice(),
            a.as_slice(),
            &mut fx,
            &mut ft,
            &mut fa,
        );
        let p = self.belief.cov.view((0, 0), (4, 4)).into_owned();
        let h = cart + theta[0] * s * s;
        let scale = DMatrix::from_row_slice(2, 4, &[0., 0., h, 0., 0., 0., 0., -h * length]);
        let noise = &scale
            * (&spec.process_noise + &spec.observation_noise + &fx * p * fx.transpose())
            * scale.transpose();
        let weights = noise
            .try_inverse()
            .ok_or(EstimatorError::InnovationNotPositiveDefinite)?;
        let (phi, y) = (DVector::from_row_slice(&phi), DVector::from_row_slice(&y));
        self.information += (phi.transpose() * &weights * &phi)[0];
        self.information_mean += (phi.transpose() * &weights * y)[0];
        self.belief.mean[4] = self.information_mean / self.information;
        self.belief.cov[(4, 4)] = 1.0 / self.information;
        self.belief.mean.rows_mut(0, 4).copy_from(o);
        self.belief
            .cov
            .view_mut((0, 0), (4, 4))
            .copy_from(&spec.observation_noise);
        self.previous.copy_from(o);
        Ok(())
    }
}

#[test]
fn regression_is_more_accurate_than_h_scaled_least_squares_on_cartpole() {
    let ours = cartpole_scores(30, regression);
    let naive = cartpole_scores(30, |plant, prior| {
        let (variance, mean) = (prior.theta_cov()[(0, 0)], prior.theta_mean()[0]);
        Box::new(HScaledLeastSquares {
            previous: prior.state_mean().into_owned(),
            information: 1.0 / variance,
            information_mean: mean / variance,
            belief: prior,
            plant,
        })
    });
    let ((ours, _), (naive, _)) = (summary(&ours), summary(&naive));
    println!(
        "cartpole-full T = 30, (mean |error|, mean error, mean log p): regression {ours:.3?}, \
         h-scaled least squares {naive:.3?}"
    );
    assert!(ours.0 < naive.0);
}
