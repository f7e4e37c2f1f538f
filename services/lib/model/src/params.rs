//! Aircraft and brake parameters (Table 1 of the paper as defaults).
//!
//! | symbol | field                  | Table 1 / default | unit     |
//! |--------|------------------------|-------------------|----------|
//! | m      | `mass_kg`              | 17 256            | kg       |
//! | H      | `cg_height_m`          | 2.178             | m        |
//! | b      | `cg_to_nose_axle_m`    | 6.727             | m        |
//! | a      | `cg_to_main_axle_m`    | 1.076             | m        |
//! | r      | `wheel_radius_m`       | 0.4               | m        |
//! | J      | `wheel_inertia_kgm2`   | 1.885             | kg·m²    |
//! | k_x    | `drag_coeff`           | 0.1027            | N·s²/m²  |
//! | k_y    | `lift_coeff`           | 0.6               | N·s²/m²  |
//! | μ_f    | `mu_front`             | 0.02 (not in the paper) | –  |
//! | F_v    | `residual_thrust_n`    | 0 (not in the paper)    | N  |
//! | g      | `gravity_mps2`         | 9.81 (not in the paper) | m/s² |
//! | v0     | initial speed (config `initial.speed_mps`) | 72 | m/s |
//! | T_max  | `BrakeParams::max_torque_nm` | 138 000     | N·m      |
//!
//! The paper prints `h` for the c.g.–front-axle distance in Table 1 and `b` in eq. (1); they are
//! the same length.

use serde::{Deserialize, Serialize};

/// Airframe, gear and wheel parameters of eq. (1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AircraftParams {
    pub mass_kg: f64,
    pub cg_height_m: f64,
    pub cg_to_nose_axle_m: f64,
    pub cg_to_main_axle_m: f64,
    pub wheel_radius_m: f64,
    pub wheel_inertia_kgm2: f64,
    pub drag_coeff: f64,
    pub lift_coeff: f64,
    pub mu_front: f64,
    pub residual_thrust_n: f64,
    pub gravity_mps2: f64,
}

impl Default for AircraftParams {
    fn default() -> Self {
        Self {
            mass_kg: 17256.0,
            cg_height_m: 2.178,
            cg_to_nose_axle_m: 6.727,
            cg_to_main_axle_m: 1.076,
            wheel_radius_m: 0.4,
            wheel_inertia_kgm2: 1.885,
            drag_coeff: 0.1027,
            lift_coeff: 0.6,
            mu_front: 0.02,
            residual_thrust_n: 0.0,
            gravity_mps2: 9.81,
        }
    }
}

/// The brake actuator: torque limit and optional first-order lag of the hydraulic valve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BrakeParams {
    /// Upper limit of the brake torque, `0 ≤ T ≤ T_max` (N·m).
    pub max_torque_nm: f64,
    /// Time constant of the first-order valve lag `τ_a Ṫ = T_cmd − T` (s); 0 turns it off.
    pub actuator_time_constant_s: f64,
}

impl Default for BrakeParams {
    fn default() -> Self {
        Self { max_torque_nm: 138_000.0, actuator_time_constant_s: 0.0 }
    }
}
