//! The mass–spring–damper (docs/spec.md §2.4) is linear in its state, so the Fisher information
//! that an input sequence carries about `θ = [k, c]` is exact: the observations `y₁..y_T` are
//! jointly Gaussian with a mean `m(θ)` (the noise-free response to the inputs) and a covariance
//! `S(θ)` (the process and observation noise), and
//! `I_ij = ∂_i mᵀ S⁻¹ ∂_j m + ½ tr(S⁻¹ ∂_i S S⁻¹ ∂_j S)`.
//! Two checks on the suite's SysID cell, full observation:
//!
//! - the EKF's final `Σθθ` matches the Bayesian Cramér–Rao bound `(P₀θθ⁻¹ + I)⁻¹` of the realised
//!   BiLQR inputs at the true θ, within the seeds' sampling error, and that bound lies far below
//!   the prior. The bound is of whatever inputs were applied, so its first half checks the filter,
//!   not the planner: it fails for a filter that misreads the observation noise (below). Its
//!   second half needs the information term: with `λθ = 0` BiLQR's inputs are zero and the bound
//!   stays at the prior;
//! - BiLQR's inputs carry more information (`log det I`) than white Gaussian inputs of the same
//!   energy on every seed, and do not once its information term is switched off (`λθ = 0`),
//!   which is how we know the second check can fail.

use std::path::Path;

use harness::nalgebra::{DMatrix, DVector};
use harness::rand::SeedableRng;
use harness::rand_chacha::ChaCha20Rng;
use harness::solvers::{Belief, Estimator, SquareRootEkf};
use harness::{Experiment, NoObserver, Registry, Seed, rollout};
use rand_distr::{Distribution, StandardNormal};

const CELL: &str = "suite/sysid-mass-spring-damper-full.toml";
const SEEDS: u32 = 40;

fn cell_text() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments")
        .join(CELL);
    std::fs::read_to_string(path).unwrap()
}

/// The SysID cell with `lambda_theta` in place of the file's.
fn experiment(registry: &Registry, lambda_theta: f64) -> Experiment {
    let text = cell_text().replace(
        "lambda_theta = 1.0",
        &format!("lambda_theta = {lambda_theta:?}"),
    );
    assert!(text.contains(&format!("lambda_theta = {lambda_theta:?}")));
    let mut e = Experiment::from_toml(&text, registry).unwrap();
    e.seeds = SEEDS;
    e
}

/// What a seed's BiLQR rollout gives: its truth, inputs, observations and the EKF's final `Σθθ`.
struct Realised {
    theta: DVector<f64>,
    inputs: Vec<f64>,
    observations: Vec<DVector<f64>>,
    theta_cov: DMatrix<f64>,
}

fn realise(e: &Experiment, registry: &Registry, seed: u32) -> Realised {
    let r = rollout(
        &e.cell,
        registry.get("bilqr").unwrap(),
        Seed(seed),
        &mut NoObserver,
    )
    .unwrap();
    assert!(r.failure.is_none(), "seed {seed}: {:?}", r.failure);
    let nx = e.cell.plant.spec().dims.nx;
    let n = r.final_belief.cov.nrows();
    Realised {
        theta: r.initial_theta.clone(),
        inputs: r.steps.iter().map(|s| s.action[0]).collect(),
        observations: r.steps.iter().map(|s| s.observation.clone()).collect(),
        theta_cov: r
            .final_belief
            .cov
            .view((nx, nx), (n - nx, n - nx))
            .into_owned(),
    }
}

/// The observations' mean (stacked `y₁..y_T`) and covariance under `θ` and `inputs`, from the
/// plant's own `A = ∂f/∂x`, `B = ∂f/∂a` and `C = ∂g/∂x` (exact: `f` is linear in `x` and `a`).
fn observation_moments(
    e: &Experiment,
    theta: &[f64],
    inputs: &[f64],
) -> (DVector<f64>, DMatrix<f64>) {
    let plant = e.cell.plant.as_ref();
    let spec = plant.spec();
    let (nx, ny, na) = (spec.dims.nx, spec.dims.ny, spec.dims.na);
    let (mut a, mut ftheta, mut b) = (
        DMatrix::zeros(nx, nx),
        DMatrix::zeros(nx, theta.len()),
        DMatrix::zeros(nx, na),
    );
    plant.dynamics_jacobians(
        &vec![0.0; nx],
        theta,
        &vec![0.0; na],
        &mut a,
        &mut ftheta,
        &mut b,
    );
    let mut c = DMatrix::zeros(ny, nx);
    plant.observation_jacobian(&vec![0.0; nx], &mut c);
    let t_max = inputs.len();
    let mut mean_x = spec.prior.mean.rows(0, nx).into_owned();
    let mut cov_x = spec.prior.cov.view((0, 0), (nx, nx)).into_owned();
    let mut means = Vec::with_capacity(t_max);
    let mut covs = Vec::with_capacity(t_max);
    for &u in inputs {
        mean_x = &a * &mean_x + &b * u;
        cov_x = &a * &cov_x * a.transpose() + &spec.process_noise;
        means.push(mean_x.clone());
        covs.push(cov_x.clone());
    }
    let mut m = DVector::zeros(t_max * ny);
    let mut s = DMatrix::zeros(t_max * ny, t_max * ny);
    for t in 0..t_max {
        m.rows_mut(t * ny, ny).copy_from(&(&c * &means[t]));
        // Cov(x_u, x_t) = A^(u−t) P_t for u ≥ t.
        let mut propagated = covs[t].clone();
        for u in t..t_max {
            let block = &c * &propagated * c.transpose();
            s.view_mut((u * ny, t * ny), (ny, ny)).copy_from(&block);
            s.view_mut((t * ny, u * ny), (ny, ny))
                .copy_from(&block.transpose());
            propagated = &a * propagated;
        }
        let mut diagonal = s.view_mut((t * ny, t * ny), (ny, ny));
        diagonal += &spec.observation_noise;
    }
    (m, s)
}

