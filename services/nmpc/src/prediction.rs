//! The NMPC prediction model (eq. 8) with exact sensitivities, numerically sound at 5 ms.
//!
//! Eq. (8) is eq. (1) seen from one wheel. The paper discretises the slip equation with one
//! explicit Euler step per 5 ms sample (eq. 9); that is unstable, because the slip time constant
//! `J v / (r² N μ')` is about 1.4 ms at 72 m/s and shrinks as the aircraft slows (a test below
//! shows one Euler step amplifying a slip error). Here each wheel is integrated instead, over
//! each sample, in `substeps` steps of the same L-stable SDIRK2 method the plant uses
//! ([`antiskid_model::integrator`]), on the state `(ω_i, v)`:
//!
//! ```text
//! J ω̇_i = r F(λ_i) − T_i,       F(λ) = μ_s(λ) N(μ_s(λ)),    λ_i = 1 − r ω_i / v
//! m v̇   = −4 F(λ_i) − μ_f N_f − k_x v² + F_v,    N_f = W − 4 N
//! N(μ)  = W (b − μ_f H) / (4 (a + b − μ_f H + μ H))        (eq. 7, corrected: mean friction)
//! ```
//!
//! with the identified surface's curve `μ_s` and the symmetric-wheel assumption: the body and
//! the load transfer respond as if all four wheels were at this wheel's friction (they are
//! controlled to the same reference). On a split runway the other wheels stand on other curves:
//! their friction is taken to move with this wheel's, at the offset `d = μ̄ − μ_i` they have at
//! the sample (each wheel's curve at its estimated slip, [`Frozen::with_offset`]), so the body
//! and the loads see `μ̄ = μ_s(λ_i) + d` and `4 F` above becomes `4 μ̄ N(μ̄)`; `d = 0` when every
//! wheel is on the same curve at the same slip. This keeps what matters for the MSD variable: the wheel
//! deceleration follows the *body's* deceleration, which follows the braking force; freezing
//! the body speed would make the predicted deceleration blind to the torque. The weight
//! `W = m g − k_y v²` is frozen at the sample (a few cm/s of speed change over 15 ms). The
//! wheels are then decoupled: each is a 2-state problem.
//!
//! Outputs at the samples `k + j`, `j = 1..Np`:
//!
//! ```text
//! λ(k+j)  = 1 − r ω(k+j) / v(k+j)
//! η(k+j)  = (1 − λ(k+j)) a(k+j) / g,     a = −v̇ at the end of the sample
//! ε(k+j)  = α λ(k+j) + (1 − α) η(k+j)
//! ```
//!
//! **η here is the quasi-steady wheel deceleration**: the normalised deceleration the wheel has
//! when its slip is held, `ω̇ = (1 − λ) v̇ / r`. This is a deliberate departure from eq. (5),
//! whose instantaneous `η = −(r μ N − T) r / (g J)` also contains the slip-rate term
//! `v λ̇ / g` (since `ω r = (1 − λ) v`). At 72 m/s that term is about 1470 Δλ per 5 ms sample,
//! and on ice the slip settles with a time constant of about 9 ms, longer than a sample: an NMPC
//! whose 15 ms horizon tracks the instantaneous η sees any slip build-up as a huge tracking
//! error and refuses to brake. Measured on the mixed runway with α = 0.5 (`antiskid simulate`,
//! default config): instantaneous η at the end of each sample, stop ratio 3.25 to the oracle and
//! 63 % efficiency (the controller holds about 25 N·m); quasi-steady η, ratio 1.0038 and
//! 99.70 %. The reference
//! `η_opt = (1 − λ_opt) a(μ_max) / g` is the same quasi-steady quantity at the optimum, so the
//! two agree at the set-point.
//!
//! and their sensitivities `∂·/∂T(k+l)` (lower triangular), propagated exactly through the
//! SDIRK stages (forward sensitivity of the discrete map: each stage's Newton matrix
//! `I − hγ ∂f/∂y` also maps the sensitivities). Beyond `Nc` the last torque is held.

