//! The NMPC prediction model (eq. 8) with exact sensitivities, numerically sound at 5 ms.
//!
//! Eq. (8) is eq. (1) seen from one wheel. The paper discretises the slip equation with one
//! explicit Euler step per 5 ms sample (eq. 9); that is unstable, because the slip time constant
//! `J v / (r² N μ')` is about 1.4 ms at 72 m/s and shrinks as the aircraft slows. Here each wheel
//! is integrated instead, over each sample, in `substeps` steps of the same L-stable SDIRK2
//! method the plant uses ([`antiskid_model::integrator`]), on the wheel speed
//!
//! ```text
//! ω̇_i = (r μ_s(λ_i) N − T_i) / J,      λ_i = 1 − r ω_i / v(t),
//! ```
//!
//! with the identified surface's curve `μ_s`, the load `N(μ_s(λ_i))` of eq. (7) (corrected: mean
//! friction) evaluated as if all four wheels were at this wheel's friction (they are controlled
//! to the same reference), and the body speed `v(t) = v_k − a t`, `a` the model deceleration at
//! the wheels' current mean friction. Over 15 ms the speed changes by a few cm/s, so freezing
//! the deceleration costs nothing measurable; the load, on the other hand, moves with the
//! friction (load transfer) and matters near the friction peak, where the slip is most
//! sensitive to the torque. This decouples the wheels: each is a scalar problem.
//!
//! Outputs at the samples `k + j`, `j = 1..Np`:
//!
//! ```text
//! λ(k+j)  = 1 − r ω(k+j) / v(k+j)
//! η̄(k+j)  = (ω(k+j−1) − ω(k+j)) r / (g Δt)     mean deceleration over the sample,
//!                                              what the estimator measures (backward difference)
//! ε(k+j)  = α λ(k+j) + (1 − α) η̄(k+j)
//! ```
//!
//! and their sensitivities to the torques `∂·/∂T(k+l)` (lower triangular), propagated exactly
//! through the SDIRK stages (forward sensitivity of the discrete map), which is what the SQP
//! linearisation needs. Beyond `Nc` the last torque is held.

use antiskid_model::dynamics::deceleration_at;
use antiskid_model::{AircraftParams, Pacejka};

/// Longest supported horizon.
pub const MAX_HORIZON: usize = 8;

const GAMMA: f64 = 1.0 - core::f64::consts::FRAC_1_SQRT_2;

/// What the prediction needs to know about the aircraft at sample `k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frozen {
    pub v0: f64,
    pub decel: f64,
    /// `W (b − μ_f H)` and `a + b − μ_f H` of the load formula at `v0`: `N_i(μ) = A / (4 (B + μ H))`.
    pub load_num: f64,
    pub load_den: f64,
    pub cg_height: f64,
}

impl Frozen {
    /// Speed, deceleration and load law for wheels at slips `slips` on `curve` at speed `v`.
    pub fn new(p: &AircraftParams, curve: &Pacejka, v: f64, slips: &[f64; 4]) -> Self {
        let mu_mean = slips.iter().map(|&l| curve.mu(l)).sum::<f64>() / 4.0;
        let w = p.mass_kg * p.gravity_mps2 - p.lift_coeff * v * v;
        Self {
            v0: v,
            decel: deceleration_at(p, v, mu_mean),
            load_num: w * (p.cg_to_nose_axle_m - p.mu_front * p.cg_height_m) / 4.0,
            load_den: p.cg_to_main_axle_m + p.cg_to_nose_axle_m - p.mu_front * p.cg_height_m,
            cg_height: p.cg_height_m,
        }
    }

    /// Load on one wheel when all wheels are at friction `mu` (eq. 7 corrected).
    #[inline]
    pub fn load(&self, mu: f64) -> f64 {
        self.load_num / (self.load_den + mu * self.cg_height)
    }
}

/// One wheel's predicted trajectory and sensitivities.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelPrediction {
    /// λ(k+j), j = 1..Np (index j−1).
    pub slip: [f64; MAX_HORIZON],
    /// ε(k+j).
    pub eps: [f64; MAX_HORIZON],
    /// ∂λ(k+j)/∂T(k+l), row j−1, column l.
    pub dslip: [[f64; MAX_HORIZON]; MAX_HORIZON],
    /// ∂ε(k+j)/∂T(k+l).
    pub deps: [[f64; MAX_HORIZON]; MAX_HORIZON],
}

