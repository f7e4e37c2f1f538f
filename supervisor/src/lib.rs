//! The `antiskid` program's library: the supervisor of `run` ([`run`]), the outputs ([`output`]),
//! the campaign, benchmarks, profile, plots and the PBM tuning. The closed loop itself is
//! `antiskid_pipeline`; the binary in `main.rs` is the command line around all of it.
#![forbid(unsafe_code)]

pub mod batch;
pub mod bench;
pub mod campaign;
pub mod console;
pub mod faults;
pub mod montecarlo;
pub mod noise_study;
pub mod output;
pub mod plots;
pub mod profile;
pub mod run;
pub mod suite;
pub mod tune;
