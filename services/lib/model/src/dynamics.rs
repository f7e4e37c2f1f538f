//! Longitudinal braking dynamics of the tricycle-geared aircraft, eq. (1), with the loads
//! derived from its force and moment balance.
//!
//! # Equations
//!
//! Four braked main wheels `i ∈ {lo, li, ri, ro}`, an unbraked nose wheel, body speed `v`:
//!
//! ```text
//! J ω̇_i = r μ_i N_i − T_i                                              (1a)
//! m v̇   = −Σ μ_i N_i − μ_f N_f + F_v − k_x v²                          (1b)
//! Σ N_i + N_f = m g − k_y v²  =: W                                     (1c)
//! Σ μ_i N_i H + Σ N_i a + μ_f N_f H − N_f b = 0                        (1d)
//! λ_i = (v − ω_i r) / v,      η_i = −ω̇_i r / g                          (2)
//! ```
//!
//! Sign convention (eq. 1a): the tyre force `μ_i N_i` spins the wheel up, the brake torque `T_i`
//! slows it down; friction on the body points backwards.
//!
//! (1d) is the pitch-moment balance about the centre of gravity: the tyre forces act at the
//! ground, a height `H` below the c.g., and pitch the nose down, as does the main-gear load at
//! `a` behind the c.g.; the nose-gear load at `b` in front pitches it up. The body's d'Alembert
//! force `m v̇` acts at the c.g. and has no moment about it.
//!
//! # Loads
//!
//! With four equal main-wheel loads `N_i = N_m / 4`, `Σ μ_i N_i = μ̄ N_m` where
//! `μ̄ = (1/4) Σ μ_i` is the **mean** main-wheel friction. (1d) becomes
//! `N_m (a + μ̄ H) = N_f (b − μ_f H)`, and with (1c):
//!
//! ```text
//! D   = a + b + (μ̄ − μ_f) H
//! N_m = W (b − μ_f H) / D,    N_i = N_m / 4
//! N_f = W (a + μ̄ H) / D
//! ```
//!
//! Each wheel has its own friction curve `μ_i(λ_i)`: on a split-μ runway the left and the right
//! gear stand on different surfaces. The balances above are longitudinal and vertical only; the
//! model has no roll or yaw degree of freedom, so the loads stay equal and a left/right
//! difference of brake force `Σ_left μ_i N_i − Σ_right μ_i N_i` turns into a yaw moment about the
//! c.g. that the pilot holds with the nose wheel ([`crate::metrics::Metrics::yaw_moment_peak_nm`] reports it).
//!
//! Eq. (7) as printed has `Σ μ_i` where `μ̄` belongs: four times the friction, which breaks
//! (1d) and moves far too much load to the nose. [`loads`] follows the derivation above and
//! the tests check both (1c) and (1d).
//!
//! # Stiffness
//!
//! `∂ω̇_i/∂ω_i ≈ −r² N_i μ'(λ_i) / (J v)`: the slip time constant `J v / (r² N μ')` is about
//! 1.4 ms at 72 m/s on dry and about 20 µs at 1 m/s, while the control period is 5 ms. Beyond the
//! friction peak `μ' < 0` and the same expression is a growth rate. [`crate::integrator`]
//! handles both; this module only evaluates the right-hand side and its exact Jacobian.
//!
//! # Low speed
//!
//! Slip divides by `v`. The simulation stops at `stop_speed` (1 m/s by default) but every
//! speed-dependent term uses `max(v, V_MIN)` with [`V_MIN`] = 0.05 m/s, so nothing becomes
//! infinite even if a caller integrates further.

use crate::params::AircraftParams;
use crate::tyre::Pacejka;
use nalgebra::{SMatrix, SVector};

/// Number of braked main wheels.
pub const WHEELS: usize = 4;
/// Wheel names, in the order used everywhere: left outer, left inner, right inner, right outer.
pub const WHEEL_NAMES: [&str; WHEELS] = ["lo", "li", "ri", "ro"];
/// Floor on the speed used in the slip and its derivatives (m/s).
pub const V_MIN: f64 = 0.05;

/// The dynamic state the integrator advances: body speed and wheel speeds.
pub type Dyn = SVector<f64, 5>;
/// Its Jacobian.
pub type DynJac = SMatrix<f64, 5, 5>;

