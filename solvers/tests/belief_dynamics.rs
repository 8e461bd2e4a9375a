//! BiLQR's belief Jacobians `∂F/∂b` and `∂F/∂a` against central finite differences of `F`, with
//! every output buffer NaN-filled first so that an entry left unwritten fails.

use domains::{BilinearPlant, Domain, Observability, Plant, build_plant};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{BeliefDynamics, BeliefStep};

fn all_plants() -> Vec<Box<dyn Plant>> {
    let mut plants: Vec<Box<dyn Plant>> =
        [Domain::Cartpole, Domain::CartpoleUpright, Domain::Aircraft]
            .into_iter()
            .flat_map(|d| {
                [Observability::Full, Observability::Partial]
                    .into_iter()
                    .filter_map(move |o| build_plant(d, o).ok())
            })
            .collect();
    plants.push(Box::new(BilinearPlant::synthetic(3, 2, 5, 2)));
    plants.push(Box::new(CurvedObservation(
        build_plant(Domain::Cartpole, Observability::Full).unwrap(),
    )));
    plants
}

/// A cart-pole observed through `g(x) = [sin p, ψ², p ψ̇, ψ̇]`, so that the mean moves `C` and the
/// `K dC Σp Lᵀ` terms of the Jacobian are exercised (the catalogue's plants observe linearly).
struct CurvedObservation(Box<dyn Plant>);

impl Plant for CurvedObservation {
    fn spec(&self) -> &domains::PlantSpec {
        self.0.spec()
    }
    fn spec_mut(&mut self) -> &mut domains::PlantSpec {
        self.0.spec_mut()
    }
    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        self.0.step(x, theta, a, next)
    }
    fn observe(&self, x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&[x[0].sin(), x[1] * x[1], x[0] * x[3], x[3]]);
    }
    fn dynamics_jacobians(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        fx: &mut DMatrix<f64>,
        ftheta: &mut DMatrix<f64>,
        fa: &mut DMatrix<f64>,
    ) {
        self.0.dynamics_jacobians(x, theta, a, fx, ftheta, fa)
    }
    fn observation_jacobian(&self, x: &[f64], gx: &mut DMatrix<f64>) {
        gx.fill(0.0);
        gx[(0, 0)] = x[0].cos();
        gx[(1, 1)] = 2.0 * x[1];
        gx[(2, 0)] = x[3];
        gx[(2, 3)] = x[0];
        gx[(3, 3)] = 1.0;
    }
    fn dynamics_hessians(&self, x: &[f64], theta: &[f64], a: &[f64], out: &mut [DMatrix<f64>]) {
        self.0.dynamics_hessians(x, theta, a, out)
    }
    fn observation_hessians(&self, x: &[f64], out: &mut [DMatrix<f64>]) {
        for h in out.iter_mut() {
            h.fill(0.0);
        }
        out[0][(0, 0)] = -x[0].sin();
        out[1][(1, 1)] = 2.0;
        out[2][(0, 3)] = 1.0;
        out[2][(3, 0)] = 1.0;
    }
    fn success(&self, x: &[f64]) -> bool {
        self.0.success(x)
    }
}

/// A belief near the prior with a random positive definite covariance, packed as `[μ, vech Σ]`.
fn random_belief(
    plant: &dyn Plant,
    dynamics: &BeliefDynamics,
    rng: &mut ChaCha8Rng,
) -> DVector<f64> {
    let spec = plant.spec();
    let n = spec.dims.n();
    let mean = DVector::from_fn(n, |i, _| spec.prior.mean[i] + rng.random_range(-0.5..0.5));
    let m = DMatrix::from_fn(n, n, |_, _| rng.random_range(-0.3..0.3));
    let cov = &spec.prior.cov + &m * m.transpose();
    let mut b = DVector::zeros(dynamics.belief_len());
    b.rows_mut(0, n).copy_from(&mean);
    dynamics.layout().pack(&cov, &mut b.as_mut_slice()[n..]);
    b
}

