//! Every derivative a plant reports matches central finite differences of the function below it.
//! Output buffers start NaN-filled: the planners reuse theirs, so a plant must write every entry
//! (zeros included) and one that leaves an entry unwritten fails here.

use domains::{BilinearPlant, Domain, Observability, Plant, build_plant};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const REL_TOL: f64 = 1e-6;

fn all_plants() -> Vec<Box<dyn Plant>> {
    let mut plants = Vec::new();
    for domain in [Domain::Cartpole, Domain::CartpoleUpright, Domain::Aircraft] {
        for obs in [Observability::Full, Observability::Partial] {
            if let Ok(p) = build_plant(domain, obs) {
                plants.push(p);
            }
        }
    }
    assert_eq!(plants.len(), 5);
    plants.push(Box::new(BilinearPlant::synthetic(3, 2, 7, 1)));
    plants
}

/// Random `z = [x, θ, a]` around the prior with the input inside its bounds.
fn random_point(plant: &dyn Plant, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let spec = plant.spec();
    let d = spec.dims;
    let s: Vec<f64> = (0..d.n())
        .map(|i| spec.prior.mean[i] + rng.random_range(-1.5..1.5))
        .collect();
    let a = (0..d.na)
        .map(|i| rng.random_range(spec.bounds.lower[i]..spec.bounds.upper[i]))
        .collect();
    (s[..d.nx].to_vec(), s[d.nx..].to_vec(), a)
}

fn assert_close(what: &str, analytic: f64, numeric: f64) {
    let scale = analytic.abs().max(numeric.abs()).max(1.0);
    assert!(
        (analytic - numeric).abs() <= REL_TOL * scale,
        "{what}: analytic {analytic} vs finite difference {numeric}"
    );
}

/// Central difference of `eval` in coordinate `k` of `z`.
fn central_difference(z: &[f64], k: usize, eval: impl Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let h = 1e-6 * z[k].abs().max(1.0);
    let (mut plus, mut minus) = (z.to_vec(), z.to_vec());
    plus[k] += h;
    minus[k] -= h;
    let (fp, fm) = (eval(&plus), eval(&minus));
    fp.iter()
        .zip(&fm)
        .map(|(p, m)| (p - m) / (2.0 * h))
        .collect()
}

struct Derivatives {
    fx: DMatrix<f64>,
    ftheta: DMatrix<f64>,
    fa: DMatrix<f64>,
}

fn jacobians(plant: &dyn Plant, z: &[f64]) -> Derivatives {
    let d = plant.spec().dims;
    let mut out = Derivatives {
        fx: DMatrix::from_element(d.nx, d.nx, f64::NAN),
        ftheta: DMatrix::from_element(d.nx, d.ntheta, f64::NAN),
        fa: DMatrix::from_element(d.nx, d.na, f64::NAN),
    };
    let (x, rest) = z.split_at(d.nx);
    let (theta, a) = rest.split_at(d.ntheta);
    plant.dynamics_jacobians(x, theta, a, &mut out.fx, &mut out.ftheta, &mut out.fa);
    out
}

/// `[∂f/∂x | ∂f/∂θ | ∂f/∂a]` as one nx×nz matrix, column `k` the derivative in `z_k`.
fn jacobian_in_z(plant: &dyn Plant, z: &[f64]) -> DMatrix<f64> {
    let j = jacobians(plant, z);
    let mut out = DMatrix::zeros(j.fx.nrows(), z.len());
    out.columns_mut(0, j.fx.ncols()).copy_from(&j.fx);
    out.columns_mut(j.fx.ncols(), j.ftheta.ncols())
        .copy_from(&j.ftheta);
    out.columns_mut(j.fx.ncols() + j.ftheta.ncols(), j.fa.ncols())
        .copy_from(&j.fa);
    out
}