/// Vertical loads on the gear (N).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Loads {
    /// Load on each main wheel, `N_m / 4`.
    pub wheel: f64,
    /// Load on the nose gear.
    pub front: f64,
}

/// Slip of a wheel, eq. (2), with the low-speed floor.
#[inline]
pub fn slip(v: f64, omega: f64, r: f64) -> f64 {
    let vs = v.max(V_MIN);
    (vs - omega * r) / vs
}

/// Loads from the force and moment balance with mean main-wheel friction `mu_mean`.
#[inline]
pub fn loads(p: &AircraftParams, v: f64, mu_mean: f64) -> Loads {
    let b = balance(p, v, mu_mean);
    Loads { wheel: b.n_main * 0.25, front: b.n_front }
}

/// The terms of the force and moment balance (module docs): the weight less lift
/// `W = m g − k_y v²`, `1/D` with `D = a + b + (μ̄ − μ_f) H`, and the two gear loads.
#[derive(Clone, Copy, Debug)]
struct Balance {
    weight: f64,
    inv_d: f64,
    n_main: f64,
    n_front: f64,
}

/// One function for the loads of [`loads`] and of [`rhs_evaluation`] (which needs `W` and `1/D`
/// for the Jacobian as well).
#[inline]
fn balance(p: &AircraftParams, v: f64, mu_mean: f64) -> Balance {
    let weight = p.mass_kg * p.gravity_mps2 - p.lift_coeff * v * v;
    let h = p.cg_height_m;
    let inv_d = 1.0 / (p.cg_to_main_axle_m + p.cg_to_nose_axle_m + (mu_mean - p.mu_front) * h);
    Balance {
        weight,
        inv_d,
        n_main: weight * (p.cg_to_nose_axle_m - p.mu_front * h) * inv_d,
        n_front: weight * (p.cg_to_main_axle_m + mu_mean * h) * inv_d,
    }
}

/// Aircraft deceleration `−v̇` (m/s²) when every main wheel brakes at friction `mu` at speed `v`:
/// eq. (1b) with the loads of [`loads`].
pub fn deceleration_at(p: &AircraftParams, v: f64, mu: f64) -> f64 {
    let l = loads(p, v, mu);
    (mu * WHEELS as f64 * l.wheel + p.mu_front * l.front - p.residual_thrust_n + p.drag_coeff * v * v) / p.mass_kg
}

/// Normalised wheel deceleration `η_opt` when every wheel holds slip `λ_opt` (friction `μ_max`)
/// at speed `v`: holding the slip means `ω = (1 − λ_opt) v / r`, so `ω̇ = (1 − λ_opt) v̇ / r` and
/// eq. (2) gives `η_opt = −ω̇ r / g = (1 − λ_opt) a(μ_max) / g`, with `a` from
/// [`deceleration_at`]. It rises slightly as the aircraft slows (less lift, more load).
pub fn optimal_eta(p: &AircraftParams, v: f64, optimal_slip: f64, peak_mu: f64) -> f64 {
    (1.0 - optimal_slip) * deceleration_at(p, v, peak_mu) / p.gravity_mps2
}

/// Everything eq. (1) gives at one instant: frictions, loads and accelerations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Instant {
    pub slip: [f64; WHEELS],
    pub mu: [f64; WHEELS],
    pub loads: Loads,
    /// ω̇_i (rad/s²).
    pub omega_dot: [f64; WHEELS],
    /// v̇ (m/s²).
    pub v_dot: f64,
}

/// Evaluate eq. (1) at speed `v`, wheel speeds `omega` and brake torques `torque`, wheel `i` on
/// `curves[i]`. Wheels flagged in `locked` are held by their brake: `ω̇ = 0`.
pub fn evaluate(
    p: &AircraftParams,
    curves: &[Pacejka; WHEELS],
    v: f64,
    omega: &[f64; WHEELS],
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
) -> Instant {
    let r = p.wheel_radius_m;
    let mut slip_ = [0.0; WHEELS];
    let mut mu = [0.0; WHEELS];
    for i in 0..WHEELS {
        slip_[i] = slip(v, omega[i], r);
        mu[i] = curves[i].mu(slip_[i]);
    }
    let mu_mean = mu.iter().sum::<f64>() / WHEELS as f64;
    let l = loads(p, v, mu_mean);
    let mut omega_dot = [0.0; WHEELS];
    for i in 0..WHEELS {
        omega_dot[i] = if locked[i] { 0.0 } else { (r * mu[i] * l.wheel - torque[i]) / p.wheel_inertia_kgm2 };
    }
    let v_dot = (-mu_mean * WHEELS as f64 * l.wheel - p.mu_front * l.front + p.residual_thrust_n
        - p.drag_coeff * v * v)
        / p.mass_kg;
    Instant { slip: slip_, mu, loads: l, omega_dot, v_dot }
}