fn assert_columns_match(name: &str, what: &str, analytic: &DMatrix<f64>, numeric: &DMatrix<f64>) {
    for c in 0..analytic.ncols() {
        let scale = numeric.column(c).amax().max(1.0);
        for r in 0..analytic.nrows() {
            let (a, f) = (analytic[(r, c)], numeric[(r, c)]);
            assert!(
                (a - f).abs() <= 1e-6 * scale,
                "{name}: {what}[{r}, {c}] analytic {a} vs finite difference {f}"
            );
        }
    }
}

#[test]
fn belief_jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for plant in all_plants() {
        let plant = plant.as_ref();
        let spec = plant.spec();
        let name = &spec.name;
        let mut dynamics = BeliefDynamics::new(plant);
        let nb = dynamics.belief_len();
        let na = spec.dims.na;
        for _ in 0..5 {
            let b = random_belief(plant, &dynamics, &mut rng);
            let a: Vec<f64> = (0..na)
                .map(|i| rng.random_range(spec.bounds.lower[i]..spec.bounds.upper[i]))
                .collect();
            // NaN-filled, so that an entry `step` or `linearize` leaves unwritten fails.
            let (mut next, mut a_tilde, mut b_tilde) = (
                DVector::from_element(nb, f64::NAN),
                DMatrix::from_element(nb, nb, f64::NAN),
                DMatrix::from_element(nb, na, f64::NAN),
            );
            let mut transition = BeliefStep::new(plant);
            dynamics
                .step(plant, &mut transition, &b, &a, &mut next)
                .unwrap();
            dynamics.linearize(plant, &mut transition, &mut a_tilde, &mut b_tilde);

            let mut f = |b: &DVector<f64>, a: &[f64]| {
                let mut out = DVector::from_element(nb, f64::NAN);
                dynamics
                    .step(plant, &mut transition, b, a, &mut out)
                    .unwrap();
                out
            };
            let mut numeric_b = DMatrix::zeros(nb, nb);
            for k in 0..nb {
                let h = 1e-6 * b[k].abs().max(1e-2);
                let (mut plus, mut minus) = (b.clone(), b.clone());
                plus[k] += h;
                minus[k] -= h;
                numeric_b.set_column(k, &((f(&plus, &a) - f(&minus, &a)) / (2.0 * h)));
            }
            let mut numeric_a = DMatrix::zeros(nb, na);
            for k in 0..na {
                let h = 1e-6;
                let (mut plus, mut minus) = (a.clone(), a.clone());
                plus[k] += h;
                minus[k] -= h;
                numeric_a.set_column(k, &((f(&b, &plus) - f(&b, &minus)) / (2.0 * h)));
            }
            assert_columns_match(name, "∂F/∂b", &a_tilde, &numeric_b);
            assert_columns_match(name, "∂F/∂a", &b_tilde, &numeric_a);
        }
    }
}

#[test]
fn aircraft_inputs_move_the_covariance() {
    // The paper's printed B̃ = [∂f/∂a; 0; 0] drops this channel; it is how inputs buy information.
    let plant = build_plant(Domain::Aircraft, Observability::Full).unwrap();
    let mut dynamics = BeliefDynamics::new(plant.as_ref());
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let b = random_belief(plant.as_ref(), &dynamics, &mut rng);
    let nb = dynamics.belief_len();
    let (mut next, mut a_tilde, mut b_tilde) = (
        DVector::from_element(nb, f64::NAN),
        DMatrix::from_element(nb, nb, f64::NAN),
        DMatrix::from_element(nb, 2, f64::NAN),
    );
    let mut transition = BeliefStep::new(plant.as_ref());
    dynamics
        .step(plant.as_ref(), &mut transition, &b, &[1.0, 0.0], &mut next)
        .unwrap();
    dynamics.linearize(plant.as_ref(), &mut transition, &mut a_tilde, &mut b_tilde);
    let n = plant.spec().dims.n();
    assert!(b_tilde.view((n, 0), (nb - n, 1)).amax() > 1e-3);
}