use antiskid_model::signals::msd;
use antiskid_model::{AircraftParams, Pacejka};

/// Longest supported horizon.
pub const MAX_HORIZON: usize = 8;

const GAMMA: f64 = 1.0 - core::f64::consts::FRAC_1_SQRT_2;

/// What the prediction holds fixed over the horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frozen {
    pub v0: f64,
    /// `m g − k_y v0²` (N).
    pub weight: f64,
    /// `W (b − μ_f H) / 4` and `a + b − μ_f H`: `N(μ) = load_num / (load_den + μ H)`.
    pub load_num: f64,
    pub load_den: f64,
    pub cg_height: f64,
    /// The mean main-wheel friction minus this wheel's, held over the horizon (module docs).
    pub offset: f64,
}

impl Frozen {
    /// At ground speed `v`.
    pub fn new(p: &AircraftParams, v: f64) -> Self {
        let w = p.mass_kg * p.gravity_mps2 - p.lift_coeff * v * v;
        Self {
            v0: v,
            weight: w,
            load_num: w * (p.cg_to_nose_axle_m - p.mu_front * p.cg_height_m) / 4.0,
            load_den: p.cg_to_main_axle_m + p.cg_to_nose_axle_m - p.mu_front * p.cg_height_m,
            cg_height: p.cg_height_m,
            offset: 0.0,
        }
    }

    /// The same with the other wheels' friction at offset `offset` from this wheel's.
    pub fn with_offset(self, offset: f64) -> Self {
        Self { offset, ..self }
    }

    /// Load on one wheel when all wheels are at friction `mu`.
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
    /// ω(k+j) (rad/s).
    pub omega: [f64; MAX_HORIZON],
    /// ε(k+j).
    pub eps: [f64; MAX_HORIZON],
    /// ∂λ(k+j)/∂T(k+l), row j−1, column l.
    pub dslip: [[f64; MAX_HORIZON]; MAX_HORIZON],
    /// ∂ε(k+j)/∂T(k+l).
    pub deps: [[f64; MAX_HORIZON]; MAX_HORIZON],
}

/// Right-hand side `f = (ω̇, v̇)` and its Jacobian `[[∂ω̇/∂ω, ∂ω̇/∂v], [∂v̇/∂ω, ∂v̇/∂v]]`.
#[inline]
fn rhs(p: &AircraftParams, curve: &Pacejka, fz: &Frozen, w: f64, v: f64, tq: f64) -> ([f64; 2], [[f64; 2]; 2]) {
    let (r, j) = (p.wheel_radius_m, p.wheel_inertia_kgm2);
    let vs = v.max(0.05);
    let lam = 1.0 - r * w / vs;
    let (mu, dmu) = curve.mu_and_slope(lam);
    let mean = mu + fz.offset;
    let den = fz.load_den + mean * fz.cg_height;
    let n = fz.load_num / den;
    let force = mu * n;
    let dforce = n * (1.0 - mu * fz.cg_height / den) * dmu; // dF/dλ
    let dn = -n * fz.cg_height / den * dmu; // dN/dλ
    // the body: 4 μ̄ N(μ̄) and its derivative (4 F and 4 dF/dλ without an offset)
    let (body, dbody) = (4.0 * mean * n, 4.0 * n * (1.0 - mean * fz.cg_height / den) * dmu);
    let (dl_dw, dl_dv) = (-r / vs, if v > 0.05 { r * w / (vs * vs) } else { 0.0 });
    let f_w = (r * force - tq) / j;
    let f_v = -(body + p.mu_front * (fz.weight - 4.0 * n) + p.drag_coeff * v * v - p.residual_thrust_n) / p.mass_kg;
    let dfv = |dl: f64, extra: f64| -(dbody * dl - 4.0 * p.mu_front * dn * dl + extra) / p.mass_kg;
    let jac = [[r / j * dforce * dl_dw, r / j * dforce * dl_dv], [dfv(dl_dw, 0.0), dfv(dl_dv, 2.0 * p.drag_coeff * v)]];
    ([f_w, f_v], jac)
}