/// Right-hand side `f(y)` for `y = [v, ω_lo, ω_li, ω_ri, ω_ro]` and its exact Jacobian `∂f/∂y`.
///
/// Derivation (q any component of y; `p_i = μ'(λ_i)`, `v_s = max(v, V_MIN)`):
///
/// ```text
/// ∂λ_i/∂ω_i = −r / v_s               ∂λ_i/∂v = r ω_i / v_s²   (0 below V_MIN)
/// ∂μ̄/∂q     = (1/4) Σ p_i ∂λ_i/∂q
/// ∂N_m/∂q   = N_m (W_q / W − H μ̄_q / D)       (W_q = −2 k_y v for q = v)
/// ∂N_f/∂q   = N_f W_q / W + H N_m μ̄_q / D
/// ∂ω̇_i/∂q   = (r / J)(p_i ∂λ_i/∂q · N_m/4 + μ_i ∂N_m/∂q / 4)   (0 for a locked wheel)
/// ∂v̇/∂q     = (−μ̄_q N_m − μ̄ ∂N_m/∂q − μ_f ∂N_f/∂q − 2 k_x v δ_qv) / m
/// ```
pub fn rhs_and_jacobian(
    p: &AircraftParams,
    curves: &[Pacejka; WHEELS],
    y: &Dyn,
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
) -> (Dyn, DynJac) {
    let e = rhs_evaluation(p, curves, y, torque, locked);
    (e.f, e.jac)
}

/// `f(y)`, `∂f/∂y` and what they were made of: the wheels' frictions and the loads. The
/// integrator books the energy ledger from them and reuses them at the start of the next
/// sub-step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RhsEvaluation {
    pub f: Dyn,
    pub jac: DynJac,
    /// μ_i(λ_i).
    pub mu: [f64; WHEELS],
    pub loads: Loads,
    /// The structure of the wheel block: for wheels `i ≠ k`,
    /// `∂ω̇_i/∂ω_k = coupling[i] · load_slope[k]`, a wheel's friction moving the others' load
    /// (`coupling[i] = r μ_i / (4 J)`, zero for a locked wheel; `load_slope[k] = ∂N_m/∂ω_k`), and
    /// `∂ω̇_i/∂ω_i` is that product plus the wheel's own slip term. The integrator's Newton solve
    /// uses it ([`crate::integrator`], "Work").
    pub coupling: [f64; WHEELS],
    pub load_slope: [f64; WHEELS],
}

impl RhsEvaluation {
    /// Every field zero: storage for [`rhs_evaluation_into`] to fill.
    pub fn zeroed() -> Self {
        Self {
            f: Dyn::zeros(),
            jac: DynJac::zeros(),
            mu: [0.0; WHEELS],
            loads: Loads { wheel: 0.0, front: 0.0 },
            coupling: [0.0; WHEELS],
            load_slope: [0.0; WHEELS],
        }
    }
}

/// [`rhs_and_jacobian`] with the frictions and loads it used.
pub fn rhs_evaluation(
    p: &AircraftParams,
    curves: &[Pacejka; WHEELS],
    y: &Dyn,
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
) -> RhsEvaluation {
    let mut out = RhsEvaluation::zeroed();
    rhs_evaluation_into(p, curves, y, torque, locked, &mut out);
    out
}

