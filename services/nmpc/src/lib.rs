//! Controllers of section III and the paper's baselines (pure: no IPC, no clock, no files).
//!
//! - [`prediction`]: the prediction model of eq. (8), integrated soundly at 5 ms, with exact
//!   sensitivities.
//! - [`qp`]: the per-sample QP (eqs. 14–17): per wheel a dense block, solved by the structured
//!   solver of [`dense`] (checked; clarabel when its check fails) or by clarabel (built once,
//!   updated in place).
//! - [`nmpc`]: MSD-NMPC (and slip-NMPC with α = 1) by SQP: real-time iteration or
//!   iterate-to-convergence.
//! - [`feedback`]: output feedback: the measured ε corrects the slip the prediction starts from.
//! - [`pbm`]: MSD-PBM, eq. (19).
#![forbid(unsafe_code)]

pub mod dense;
pub mod feedback;
pub mod nmpc;
pub mod pbm;
pub mod prediction;
pub mod qp;

#[cfg(test)]
mod tests;
