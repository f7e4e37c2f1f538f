//! Physics of aircraft braking for the antiskid project (pure: no IPC, no clock, no files).
//!
//! - [`tyre`]: the Pacejka friction curve of eq. (3), optimal slip and peak friction.
//! - [`runway`]: named surfaces and runways made of segments.
//! - [`params`]: Table 1 parameters.
//! - [`dynamics`]: eq. (1) with loads from the force and moment balance, exact Jacobian.
//! - [`integrator`]: stiff, lock-aware integration over one control period.
//! - [`metrics`]: AC25-7D slip efficiency (eq. 20) and the other braking figures.
//! - [`signals`]: the samples the stages pass to each other (sensor sample, estimate, runway
//!   result) and the MSD variable.
#![forbid(unsafe_code)]

pub mod dynamics;
pub mod integrator;
pub mod metrics;
pub mod params;
pub mod runway;
pub mod signals;
pub mod tyre;

pub use dynamics::{WHEEL_NAMES, WHEELS};
pub use integrator::{IntegratorError, IntegratorSettings, PlantState, advance_period};
pub use params::{AircraftParams, BrakeParams};
pub use runway::{Runway, Segment, SegmentEnd, Surface};
pub use tyre::Pacejka;