/// [`rhs_evaluation`] into `out` (the integrator's Newton iteration keeps its evaluations in
/// place: copying them by value was a tenth of the plant's instructions).
pub fn rhs_evaluation_into(
    p: &AircraftParams,
    curves: &[Pacejka; WHEELS],
    y: &Dyn,
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
    out: &mut RhsEvaluation,
) {
    let (r, h, j) = (p.wheel_radius_m, p.cg_height_m, p.wheel_inertia_kgm2);
    let v = y[0];
    let vs = v.max(V_MIN);
    let inv_vs = 1.0 / vs;
    let floor_active = v < V_MIN;
    let mut mu = [0.0; WHEELS];
    let mut slope = [0.0; WHEELS];
    // ∂λ_i/∂ω_i is the same for every wheel
    let dl_dw = -r * inv_vs;
    let mut dl_dv = [0.0; WHEELS];
    for i in 0..WHEELS {
        let w = y[i + 1];
        let lam = (vs - w * r) * inv_vs;
        let (m, s) = curves[i].mu_and_slope(lam);
        mu[i] = m;
        slope[i] = s;
        dl_dv[i] = if floor_active { 0.0 } else { r * w * inv_vs * inv_vs };
    }
    let mu_mean = (mu[0] + mu[1] + mu[2] + mu[3]) * 0.25;
    let Balance { weight: wgt, inv_d, n_main, n_front } = balance(p, v, mu_mean);
    let inv_m = 1.0 / p.mass_kg;
    let inv_w = 1.0 / wgt;
    let r_j = r / j;

    let f = &mut out.f;
    f[0] = (-mu_mean * n_main - p.mu_front * n_front + p.residual_thrust_n - p.drag_coeff * v * v) * inv_m;
    for i in 0..WHEELS {
        f[i + 1] = if locked[i] { 0.0 } else { (r * mu[i] * n_main * 0.25 - torque[i]) / j };
    }

    // column q of the Jacobian from ∂λ_i/∂q (`dl`), ∂μ̄/∂q and W_q (`dw`)
    // every entry is written below but a locked wheel's row, which is zero
    let jac = &mut out.jac;
    for i in 0..WHEELS {
        if locked[i] {
            jac.row_mut(i + 1).fill(0.0);
        }
    }
    let mut column = |q: usize, dl: &[f64; WHEELS], dmu_mean: f64, dw: f64, ddrag: f64| {
        let dn_main = n_main * (dw * inv_w - h * dmu_mean * inv_d);
        let dn_front = n_front * dw * inv_w + h * n_main * dmu_mean * inv_d;
        jac[(0, q)] = (-dmu_mean * n_main - mu_mean * dn_main - p.mu_front * dn_front - ddrag) * inv_m;
        for i in 0..WHEELS {
            if !locked[i] {
                jac[(i + 1, q)] = r_j * (slope[i] * dl[i] * n_main + mu[i] * dn_main) * 0.25;
            }
        }
        dn_main
    };
    let dmu_mean_v = (slope[0] * dl_dv[0] + slope[1] * dl_dv[1] + slope[2] * dl_dv[2] + slope[3] * dl_dv[3]) * 0.25;
    column(0, &dl_dv, dmu_mean_v, -2.0 * p.lift_coeff * v, 2.0 * p.drag_coeff * v);
    for k in 0..WHEELS {
        let mut dl = [0.0; WHEELS];
        dl[k] = dl_dw;
        out.load_slope[k] = column(k + 1, &dl, slope[k] * dl_dw * 0.25, 0.0, 0.0);
        out.coupling[k] = if locked[k] { 0.0 } else { r_j * mu[k] * 0.25 };
    }
    out.mu = mu;
    out.loads = Loads { wheel: n_main * 0.25, front: n_front };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 1.
    fn p() -> AircraftParams {
        AircraftParams::default()
    }

    /// Both balances of eq. (1) hold for the derived loads, for any wheel frictions.
    #[test]
    fn loads_satisfy_force_and_moment_balance() {
        for &v in &[0.0, 1.0, 30.0, 72.0, 90.0] {
            for mus in [[0.0; 4], [0.8; 4], [0.1, 0.4, 0.7, 0.2], [0.2, 0.2, 0.19, 0.05]] {
                let mu_mean = mus.iter().sum::<f64>() / 4.0;
                let l = loads(&p(), v, mu_mean);
                let ni = [l.wheel; 4];
                let w = p().mass_kg * p().gravity_mps2 - p().lift_coeff * v * v;
                let vertical = ni.iter().sum::<f64>() + l.front - w;
                let moment = (0..4).map(|i| mus[i] * ni[i]).sum::<f64>() * p().cg_height_m
                    + ni.iter().sum::<f64>() * p().cg_to_main_axle_m
                    + p().mu_front * l.front * p().cg_height_m
                    - l.front * p().cg_to_nose_axle_m;
                assert!(vertical.abs() < 1e-9 * w, "vertical residual {vertical}");
                assert!(moment.abs() < 1e-9 * w, "moment residual {moment} at v {v}, mu {mus:?}");
                assert!(l.wheel > 0.0 && l.front > 0.0);
            }
        }
    }

    /// The printed eq. (7), with Σμ instead of the mean, fails the moment balance.
    #[test]
    fn printed_eq7_with_sum_breaks_the_moment_balance() {
        let mus = [0.8; 4];
        let wrong = loads(&p(), 0.0, mus.iter().sum());
        let moment = 4.0 * 0.8 * wrong.wheel * p().cg_height_m
            + 4.0 * wrong.wheel * p().cg_to_main_axle_m
            + p().mu_front * wrong.front * p().cg_height_m
            - wrong.front * p().cg_to_nose_axle_m;
        assert!(moment.abs() > 1e4, "{moment}");
    }

    #[test]
    fn braking_moves_load_to_the_nose() {
        let static_ = loads(&p(), 0.0, 0.0);
        let braking = loads(&p(), 0.0, 0.8);
        assert!(braking.front > static_.front && braking.wheel < static_.wheel);
        // static share of the main gear: (b − μ_f H)/(a + b − μ_f H)
        let share = 4.0 * static_.wheel / (p().mass_kg * p().gravity_mps2);
        assert!((share - (6.727 - 0.02 * 2.178) / (1.076 + 6.727 - 0.02 * 2.178)).abs() < 1e-12);
    }

    /// The analytic Jacobian agrees with central differences, stable and unstable slip, locked wheels.
    #[test]
    fn jacobian_matches_finite_differences() {
        let torque = [4000.0, 6000.0, 8000.0, 0.0];
        for (v, lam) in [(72.0, [0.05, 0.11, 0.3, 0.0]), (5.0, [0.12, 0.2, 0.9, -0.05]), (1.2, [0.1; 4])] {
            for locked in [[false; 4], [false, true, false, false]] {
                let mut y = Dyn::zeros();
                y[0] = v;
                for i in 0..4 {
                    y[i + 1] = if locked[i] { 0.0 } else { v * (1.0 - lam[i]) / p().wheel_radius_m };
                }
                let (_, jac) = rhs_and_jacobian(&p(), &[Pacejka::DRY; 4], &y, &torque, &locked);
                for q in 0..5 {
                    let h = 1e-6 * y[q].abs().max(1.0);
                    let (mut yp, mut ym) = (y, y);
                    yp[q] += h;
                    ym[q] -= h;
                    let (fp, _) = rhs_and_jacobian(&p(), &[Pacejka::DRY; 4], &yp, &torque, &locked);
                    let (fm, _) = rhs_and_jacobian(&p(), &[Pacejka::DRY; 4], &ym, &torque, &locked);
                    for row in 0..5 {
                        let fd = (fp[row] - fm[row]) / (2.0 * h);
                        let tol = 1e-5 * fd.abs().max(1.0);
                        assert!((jac[(row, q)] - fd).abs() < tol, "v {v} d{row}/d{q}: {} vs {fd}", jac[(row, q)]);
                    }
                }
            }
        }
    }

    #[test]
    fn rhs_agrees_with_evaluate() {
        let omega = [170.0, 160.0, 150.0, 179.0];
        let torque = [5000.0, 6000.0, 7000.0, 100.0];
        let locked = [false; 4];
        let inst = evaluate(&p(), &[Pacejka::WET; 4], 72.0, &omega, &torque, &locked);
        let y = Dyn::from_row_slice(&[72.0, omega[0], omega[1], omega[2], omega[3]]);
        let (f, _) = rhs_and_jacobian(&p(), &[Pacejka::WET; 4], &y, &torque, &locked);
        assert!((f[0] - inst.v_dot).abs() < 1e-12);
        for i in 0..4 {
            assert!((f[i + 1] - inst.omega_dot[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn slip_is_finite_at_zero_speed() {
        assert!(slip(0.0, 0.0, 0.4).is_finite());
        assert_eq!(slip(0.0, 0.0, 0.4), 1.0);
        assert_eq!(slip(10.0, 25.0, 0.4), 0.0);
    }
}
