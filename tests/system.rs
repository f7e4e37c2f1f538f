//! The system tests, one test binary: each file of `tests/` is a module here, so the whole tier
//! links once (a test binary per file linked the workspace a dozen times over; see
//! ARCHITECTURE.md, "Test tiers"). Every test keeps its own run prefix and scratch directory, so
//! they run side by side as before. Pick one file's tests by its module path, e.g.
//! `cargo test --release -p antiskid --test system lockstep::`.

mod common;

mod adversarial;
mod architecture;
mod bench_smoke;
mod campaign_smoke;
mod cli;
mod closed_loop;
mod convergence;
mod faults;
mod lockstep;
mod montecarlo;
mod shared_machine;