fn step_in_z(plant: &dyn Plant, z: &[f64]) -> Vec<f64> {
    let d = plant.spec().dims;
    let (x, rest) = z.split_at(d.nx);
    let (theta, a) = rest.split_at(d.ntheta);
    let mut next = vec![f64::NAN; d.nx];
    plant.step(x, theta, a, &mut next);
    next
}

#[test]
fn dynamics_jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for plant in all_plants() {
        for _ in 0..20 {
            let (x, theta, a) = random_point(plant.as_ref(), &mut rng);
            let z = [x, theta, a].concat();
            let analytic = jacobian_in_z(plant.as_ref(), &z);
            for k in 0..z.len() {
                let numeric = central_difference(&z, k, |z| step_in_z(plant.as_ref(), z));
                for (i, fd) in numeric.iter().enumerate() {
                    let what = format!("{} ∂f{i}/∂z{k}", plant.spec().name);
                    assert_close(&what, analytic[(i, k)], *fd);
                }
            }
        }
    }
}

#[test]
fn dynamics_hessians_match_central_differences_of_jacobians() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for plant in all_plants() {
        let d = plant.spec().dims;
        for _ in 0..20 {
            let mut hessians = vec![DMatrix::from_element(d.nz(), d.nz(), f64::NAN); d.nx];
            let (x, theta, a) = random_point(plant.as_ref(), &mut rng);
            plant.dynamics_hessians(&x, &theta, &a, &mut hessians);
            let z = [x, theta, a].concat();
            for k in 0..z.len() {
                let numeric = central_difference(&z, k, |z| {
                    jacobian_in_z(plant.as_ref(), z).as_slice().to_vec()
                });
                let numeric = DMatrix::from_column_slice(d.nx, d.nz(), &numeric);
                for i in 0..d.nx {
                    for j in 0..d.nz() {
                        let what = format!("{} ∂²f{i}/∂z{j}∂z{k}", plant.spec().name);
                        assert_close(&what, hessians[i][(j, k)], numeric[(i, j)]);
                    }
                }
            }
        }
    }
}

#[test]
fn observation_jacobians_and_hessians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for plant in all_plants() {
        let d = plant.spec().dims;
        let mut gx = DMatrix::from_element(d.ny, d.nx, f64::NAN);
        let mut hessians = vec![DMatrix::from_element(d.nx, d.nx, f64::NAN); d.ny];
        let observe = |x: &[f64]| {
            let mut o = vec![f64::NAN; d.ny];
            plant.observe(x, &mut o);
            o
        };
        let (x, _, _) = random_point(plant.as_ref(), &mut rng);
        plant.observation_jacobian(&x, &mut gx);
        plant.observation_hessians(&x, &mut hessians);
        for k in 0..d.nx {
            let numeric = central_difference(&x, k, observe);
            for (i, fd) in numeric.iter().enumerate() {
                assert_close(
                    &format!("{} ∂g{i}/∂x{k}", plant.spec().name),
                    gx[(i, k)],
                    *fd,
                );
            }
            let numeric = central_difference(&x, k, |x| {
                let mut g = DMatrix::from_element(d.ny, d.nx, f64::NAN);
                plant.observation_jacobian(x, &mut g);
                g.as_slice().to_vec()
            });
            for i in 0..d.ny {
                for j in 0..d.nx {
                    let fd = numeric[i + j * d.ny];
                    assert_close(&format!("∂²g{i}/∂x{j}∂x{k}"), hessians[i][(j, k)], fd);
                }
            }
        }
    }
}

#[test]
fn cartpole_truth_respects_minimum_pole_mass() {
    let plant = build_plant(Domain::Cartpole, Observability::Full).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..2000 {
        let (_, theta) = plant.sample_truth(&mut rng);
        assert!(theta[0] >= 0.1, "drew m_p = {}", theta[0]);
    }
}

#[test]
fn cartpole_upright_has_no_partial_variant() {
    let err = build_plant(Domain::CartpoleUpright, Observability::Partial)
        .err()
        .unwrap();
    assert_eq!(err.field, "observability");
}