/// The exact Fisher information of `inputs` about θ at `theta`, the derivatives of the moments by
/// central differences (step 1e-5 of each parameter; the moments are polynomials in θ).
fn fisher_information(e: &Experiment, theta: &DVector<f64>, inputs: &[f64]) -> DMatrix<f64> {
    let p = theta.len();
    let (_, s) = observation_moments(e, theta.as_slice(), inputs);
    let s_inv = s.clone().cholesky().unwrap().inverse();
    let derivatives: Vec<(DVector<f64>, DMatrix<f64>)> = (0..p)
        .map(|i| {
            let h = 1e-5 * theta[i].abs().max(1.0);
            let moved = |sign: f64| {
                let mut t = theta.clone();
                t[i] += sign * h;
                observation_moments(e, t.as_slice(), inputs)
            };
            let ((m_up, s_up), (m_down, s_down)) = (moved(1.0), moved(-1.0));
            ((m_up - m_down) / (2.0 * h), (s_up - s_down) / (2.0 * h))
        })
        .collect();
    DMatrix::from_fn(p, p, |i, j| {
        let (dm_i, ds_i) = &derivatives[i];
        let (dm_j, ds_j) = &derivatives[j];
        (dm_i.transpose() * &s_inv * dm_j)[0] + 0.5 * (&s_inv * ds_i * &s_inv * ds_j).trace()
    })
}

/// `(P₀θθ⁻¹ + I)⁻¹`.
fn cramer_rao_bound(e: &Experiment, information: &DMatrix<f64>) -> DMatrix<f64> {
    let spec = e.cell.plant.spec();
    let nx = spec.dims.nx;
    let p = information.nrows();
    let prior = spec.prior.cov.view((nx, nx), (p, p)).into_owned();
    (prior.try_inverse().unwrap() + information)
        .try_inverse()
        .unwrap()
}

fn log_det(m: &DMatrix<f64>) -> f64 {
    m.clone()
        .cholesky()
        .unwrap()
        .l()
        .diagonal()
        .map(|d| d.ln())
        .sum()
        * 2.0
}

