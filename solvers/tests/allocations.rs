//! BiLQR iterations do not touch the heap: a counting global allocator sees no allocation while
//! a warm-started plan optimises, on every plant and uncertainty measure, and on a belief large
//! enough for the backward pass's other path.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

use domains::{BilinearPlant, Domain, Observability, Plant, build_plant};
use nalgebra::{DMatrix, DVector};
use solvers::{Belief, Bilqr, BilqrSettings, Cost, UncertaintyMeasure};

struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

/// Two plans from the prior: the first sizes what it sizes, the second must not allocate.
fn assert_second_plan_does_not_allocate(
    plant: &Arc<dyn Plant>,
    measure: UncertaintyMeasure,
    settings: BilqrSettings,
) {
    let spec = plant.spec();
    let cost = Cost {
        goal: spec.goal.clone(),
        state_weight: DVector::from_element(spec.dims.nx, 1e-3),
        input_weight: DVector::from_element(spec.dims.na, 1e-3),
        terminal_weight: DVector::from_element(spec.dims.nx, 1e-3),
        measure,
        lambda_theta: 1.0,
        lambda_rest: 1e-4,
    };
    let mut bilqr = Bilqr::new(plant.clone(), cost, settings);
    let b0 = bilqr.belief_vector(&Belief::from_prior(&spec.prior, spec.dims.nx));
    bilqr.optimise(&b0);
    let before = allocations();
    let (_, iterations) = bilqr.optimise(&b0);
    let allocated = allocations() - before;
    assert_eq!(
        allocated, 0,
        "{} {measure:?}: {allocated} allocations over {iterations} iterations",
        spec.name
    );
}

#[test]
fn warm_started_plans_do_not_allocate() {
    for (domain, observability) in [
        (Domain::Cartpole, Observability::Full),
        (Domain::Cartpole, Observability::Partial),
        (Domain::Aircraft, Observability::Full),
        (Domain::Aircraft, Observability::Partial),
    ] {
        let plant: Arc<dyn Plant> = Arc::from(build_plant(domain, observability).unwrap());
        for measure in [
            UncertaintyMeasure::Quadratic,
            UncertaintyMeasure::Trace,
            UncertaintyMeasure::Logdet,
        ] {
            assert_second_plan_does_not_allocate(&plant, measure, BilqrSettings::default());
        }
    }
}

/// From n = 20 the backward pass multiplies by the covariance block through `G`.
#[test]
fn plans_on_large_beliefs_do_not_allocate() {
    let plant: Arc<dyn Plant> = Arc::new(BilinearPlant::synthetic(4, 2, 16, 7));
    let settings = BilqrSettings {
        max_iterations: 2,
        ..BilqrSettings::default()
    };
    assert_second_plan_does_not_allocate(&plant, UncertaintyMeasure::Quadratic, settings);
}

/// A plant written once (`domains::SmoothPlant`, here the cart-pole): its step, observation and
/// every derivative, the third included, stay on the stack.
#[test]
fn a_smooth_plants_derivatives_do_not_allocate() {
    let plant = build_plant(Domain::Cartpole, Observability::Partial).unwrap();
    let dims = plant.spec().dims;
    let (x, theta, a) = ([0.1, 1.2, -0.3, 0.4], [2.0], [1.5]);
    let mut next = [0.0; 4];
    let mut observed = [0.0; 2];
    let (mut fx, mut ftheta, mut fa) = (
        DMatrix::zeros(dims.nx, dims.nx),
        DMatrix::zeros(dims.nx, dims.ntheta),
        DMatrix::zeros(dims.nx, dims.na),
    );
    let mut gx = DMatrix::zeros(dims.ny, dims.nx);
    let mut hessians = vec![DMatrix::zeros(dims.nz(), dims.nz()); dims.nx];
    let mut observation_hessians = vec![DMatrix::zeros(dims.nx, dims.nx); dims.ny];
    let weights = DMatrix::from_element(dims.nx, dims.n(), 0.5);
    let mut third = DMatrix::zeros(dims.nz(), dims.nz());
    let before = allocations();
    plant.step(&x, &theta, &a, &mut next);
    plant.observe(&x, &mut observed);
    plant.dynamics_jacobians(&x, &theta, &a, &mut fx, &mut ftheta, &mut fa);
    plant.observation_jacobian(&x, &mut gx);
    plant.dynamics_hessians(&x, &theta, &a, &mut hessians);
    plant.observation_hessians(&x, &mut observation_hessians);
    plant
        .weighted_jacobian_hessian(&x, &theta, &a, &weights, &mut third)
        .unwrap();
    assert_eq!(allocations() - before, 0);
    assert!(third.iter().any(|v| *v != 0.0));
}
