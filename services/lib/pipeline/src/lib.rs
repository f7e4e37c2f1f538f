//! One control step of the anti-skid loop, written once (pure: no IPC, no clock, no files).
//!
//! The step is four stage objects, each holding its library's state:
//!
//! | stage | input | output | library |
//! |---|---|---|---|
//! | [`PlantStage`] | a [`Delivery`] of the step's command | a [`Row`] of the trace; [`Sensed`] for the next step | `antiskid-plant` (physics, sensors), its brake unit's estimator, identifier and fallback law (`services.fallback_law`) |
//! | [`EstimatorStage`] | the sensor sample | an `Estimate` | `antiskid-estimator` |
//! | [`IdentifierStage`] | the estimate | a `RunwayEstimate` | `antiskid-identifier` |
//! | [`ControllerStage`] | estimate, runway result, the plant's truth | a [`Command`] | `antiskid-nmpc`, `antiskid-reference` |
//!
//! One step: [`PlantStage::sense`] → [`EstimatorStage::update`] → [`IdentifierStage::update`] →
//! [`ControllerStage::command`] → [`PlantStage::apply`]. [`ClosedLoop`] runs the four in one
//! process (`antiskid simulate`); each stage process of `antiskid run` wraps one of them around
//! iceoryx2 and does nothing else, which is why a lockstep run of the processes gives the same
//! trace as `simulate`, bit for bit (tested for every controller in `tests/lockstep.rs`).
//!
//! A stage that gets no usable input (a rejected sample) passes `None` and holds: the estimator
//! its last estimate, the identifier its last verdict, the controller its last command. The plant
//! stage is also the aircraft's brake unit: without a fresh command for
//! `services.fallback_after_periods` periods (at once when a wheel is deep past the friction
//! peak) it brakes with its own estimator, identifier and the tuned MSD-PBM
//! ([`BrakeMode::Fallback`]).
#![forbid(unsafe_code)]

mod closed_loop;
mod controller;
mod estimator;
mod identifier;
mod plant;
mod row;

pub use closed_loop::{ClosedLoop, Run, StepInputs, metrics_of, simulate};
pub use controller::{Command, ControllerStage, nmpc_of};
pub use estimator::EstimatorStage;
pub use identifier::IdentifierStage;
pub use plant::{PlantStage, Sensed, Snapshot};
pub use row::{BrakeMode, CommandKind, Delivery, IntegratorTotals, MonitorRule, Rejection, Row};

#[cfg(test)]
mod tests;