fn mean_se(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The θ block of the final covariance of a square-root EKF that believes the observation noise
/// is `scale · V`, run on a rollout's inputs and observations.
fn refiltered_theta_cov(e: &Experiment, r: &Realised, scale: f64) -> DMatrix<f64> {
    let spec = e.cell.plant.spec();
    let nx = spec.dims.nx;
    let v: Vec<String> = spec
        .observation_noise
        .diagonal()
        .iter()
        .map(|v| format!("{:?}", scale * v))
        .collect();
    let text = format!("{}\n[plant]\nv = [{}]\n", cell_text(), v.join(", "));
    let misread = Experiment::from_toml(&text, &Registry::builtin()).unwrap();
    let plant = misread.cell.plant.clone();
    let mut ekf = SquareRootEkf::new(plant, Belief::from_prior(&spec.prior, nx));
    for (u, o) in r.inputs.iter().zip(&r.observations) {
        ekf.update(&DVector::from_element(1, *u), o).unwrap();
    }
    let cov = &ekf.belief().cov;
    let n = cov.nrows();
    cov.view((nx, nx), (n - nx, n - nx)).into_owned()
}

/// Over the seeds of BiLQR at `lambda_theta`: the mean and standard error of log det Σθθ of the
/// filter (the rollout's own EKF, or one refiltering with `V` scaled by `misread_noise`) minus
/// log det of the Cramér–Rao bound of the realised inputs, and the mean prior log det minus the
/// bound's (how much the inputs informed).
struct BoundCheck {
    gap: f64,
    gap_se: f64,
    gain: f64,
}

impl BoundCheck {
    fn measure(lambda_theta: f64, misread_noise: Option<f64>) -> Self {
        let registry = Registry::builtin();
        let e = experiment(&registry, lambda_theta);
        let nx = e.cell.plant.spec().dims.nx;
        let prior = e
            .cell
            .plant
            .spec()
            .prior
            .cov
            .view((nx, nx), (2, 2))
            .into_owned();
        let (mut gaps, mut gains) = (Vec::new(), Vec::new());
        for seed in 0..SEEDS {
            let r = realise(&e, &registry, seed);
            let bound = cramer_rao_bound(&e, &fisher_information(&e, &r.theta, &r.inputs));
            let filtered = match misread_noise {
                None => r.theta_cov.clone(),
                Some(scale) => refiltered_theta_cov(&e, &r, scale),
            };
            gaps.push(log_det(&filtered) - log_det(&bound));
            gains.push(log_det(&prior) - log_det(&bound));
        }
        let (gap, gap_se) = mean_se(&gaps);
        let (gain, _) = mean_se(&gains);
        println!(
            "λθ = {lambda_theta}, V misread ×{misread_noise:?}: log det Σθθ(EKF) − log det CRB: \
             {gap:.4} ± {gap_se:.4} over {SEEDS} seeds; the bound is {gain:.2} below the prior's \
             log det"
        );
        Self { gap, gap_se, gain }
    }

    /// The filter's log det within 3 standard errors of the seeds' mean of the bound's, and
    /// 0.005 (0.5% in determinant) for what the EKF's linearisation at its own estimate may cost.
    fn at_the_bound(&self) -> bool {
        self.gap.abs() <= 3.0 * self.gap_se + 0.005
    }
}

#[test]
fn the_ekf_reaches_the_cramer_rao_bound_of_bilqrs_inputs() {
    let check = BoundCheck::measure(1.0, None);
    // Measured: −0.0004 ± 0.0004 over 40 seeds, the bound 26.3 below the prior.
    assert!(check.gain > 3.0, "{}", check.gain);
    assert!(check.at_the_bound(), "{} ± {}", check.gap, check.gap_se);
}

#[test]
fn a_filter_that_misreads_the_observation_noise_misses_the_bound() {
    // Refiltering with the true V is the rollout's own filter, at the bound; twice and half the
    // true V make the filter's Σθθ too large and too small. Measured over 40 seeds: −0.0004 ±
    // 0.0004, 0.230 ± 0.004 and −0.312 ± 0.004.
    for scale in [1.0, 2.0, 0.5] {
        let check = BoundCheck::measure(1.0, Some(scale));
        assert_eq!(
            check.at_the_bound(),
            scale == 1.0,
            "V ×{scale}: {} ± {}",
            check.gap,
            check.gap_se
        );
    }
}

#[test]
fn without_its_information_term_bilqrs_inputs_leave_the_bound_at_the_prior() {
    let check = BoundCheck::measure(0.0, None);
    // Measured: the bound 1.98 below the prior (26.3 with λθ = 1), the filter still at it
    // (0.025 ± 0.061).
    assert!(check.gain <= 3.0, "{}", check.gain);
}

/// Per seed, `log det I` of BiLQR's realised inputs minus that of white Gaussian inputs scaled
/// to the same energy `Σ aₜ²` (drawn from a stream of the seed, not the rollout's).
fn information_advantage(lambda_theta: f64) -> Vec<f64> {
    let registry = Registry::builtin();
    let e = experiment(&registry, lambda_theta);
    (0..SEEDS)
        .map(|seed| {
            let r = realise(&e, &registry, seed);
            let energy: f64 = r.inputs.iter().map(|a| a * a).sum();
            let mut rng = ChaCha20Rng::seed_from_u64(0x5eed_0000 + u64::from(seed));
            let white: Vec<f64> = r
                .inputs
                .iter()
                .map(|_| StandardNormal.sample(&mut rng))
                .collect();
            let white_energy: f64 = white.iter().map(|a| a * a).sum();
            let random: Vec<f64> = white
                .iter()
                .map(|a| a * (energy / white_energy).sqrt())
                .collect();
            log_det(&fisher_information(&e, &r.theta, &r.inputs))
                - log_det(&fisher_information(&e, &r.theta, &random))
        })
        .collect()
}

#[test]
fn bilqrs_inputs_carry_more_information_than_random_ones_of_equal_energy() {
    let advantage = information_advantage(1.0);
    let (mean, se) = mean_se(&advantage);
    let wins = advantage.iter().filter(|d| **d > 0.0).count();
    println!(
        "log det I, BiLQR − random of equal energy: {mean:.3} ± {se:.3}; more on {wins} of {SEEDS}"
    );
    // Measured: 4.12 ± 0.11, more on 40 of 40.
    assert!(wins == SEEDS as usize, "{wins} of {SEEDS}: {advantage:?}");
    assert!(mean > 1.0, "{mean}");
}

#[test]
fn without_its_information_term_bilqr_loses_that_advantage() {
    let advantage = information_advantage(0.0);
    let (mean, se) = mean_se(&advantage);
    let wins = advantage.iter().filter(|d| **d > 0.0).count();
    println!(
        "λθ = 0: log det I, BiLQR − random of equal energy: {mean:.3} ± {se:.3}; more on {wins} of {SEEDS}"
    );
    // Measured: 0.000 ± 0.000, more on 0 of 40 (BiLQR's inputs are then zero).
    assert!(
        wins < SEEDS as usize || mean <= 1.0,
        "{wins} of {SEEDS}, mean {mean}"
    );
}