/// Solve `(I − c M) x = b` for 2×2 `M`.
#[inline]
fn solve2(c: f64, m: &[[f64; 2]; 2], b: [f64; 2]) -> [f64; 2] {
    let (a00, a01, a10, a11) = (1.0 - c * m[0][0], -c * m[0][1], -c * m[1][0], 1.0 - c * m[1][1]);
    let det = a00 * a11 - a01 * a10;
    [(a11 * b[0] - a01 * b[1]) / det, (a00 * b[1] - a10 * b[0]) / det]
}

/// The brake actuator as the prediction sees it: a first-order valve lag `τ_a Ṫ = T_cmd − T`
/// (`lag_s` = τ_a; 0: the torque is the command) and the torque it applies at the sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Actuator {
    pub lag_s: f64,
    pub torque_nm: f64,
}

impl Actuator {
    /// No lag: the command acts at once.
    pub const NONE: Self = Self { lag_s: 0.0, torque_nm: 0.0 };
}

/// One wheel's prediction model at a sample: the aircraft, the identified curve under the wheel,
/// what is frozen over the horizon, the actuator, the MSD weight `α`, the sample period and the
/// sub-steps per sample.
#[derive(Clone, Copy, Debug)]
pub struct WheelModel<'a> {
    pub p: &'a AircraftParams,
    pub curve: &'a Pacejka,
    pub fz: &'a Frozen,
    pub act: Actuator,
    pub alpha: f64,
    pub dt: f64,
    pub substeps: usize,
}

impl WheelModel<'_> {
    /// The trajectory from slip `slip0` under the commands `torque[0..nc]` for `np` samples,
    /// with its sensitivities (what the QP is built from).
    pub fn predict(&self, slip0: f64, torque: &[f64], np: usize) -> WheelPrediction {
        let [out] = run_lanes::<true, 1>(&[*self], &[slip0], &[torque], np);
        out
    }

    /// The same trajectory without the sensitivities (`dslip`, `deps` stay zero): what the line
    /// search's candidates need. The trajectory is bit-identical to [`WheelModel::predict`]'s.
    pub fn outputs(&self, slip0: f64, torque: &[f64], np: usize) -> WheelPrediction {
        let [out] = run_lanes::<false, 1>(&[*self], &[slip0], &[torque], np);
        out
    }

    /// [`WheelModel::predict`] of several wheels at once, each with its own model, slip and
    /// commands (the same `dt`, sub-steps and number of commands): the results are bit-identical
    /// to one call per wheel; see [`run_lanes`].
    pub fn predict_lanes<const L: usize>(
        models: &[Self; L],
        slip0: &[f64; L],
        torque: &[&[f64]; L],
        np: usize,
    ) -> [WheelPrediction; L] {
        run_lanes::<true, L>(models, slip0, torque, np)
    }

    /// [`WheelModel::outputs`] of several wheels at once (as [`WheelModel::predict_lanes`]).
    pub fn outputs_lanes<const L: usize>(
        models: &[Self; L],
        slip0: &[f64; L],
        torque: &[&[f64]; L],
        np: usize,
    ) -> [WheelPrediction; L] {
        run_lanes::<false, L>(models, slip0, torque, np)
    }

    /// `e^{−τ/τ_a}`, the share of the torque step still to come at `τ` into a sample (0 without
    /// a lag).
    #[inline]
    fn decay(&self, tau: f64) -> f64 {
        if self.act.lag_s > 0.0 { (-tau / self.act.lag_s).exp() } else { 0.0 }
    }
}

/// One stage's Newton result: `Y`, `f(Y)` and `∂f/∂y(Y)`.
type StageResult = ([f64; 2], [f64; 2], [[f64; 2]; 2]);

/// `f` and `∂f/∂y` at the end of a sub-step, and the torque there.
type SubstepEnd = ([f64; 2], [[f64; 2]; 2], f64);