/// Predict one wheel from slip `slip0` under torques `torque[0..nc]` for `np` samples.
#[allow(clippy::too_many_arguments)]
pub fn predict_wheel(
    p: &AircraftParams,
    curve: &Pacejka,
    fz: &Frozen,
    alpha: f64,
    dt: f64,
    substeps: usize,
    slip0: f64,
    torque: &[f64],
    np: usize,
) -> WheelPrediction {
    let (r, j_w, g) = (p.wheel_radius_m, p.wheel_inertia_kgm2, p.gravity_mps2);
    let nc = torque.len();
    let h = dt / substeps as f64;
    let speed = |t: f64| (fz.v0 - fz.decel * t).max(0.05);
    // f(ω, t, T) and ∂f/∂ω; d(μ N(μ))/dμ = N (1 − μ H / (B + μ H))
    let rhs = |w: f64, t: f64, tq: f64| {
        let v = speed(t);
        let (mu, dmu) = curve.mu_and_slope(1.0 - r * w / v);
        let den = fz.load_den + mu * fz.cg_height;
        let n = fz.load_num / den;
        let dforce = n * (1.0 - mu * fz.cg_height / den);
        ((r * mu * n - tq) / j_w, -(r / j_w) * dforce * dmu * r / v)
    };
    // solve Y = base + hγ f(Y, t, T) by Newton
    let stage = |base: f64, t: f64, tq: f64, guess: f64| {
        let mut y = guess;
        for _ in 0..30 {
            let (f, fw) = rhs(y, t, tq);
            let dy = -(y - base - h * GAMMA * f) / (1.0 - h * GAMMA * fw);
            y += dy;
            if dy.abs() < 1e-12 * (1.0 + y.abs()) {
                break;
            }
        }
        (y.max(0.0), rhs(y.max(0.0), t, tq))
    };

    let mut out = WheelPrediction::default();
    let mut w = (1.0 - slip0) * fz.v0 / r;
    let mut s = [0.0; MAX_HORIZON]; // ∂ω/∂T(k+l)
    let mut t = 0.0;
    let mut w_prev = w;
    let mut s_prev = s;
    for jj in 0..np {
        let tq = torque[jj.min(nc - 1)];
        let active = jj.min(nc - 1); // the torque that acts in this sample
        for _ in 0..substeps {
            let (y1, (f1, fw1)) = stage(w, t + GAMMA * h, tq, w);
            let base2 = w + h * (1.0 - GAMMA) * f1;
            let (y2, (_, fw2)) = stage(base2, t + h, tq, y1);
            for l in 0..nc {
                let ft = if l == active { -1.0 / j_w } else { 0.0 };
                let s1 = (s[l] + h * GAMMA * ft) / (1.0 - h * GAMMA * fw1);
                let s2 = (s[l] + h * (1.0 - GAMMA) * (fw1 * s1 + ft) + h * GAMMA * ft) / (1.0 - h * GAMMA * fw2);
                s[l] = s2;
            }
            w = y2;
            t += h;
        }
        let v = speed(t);
        out.slip[jj] = 1.0 - r * w / v;
        let eta = (w_prev - w) * r / (g * dt);
        out.eps[jj] = alpha * out.slip[jj] + (1.0 - alpha) * eta;
        for l in 0..nc {
            out.dslip[jj][l] = -r / v * s[l];
            let deta = (s_prev[l] - s[l]) * r / (g * dt);
            out.deps[jj][l] = alpha * out.dslip[jj][l] + (1.0 - alpha) * deta;
        }
        w_prev = w;
        s_prev = s;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use antiskid_model::{BrakeParams, IntegratorSettings, Runway, Surface, WHEELS};
    use antiskid_plant::{Plant, PlantSetup};

    fn plant(surface: usize, v0: f64) -> Plant {
        Plant::new(PlantSetup {
            aircraft: AircraftParams::default(),
            brake: BrakeParams::default(),
            integrator: IntegratorSettings::default(),
            runway: Runway::uniform(Surface::paper_set(), surface),
            control_period_s: 0.005,
            initial_speed_mps: v0,
        })
    }

    /// The predicted slip follows the plant's over the horizon, at high and low speed, on each
    /// surface, for torque sequences that move the slip by several hundredths.
    #[test]
    fn predicted_slip_follows_the_plant() {
        let p = AircraftParams::default();
        for surface in 0..3 {
            let curve = Surface::paper_set()[surface].curve;
            for v0 in [72.0, 20.0, 3.0] {
                let mut pl = plant(surface, v0);
                // the torque that holds half the optimal slip, quasi-statically
                let lam_hold = 0.5 * curve.optimal_slip();
                let fz0 = Frozen::new(&p, &curve, v0, &[lam_hold; 4]);
                let base = p.wheel_radius_m * curve.mu(lam_hold) * fz0.load(curve.mu(lam_hold));
                for _ in 0..40 {
                    pl.step(&[base; WHEELS]);
                }
                let torques = [base * 1.08, base * 0.92, base * 1.04];
                let st = *pl.state();
                let slips = pl.truth().slip;
                let fz = Frozen::new(&p, &curve, st.v, &slips);
                let pred = predict_wheel(&p, &curve, &fz, 0.5, 0.005, 10, slips[0], &torques, 3);
                let mut s = st;
                for j in 0..3 {
                    s = pl.predict(&s, &[torques[j]; WHEELS]);
                    let lam = antiskid_model::dynamics::slip(s.v, s.omega[0], p.wheel_radius_m);
                    assert!((pred.slip[j] - lam).abs() < 2e-3, "surface {surface} v {v0} j {j}: {} vs {lam}", pred.slip[j]);
                }
            }
        }
    }

    /// The sensitivities are the derivatives of the discrete prediction (central differences).
    #[test]
    fn sensitivities_match_finite_differences() {
        let p = AircraftParams::default();
        let curve = Pacejka::DRY;
        for (v0, slip0) in [(72.0, 0.05), (30.0, 0.11), (4.0, 0.08)] {
            let fz = Frozen::new(&p, &curve, v0, &[slip0; 4]);
            let torques = [6000.0, 7000.0, 6500.0];
            let pred = predict_wheel(&p, &curve, &fz, 0.3, 0.005, 10, slip0, &torques, 3);
            for l in 0..3 {
                let d = 1.0;
                let (mut tp, mut tm) = (torques, torques);
                tp[l] += d;
                tm[l] -= d;
                let a = predict_wheel(&p, &curve, &fz, 0.3, 0.005, 10, slip0, &tp, 3);
                let b = predict_wheel(&p, &curve, &fz, 0.3, 0.005, 10, slip0, &tm, 3);
                for j in 0..3 {
                    let fd_s = (a.slip[j] - b.slip[j]) / (2.0 * d);
                    let fd_e = (a.eps[j] - b.eps[j]) / (2.0 * d);
                    let tol = |x: f64| 1e-4 * x.abs() + 1e-10;
                    assert!((pred.dslip[j][l] - fd_s).abs() < tol(fd_s), "v {v0} dλ{j}/dT{l}: {} vs {fd_s}", pred.dslip[j][l]);
                    assert!((pred.deps[j][l] - fd_e).abs() < tol(fd_e), "v {v0} dε{j}/dT{l}: {} vs {fd_e}", pred.deps[j][l]);
                    if l > j {
                        assert_eq!(pred.dslip[j][l], 0.0, "causality");
                    }
                }
            }
        }
    }

    /// The paper's explicit Euler step of eq. (9) at 5 ms diverges where this model does not.
    #[test]
    fn explicit_euler_at_5ms_is_unstable_but_the_sdirk_prediction_is_not() {
        let p = AircraftParams::default();
        let curve = Pacejka::DRY;
        let v = 20.0;
        let mut fz = Frozen::new(&p, &curve, v, &[0.05; 4]);
        fz.decel = 0.0;
        let lam_eq = 0.05;
        let n = fz.load(curve.mu(lam_eq));
        let torque = p.wheel_radius_m * curve.mu(lam_eq) * n;
        // Euler on the slip equation, dominant terms of eq. (4): λ' = (r / (v J)) (T − r μ N)
        let euler = |lam: f64| {
            let n = fz.load(curve.mu(lam));
            lam + 0.005 * p.wheel_radius_m / (v * p.wheel_inertia_kgm2) * (torque - p.wheel_radius_m * curve.mu(lam) * n)
        };
        let e0 = 0.002;
        let e1 = euler(lam_eq + e0) - lam_eq;
        assert!(e1.abs() > 2.0 * e0, "one Euler step should amplify the error: {e0} -> {e1}");
        let pred = predict_wheel(&p, &curve, &fz, 1.0, 0.005, 10, lam_eq + 0.01, &[torque; 3], 3);
        assert!((pred.slip[2] - lam_eq).abs() < 1e-3, "{:?}", pred.slip);
    }
}
