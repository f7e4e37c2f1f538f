//! The NMPC step allocates nothing with the structured QP solver (`qp_solver = "structured"`,
//! the default), on every sample of a braking sequence: fresh plans, surface changes, the
//! locked-wheel release and the low-speed cap. The allocator of this test binary counts every
//! allocation (`stats_alloc`); clarabel, the reference solver, allocates in its solve, which the
//! same count shows.
//!
//! The allocator counts the allocations of every thread, so this binary runs without libtest's
//! harness (`harness = false` in `Cargo.toml`): under libtest the harness's main thread books the
//! test it has just spawned (a map entry, a timeout queue) while the test runs, and on a busy
//! host that landed inside the measured region now and then (4 allocations, 2 runs in 150 with
//! both cores loaded; CI failed on it once). Here the measuring thread is the only thread.

use antiskid_model::signals::{Estimate, RunwayEstimate, WheelRunway};
use antiskid_model::{AircraftParams, Surface, WHEELS};
use antiskid_nmpc::nmpc::{Nmpc, NmpcConfig, QpSolver};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn runway(surface: usize) -> RunwayEstimate {
    let s = &Surface::paper_set()[surface];
    let w = WheelRunway {
        surface,
        theta: [s.curve.theta1, s.curve.theta2, s.curve.theta3],
        optimal_slip: s.optimal_slip,
        eta_opt: 0.3,
        eps_ref: 0.0,
    };
    RunwayEstimate::of_wheels(0, 0.0, true, (None, None), [w; WHEELS], 0)
}

/// Allocations over 300 samples of a sequence that visits every branch of the step, after the
/// first sample (which may build what the controller keeps).
fn allocations(solver: QpSolver) -> usize {
    let cfg = NmpcConfig { qp_solver: solver, ..NmpcConfig::default() };
    let mut nmpc = Nmpc::new(cfg, AircraftParams::default(), 138_000.0, 0.0, 0.75, 0.005);
    let runways = [runway(0), runway(1), runway(2)];
    let mut fallbacks = 0;
    let mut step = |nmpc: &mut Nmpc, k: u64| {
        let v = 70.0 - 0.23 * k as f64; // down to 1 m/s: the low-speed cap
        let surface = [0, 1, 2][(k as usize / 60) % 3]; // surface changes
        let lock = k % 97 == 50; // a wheel past the release slip
        let slip = [if lock { 0.8 } else { 0.08 + 0.0001 * (k % 7) as f64 }, 0.09, 0.1, 0.11];
        let est = Estimate { step: k, v_mps: v, slip, eta: [0.3; WHEELS], load_wheel_n: 1.5e5, ..Estimate::default() };
        let out = nmpc.command(&est, &runways[surface]);
        fallbacks += out.checked_fallbacks;
        std::hint::black_box(out);
    };
    step(&mut nmpc, 0);
    let region = Region::new(GLOBAL);
    for k in 1..300 {
        step(&mut nmpc, k);
    }
    let allocations = region.change().allocations;
    eprintln!("{solver:?}: {allocations} allocations, {fallbacks} samples solved by clarabel after a failed check");
    allocations
}

fn main() {
    assert_eq!(allocations(QpSolver::Structured), 0, "the NMPC step with the structured solver allocated");
    // the count is live: clarabel allocates in its solve
    assert!(allocations(QpSolver::Clarabel) > 0, "the count missed clarabel's allocations");
    eprintln!("test the_nmpc_step_allocates_nothing_with_the_structured_solver ... ok");
}