/// Newton on `Y = base + hγ f(Y)` for each lane (wheel) `l` from `guess[l]`, at torque `tq[l]`.
///
/// The lanes are independent; they iterate side by side so that the processor overlaps their
/// dependency chains (each Newton step waits on the Pacejka curve's `atan` and `sincos` and on
/// divisions: one wheel alone leaves most of the core idle). Each lane's arithmetic is exactly
/// the one-lane iteration's.
#[inline]
fn stages<const L: usize>(
    models: &[WheelModel<'_>; L],
    hg: f64,
    base: &[[f64; 2]; L],
    tq: &[f64; L],
    guess: &[[f64; 2]; L],
) -> [StageResult; L] {
    let mut y = *guess;
    let mut out = [([0.0; 2], [0.0; 2], [[0.0; 2]; 2]); L];
    // lanes still iterating, and lanes that converged to a negative wheel speed
    let mut open = [true; L];
    let mut clamp = [false; L];
    for _ in 0..30 {
        let mut any_open = false;
        for l in 0..L {
            if !open[l] {
                continue;
            }
            let m = &models[l];
            let (f, jac) = rhs(m.p, m.curve, m.fz, y[l][0], y[l][1], tq[l]);
            let res = [base[l][0] + hg * f[0] - y[l][0], base[l][1] + hg * f[1] - y[l][1]];
            let dy = solve2(hg, &jac, res);
            y[l][0] += dy[0];
            y[l][1] += dy[1];
            if dy[0].abs() < 1e-12 * (1.0 + y[l][0].abs()) && dy[1].abs() < 1e-12 * (1.0 + y[l][1].abs()) {
                open[l] = false;
                if y[l][0] >= 0.0 {
                    // converged: f at the last step's end by its linearisation (the error is
                    // O(|Δy|²) ≈ 1e-24 relative), which saves one evaluation per stage
                    let f =
                        [f[0] + jac[0][0] * dy[0] + jac[0][1] * dy[1], f[1] + jac[1][0] * dy[0] + jac[1][1] * dy[1]];
                    out[l] = (y[l], f, jac);
                } else {
                    clamp[l] = true;
                }
            } else {
                any_open = true;
            }
        }
        if !any_open {
            break;
        }
    }
    // not converged, or converged to a wheel turning backwards: the wheel speed clamped at zero
    for l in 0..L {
        if open[l] || clamp[l] {
            let m = &models[l];
            y[l][0] = y[l][0].max(0.0);
            let (f, jac) = rhs(m.p, m.curve, m.fz, y[l][0], y[l][1], tq[l]);
            out[l] = (y[l], f, jac);
        }
    }
    out
}

/// The starting guess of a stage `Y = base + hγ f(Y)`: one linearised step from `from`, where
/// `f` and `∂f/∂y` are known, at a torque `dt_q` higher (the torque enters `ω̇` linearly:
/// `−T/J`, `ft = −1/J`); it saves an evaluation.
#[inline]
fn newton_guess(
    hg: f64,
    ft: f64,
    base: [f64; 2],
    from: [f64; 2],
    f: [f64; 2],
    jac: &[[f64; 2]; 2],
    dt_q: f64,
) -> [f64; 2] {
    let res = [base[0] + hg * (f[0] + ft * dt_q) - from[0], base[1] + hg * f[1] - from[1]];
    let d = solve2(hg, jac, res);
    [from[0] + d[0], from[1] + d[1]]
}

/// Predict each lane (wheel) `l` from slip `slip0[l]` under the commands `torque[l][0..nc]` for
/// `np` samples, with the sensitivities if `SENS`; every lane has the same `dt`, sub-steps and
/// `nc`. The lanes advance side by side, sub-step by sub-step ([`stages`]); each lane's result
/// is bit-identical to a one-lane run (a test).
///
/// With a valve lag (`act.lag_s > 0`) the torque within a sample is
/// `T(τ) = u + (T_0 − u) e^{−τ/τ_a}` from the torque `T_0` at its start (the measured one at
/// the first sample), as the plant applies it, and the sensitivities carry `∂T_0/∂u_l` from
/// sample to sample: the actuator's state is part of the model.
fn run_lanes<const SENS: bool, const L: usize>(
    models: &[WheelModel<'_>; L],
    slip0: &[f64; L],
    torque: &[&[f64]; L],
    np: usize,
) -> [WheelPrediction; L] {
    let (dt, substeps) = (models[0].dt, models[0].substeps);
    let nc = torque[0].len();
    debug_assert!(models.iter().all(|m| m.dt == dt && m.substeps == substeps));
    debug_assert!(torque.iter().all(|t| t.len() == nc));
    let h = dt / substeps as f64;
    let hg = h * GAMMA;

    let mut out = [WheelPrediction::default(); L];
    let mut y: [[f64; 2]; L] = core::array::from_fn(|l| {
        let m = &models[l];
        [(1.0 - slip0[l]) * m.fz.v0 / m.p.wheel_radius_m, m.fz.v0]
    });
    let mut sens = [[[0.0_f64; 2]; MAX_HORIZON]; L]; // ∂(ω, v)/∂T(k+l)
    // the actuator torque at the start of the sample and its sensitivities ∂T_0/∂u_l
    let mut a0: [f64; L] = core::array::from_fn(|l| models[l].act.torque_nm);
    let mut da0 = [[0.0_f64; MAX_HORIZON]; L];
    let ft: [f64; L] = core::array::from_fn(|l| -1.0 / models[l].p.wheel_inertia_kgm2);
    // f and ∂f/∂y at the end of the last sub-step, and the torque there
    let mut last: [Option<SubstepEnd>; L] = [None; L];
    for jj in 0..np {
        let active = jj.min(nc - 1); // the command of this sample
        let u: [f64; L] = core::array::from_fn(|l| torque[l][active]);
        // the torque at time τ into the sample, and ∂ω̇/∂u_c there
        let at = |l: usize, tau: f64| {
            if models[l].act.lag_s > 0.0 { u[l] + (a0[l] - u[l]) * models[l].decay(tau) } else { u[l] }
        };
        let ft_at = |l: usize, tau: f64, c: usize| {
            let own = if c == active { 1.0 } else { 0.0 };
            let m = &models[l];
            if m.act.lag_s > 0.0 {
                ft[l] * (own * (1.0 - m.decay(tau)) + da0[l][c] * m.decay(tau))
            } else {
                ft[l] * own
            }
        };
        let mut f_end = [[0.0; 2]; L];
        let mut j_end = [[[0.0; 2]; 2]; L];
        for sub in 0..substeps {
            let tau = sub as f64 * h;
            let t1: [f64; L] = core::array::from_fn(|l| at(l, tau + hg));
            let t2: [f64; L] = core::array::from_fn(|l| at(l, tau + h));
            // each stage's Newton starts from one linearised step from the last known f and
            // ∂f/∂y, which saves an evaluation
            let guess1: [[f64; 2]; L] = core::array::from_fn(|l| match last[l] {
                Some((f, jac, tq)) => newton_guess(hg, ft[l], y[l], y[l], f, &jac, t1[l] - tq),
                None => y[l],
            });
            let s1 = stages(models, hg, &y, &t1, &guess1);
            let base2: [[f64; 2]; L] = core::array::from_fn(|l| {
                let f1 = s1[l].1;
                [y[l][0] + h * (1.0 - GAMMA) * f1[0], y[l][1] + h * (1.0 - GAMMA) * f1[1]]
            });
            let guess2: [[f64; 2]; L] = core::array::from_fn(|l| {
                let (y1, f1, j1) = &s1[l];
                newton_guess(hg, ft[l], base2[l], *y1, *f1, j1, t2[l] - t1[l])
            });
            let s2 = stages(models, hg, &base2, &t2, &guess2);
            for l in 0..L {
                let (_, _, j1) = &s1[l];
                let (y2, f2, j2) = s2[l];
                f_end[l] = f2;
                j_end[l] = j2;
                last[l] = Some((f2, j2, t2[l]));
                for (c, s) in sens[l].iter_mut().enumerate().take(if SENS { nc } else { 0 }) {
                    let (ft1, ft2) = (ft_at(l, tau + hg, c), ft_at(l, tau + h, c));
                    // stage 1: (I − hγ J1) s1 = s + hγ f_T1
                    let s1 = solve2(hg, j1, [s[0] + hg * ft1, s[1]]);
                    // stage 2: (I − hγ J2) s2 = s + h(1−γ)(J1 s1 + f_T1) + hγ f_T2
                    let k1 = [j1[0][0] * s1[0] + j1[0][1] * s1[1] + ft1, j1[1][0] * s1[0] + j1[1][1] * s1[1]];
                    let b2 = [s[0] + h * (1.0 - GAMMA) * k1[0] + hg * ft2, s[1] + h * (1.0 - GAMMA) * k1[1]];
                    *s = solve2(hg, &j2, b2);
                }
                y[l] = y2;
            }
        }
        for l in 0..L {
            let m = &models[l];
            let (r, g) = (m.p.wheel_radius_m, m.p.gravity_mps2);
            if m.act.lag_s > 0.0 {
                let e = m.decay(dt);
                for (c, d) in da0[l].iter_mut().enumerate().take(nc) {
                    *d = if c == active { 1.0 - e } else { 0.0 } + *d * e;
                }
                a0[l] = u[l] + (a0[l] - u[l]) * e;
            }
            let o = &mut out[l];
            let y = y[l];
            let vs = y[1].max(0.05);
            o.slip[jj] = 1.0 - r * y[0] / vs;
            o.omega[jj] = y[0];
            // quasi-steady η: (1 − λ) a / g, a = −v̇
            let eta = (1.0 - o.slip[jj]) * (-f_end[l][1]) / g;
            o.eps[jj] = msd(m.alpha, o.slip[jj], eta);
            for c in 0..if SENS { nc } else { 0 } {
                let (sw, sv) = (sens[l][c][0], sens[l][c][1]);
                o.dslip[jj][c] = -r / vs * sw + r * y[0] / (vs * vs) * sv;
                let da = -(j_end[l][1][0] * sw + j_end[l][1][1] * sv);
                let deta = (-o.dslip[jj][c] * (-f_end[l][1]) + (1.0 - o.slip[jj]) * da) / g;
                o.deps[jj][c] = msd(m.alpha, o.dslip[jj][c], deta);
            }
        }
    }
    out
}

/// [`WheelModel::predict`] with the model's fields as arguments.
#[allow(clippy::too_many_arguments)]
pub fn predict_wheel(
    p: &AircraftParams,
    curve: &Pacejka,
    fz: &Frozen,
    act: Actuator,
    alpha: f64,
    dt: f64,
    substeps: usize,
    slip0: f64,
    torque: &[f64],
    np: usize,
) -> WheelPrediction {
    WheelModel { p, curve, fz, act, alpha, dt, substeps }.predict(slip0, torque, np)
}

#[cfg(test)]
mod tests {
    use super::*;
    use antiskid_model::{Runway, Surface, WHEELS};
    use antiskid_plant::{Plant, PlantSetup};

    fn plant(surface: usize, v0: f64) -> Plant {
        Plant::new(PlantSetup::paper(Runway::uniform(Surface::paper_set(), surface), v0))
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
                let fz0 = Frozen::new(&p, v0);
                let base = p.wheel_radius_m * curve.mu(lam_hold) * fz0.load(curve.mu(lam_hold));
                for _ in 0..40 {
                    pl.step(&[base; WHEELS]).expect("the period integrates");
                }
                let torques = [base * 1.08, base * 0.92, base * 1.04];
                let st = *pl.state();
                let slips = pl.truth().slip;
                let fz = Frozen::new(&p, st.v);
                let pred = predict_wheel(&p, &curve, &fz, Actuator::NONE, 0.5, 0.005, 10, slips[0], &torques, 3);
                let mut s = st;
                for j in 0..3 {
                    s = pl.setup().predict(&s, &[torques[j]; WHEELS]).unwrap();
                    let lam = antiskid_model::dynamics::slip(s.v, s.omega[0], p.wheel_radius_m);
                    assert!(
                        (pred.slip[j] - lam).abs() < 2e-3,
                        "surface {surface} v {v0} j {j}: {} vs {lam}",
                        pred.slip[j]
                    );
                }
            }
        }
    }

    /// With a valve lag the prediction follows a plant with the same lag, from the torque the
    /// actuator applies at the sample; without the lag in the model it does not.
    #[test]
    fn with_a_valve_lag_the_predicted_slip_follows_the_plant() {
        let p = AircraftParams::default();
        let curve = Pacejka::WET;
        let lag = 0.02;
        for v0 in [60.0, 15.0] {
            let mut setup = PlantSetup::paper(Runway::uniform(Surface::paper_set(), 1), v0);
            setup.brake.actuator_time_constant_s = lag;
            let mut pl = Plant::new(setup);
            let fz0 = Frozen::new(&p, v0);
            let base = p.wheel_radius_m * curve.mu(0.05) * fz0.load(curve.mu(0.05));
            for _ in 0..60 {
                pl.step(&[base; WHEELS]).expect("the period integrates");
            }
            // a step down and back up: the actuator is still far from the first command
            let torques = [base * 0.6, base * 1.1, base * 1.1];
            let st = *pl.state();
            let fz = Frozen::new(&p, st.v);
            let slip0 = pl.truth().slip[0];
            let act = Actuator { lag_s: lag, torque_nm: st.torque[0] };
            let with = predict_wheel(&p, &curve, &fz, act, 0.5, 0.005, 10, slip0, &torques, 3);
            let without = predict_wheel(&p, &curve, &fz, Actuator::NONE, 0.5, 0.005, 10, slip0, &torques, 3);
            let mut s = st;
            let mut miss_without = 0.0_f64;
            for j in 0..3 {
                s = pl.setup().predict(&s, &[torques[j]; WHEELS]).unwrap();
                let lam = antiskid_model::dynamics::slip(s.v, s.omega[0], p.wheel_radius_m);
                assert!((with.slip[j] - lam).abs() < 2e-3, "v {v0} j {j}: {} vs {lam}", with.slip[j]);
                miss_without = miss_without.max((without.slip[j] - lam).abs());
            }
            assert!(miss_without > 5e-3, "v {v0}: the lag should matter here ({miss_without})");
        }
    }

    /// The sensitivities are the derivatives of the discrete prediction (central differences),
    /// with and without a valve lag.
    #[test]
    fn sensitivities_match_finite_differences() {
        let p = AircraftParams::default();
        let curve = Pacejka::DRY;
        let lagging = Actuator { lag_s: 0.02, torque_nm: 9000.0 };
        for ((v0, slip0), act) in
            [(72.0, 0.05), (30.0, 0.11), (4.0, 0.08)].into_iter().flat_map(|c| [(c, Actuator::NONE), (c, lagging)])
        {
            let fz = Frozen::new(&p, v0);
            let torques = [6000.0, 7000.0, 6500.0];
            let pred = predict_wheel(&p, &curve, &fz, act, 0.3, 0.005, 10, slip0, &torques, 3);
            for l in 0..3 {
                let d = 1.0;
                let (mut tp, mut tm) = (torques, torques);
                tp[l] += d;
                tm[l] -= d;
                let a = predict_wheel(&p, &curve, &fz, act, 0.3, 0.005, 10, slip0, &tp, 3);
                let b = predict_wheel(&p, &curve, &fz, act, 0.3, 0.005, 10, slip0, &tm, 3);
                for j in 0..3 {
                    let fd_s = (a.slip[j] - b.slip[j]) / (2.0 * d);
                    let fd_e = (a.eps[j] - b.eps[j]) / (2.0 * d);
                    let tol = |x: f64| 1e-4 * x.abs() + 1e-10;
                    assert!(
                        (pred.dslip[j][l] - fd_s).abs() < tol(fd_s),
                        "v {v0} dλ{j}/dT{l}: {} vs {fd_s}",
                        pred.dslip[j][l]
                    );
                    assert!(
                        (pred.deps[j][l] - fd_e).abs() < tol(fd_e),
                        "v {v0} dε{j}/dT{l}: {} vs {fd_e}",
                        pred.deps[j][l]
                    );
                    if l > j {
                        assert_eq!(pred.dslip[j][l], 0.0, "causality");
                    }
                }
            }
        }
    }

    /// Four wheels predicted side by side give, bit for bit, what each gives alone: different
    /// curves, speeds, slips (one past the peak, one locking: its stage clamps the wheel speed at
    /// zero), valve lags and plans, with and without sensitivities.
    #[test]
    fn wheels_predicted_side_by_side_are_bit_identical_to_one_at_a_time() {
        let p = AircraftParams::default();
        let curves = [Pacejka::DRY, Pacejka::WET, Pacejka::ICE, Pacejka::DRY];
        let fz = [
            Frozen::new(&p, 72.0),
            Frozen::new(&p, 20.0).with_offset(0.05),
            Frozen::new(&p, 3.0),
            Frozen::new(&p, 0.7),
        ];
        let acts = [
            Actuator::NONE,
            Actuator { lag_s: 0.02, torque_nm: 4000.0 },
            Actuator::NONE,
            Actuator { lag_s: 0.005, torque_nm: 9000.0 },
        ];
        let slip0 = [0.05, 0.11, 0.4, 0.9];
        let plans =
            [[9000.0, 9500.0, 9200.0], [3000.0, 2500.0, 2800.0], [2000.0, 2100.0, 2050.0], [30000.0, 30000.0, 0.0]];
        let models: [WheelModel; 4] = core::array::from_fn(|i| WheelModel {
            p: &p,
            curve: &curves[i],
            fz: &fz[i],
            act: acts[i],
            alpha: 0.3 + 0.1 * i as f64,
            dt: 0.005,
            substeps: 4,
        });
        let torque: [&[f64]; 4] = core::array::from_fn(|i| &plans[i][..]);
        let together = WheelModel::predict_lanes(&models, &slip0, &torque, 3);
        let outputs = WheelModel::outputs_lanes(&models, &slip0, &torque, 3);
        for i in 0..4 {
            assert_eq!(together[i], models[i].predict(slip0[i], torque[i], 3), "wheel {i}");
            assert_eq!(outputs[i], models[i].outputs(slip0[i], torque[i], 3), "wheel {i}");
            assert_eq!(together[i].slip, outputs[i].slip, "wheel {i}");
        }
        assert!(together[3].omega[0] == 0.0, "the locking wheel's case is covered: {:?}", together[3].omega);
    }

    /// The paper's explicit Euler step of eq. (9) at 5 ms diverges where this model does not.
    #[test]
    fn explicit_euler_at_5ms_is_unstable_but_the_sdirk_prediction_is_not() {
        let p = AircraftParams::default();
        let curve = Pacejka::DRY;
        let v = 20.0;
        let fz = Frozen::new(&p, v);
        let lam_eq = 0.05;
        let n = fz.load(curve.mu(lam_eq));
        let torque = p.wheel_radius_m * curve.mu(lam_eq) * n;
        // Euler on the slip equation, dominant terms of eq. (4): λ' = (r / (v J)) (T − r μ N)
        let euler = |lam: f64| {
            let n = fz.load(curve.mu(lam));
            lam + 0.005 * p.wheel_radius_m / (v * p.wheel_inertia_kgm2)
                * (torque - p.wheel_radius_m * curve.mu(lam) * n)
        };
        let e0 = 0.002;
        let e1 = euler(lam_eq + e0) - lam_eq;
        assert!(e1.abs() > 2.0 * e0, "one Euler step should amplify the error: {e0} -> {e1}");
        let pred = predict_wheel(&p, &curve, &fz, Actuator::NONE, 1.0, 0.005, 10, lam_eq + 0.01, &[torque; 3], 3);
        assert!((pred.slip[2] - lam_eq).abs() < 1e-3, "{:?}", pred.slip);
    }
}
