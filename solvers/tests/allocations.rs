//! BiLQR iterations do not touch the heap: a counting global allocator sees no allocation while
//! a warm-started plan optimises, on every plant and uncertainty measure.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

use domains::{Domain, Observability, Plant, build_plant};
use nalgebra::DVector;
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

#[test]
fn warm_started_plans_do_not_allocate() {
    for (domain, observability) in [
        (Domain::Cartpole, Observability::Full),
        (Domain::Cartpole, Observability::Partial),
        (Domain::Aircraft, Observability::Full),
        (Domain::Aircraft, Observability::Partial),
    ] {
        let plant: Arc<dyn Plant> = Arc::from(build_plant(domain, observability).unwrap());
        let spec = plant.spec().clone();
        for measure in [
            UncertaintyMeasure::Quadratic,
            UncertaintyMeasure::Trace,
            UncertaintyMeasure::Logdet,
        ] {
            let cost = Cost {
                goal: spec.goal.clone(),
                state_weight: DVector::from_element(spec.dims.nx, 1e-3),
                input_weight: DVector::from_element(spec.dims.na, 1e-3),
                terminal_weight: DVector::from_element(spec.dims.nx, 1e-3),
                measure,
                lambda_theta: 1.0,
                lambda_rest: 1e-4,
            };
            let mut bilqr = Bilqr::new(plant.clone(), cost, BilqrSettings::default());
            let b0 = bilqr.belief_vector(&Belief::from_prior(&spec.prior, spec.dims.nx));
            bilqr.optimise(&b0).unwrap();
            let before = allocations();
            let (_, iterations) = bilqr.optimise(&b0).unwrap();
            let allocated = allocations() - before;
            assert_eq!(
                allocated, 0,
                "{} {measure:?}: {allocated} allocations over {iterations} iterations",
                spec.name
            );
        }
    }
}
