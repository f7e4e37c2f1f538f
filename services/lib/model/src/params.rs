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
//! | –      | `main_gear_track_m`    | 4.0 (not in the paper)  | m  |
//! | –      | `main_wheel_spacing_m` | 0.6 (not in the paper)  | m  |
//!
//! The paper gives no lateral gear geometry, which only the yaw moment of unequal brake forces
//! needs ([`crate::metrics`]). The defaults are of the order of a 17-t twin-engine transport
//! with twin-wheel main gears (the ATR 72, of 13–23 t, has a main-gear track of 4.1 m): the two
//! gears' centre lines `main_gear_track_m` apart, the two wheels of a gear `main_wheel_spacing_m`
//! apart.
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
    /// Lateral distance between the centre lines of the left and right main gear (m).
    pub main_gear_track_m: f64,
    /// Lateral distance between the two wheels of one main gear (m).
    pub main_wheel_spacing_m: f64,
}

impl AircraftParams {
    /// Lateral position of each main wheel from the aircraft's centre line, positive to the
    /// right (m), in the order lo, li, ri, ro.
    pub fn wheel_lateral_m(&self) -> [f64; crate::WHEELS] {
        let (g, w) = (0.5 * self.main_gear_track_m, 0.5 * self.main_wheel_spacing_m);
        [-(g + w), -(g - w), g - w, g + w]
    }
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
            main_gear_track_m: 4.0,
            main_wheel_spacing_m: 0.6,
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
