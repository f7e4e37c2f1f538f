//! Stiff, lock-aware integration of eq. (1) over one control period.
//!
//! # Method
//!
//! The brake torque command is held over each control period `Δt` (5 ms); with the optional
//! valve lag the applied torque follows `T(τ) = T_cmd + (T_0 − T_cmd) e^{−τ/τ_a}` exactly, so it
//! is a known function of time inside the period and adds no state to solve for.
//!
//! Inside the period the state `y = [v, ω_lo, ω_li, ω_ri, ω_ro]` is advanced in sub-steps of at
//! most `max_substep_s` by the two-stage, second-order, L-stable SDIRK method of Alexander
//! (γ = 1 − 1/√2, stiffly accurate):
//!
//! ```text
//! Y1 = y_n + h γ f(t_n + γh, Y1)
//! Y2 = y_n + h (1 − γ) f(t_n + γh, Y1) + h γ f(t_n + h, Y2),     y_{n+1} = Y2
//! ```
//!
//! each stage solved by Newton's method with the exact Jacobian of
//! [`crate::dynamics::rhs_and_jacobian`]. L-stability keeps the method stable for the fast
//! stable slip mode at every speed (time constant 1.4 ms at 72 m/s, 20 µs at 1 m/s).
//!
//! **Beyond the friction peak** the slip mode is *unstable* (growth rate
//! `g = −r² N μ'(λ)/(J v) > 0`). An implicit method with `h g` large would damp that growth
//! away and could hold a wheel in the unstable region that in reality locks. So the sub-step is
//! also limited to `h ≤ unstable_resolution / g` (0.2 by default: five steps per e-folding)
//! whenever a free wheel has `g > 0`, down to `min_substep_s`.
//!
//! **Locking.** A wheel whose speed would go negative inside a sub-step is locked: its speed is
//! set to zero at the start of the sub-step (the remaining `½ J ω²`, tiny by then, is booked as
//! brake work) and the sub-step is redone with `ω̇ = 0` for that wheel. A locked wheel stays at
//! zero while the brake holds it, `T ≥ r μ(1) N_i`, and is released otherwise.
//!
//! **Energy ledger.** Alongside the state the integrator accumulates, with the method's own
//! quadrature weights, the work dissipated by tyre slip `Σ μ_i N_i (v − r ω_i)`, by the brakes
//! `Σ T_i ω_i`, by nose-wheel rolling friction `μ_f N_f v` and by drag `k_x v³`, and the work of
//! residual thrust `F_v v`. Their sum equals the loss of kinetic energy
//! `½ m v² + ½ J Σ ω²` up to the integration error (tested).
//!
//! The runway surface is looked up at the start of each sub-step.
//!
//! **Work.** Each Newton iteration evaluates eq. (1) and its Jacobian once and solves the 5 × 5
//! system `(I − hγ J) Δ = −G` by factors that use its structure (the wheels couple only through
//! the load: a diagonal-plus-rank-one wheel block bordered by the body's row and column, solved
//! by a 2 × 2 Schur complement: `Newton5`). Three things keep the evaluations to about one per
//! stage:
//!
//! - A stage starts from one Newton step taken from the last evaluation: stage 1 from the one at
//!   the sub-step's start, stage 2 from stage 1's, with that evaluation's factors (the torque
//!   enters `ω̇_i` linearly, `−T_i / J`, so the stage's own torque needs no evaluation). That
//!   guess is mostly already within the tolerance, so one iteration confirms it.
//! - A converged stage takes `f` at its value from the linearisation at the last iterate,
//!   `f + J Δ` (error `O(|Δ|²)`, `|Δ| < 1e-13` relative: below rounding), so the stage equation
//!   holds exactly and no final evaluation is made; its Jacobian, frictions and loads are the
//!   last iterate's (1e-13 relative off), which the energy ledger books.
//! - When the next sub-step starts from the same wheel speeds (no wheel clamped or locked) on the
//!   same segment, the last stage's evaluation and factors start it: its unlock test, growth-rate
//!   limit and stage-1 guess.
//!
//! On the default stop this made 218 797 Newton iterations (435 637 before, with a guess of the
//! sub-step's start and a final evaluation per stage; the stop moved by less than 1e-9 m, every
//! trace column by less than 1e-11 relative). Convergence of the sub-step
//! (`antiskid simulate` of the default stop, `max_substep_s` halved from 1 ms to 0.0625 ms):
//! 730.70907, 730.70839, 730.70822, 730.70817, 730.70816 m, the differences falling by 4 per
//! halving (second order); the default 0.25 ms is within 0.05 mm of the limit.
//!
//! The stages are solved in place (`Stage`) and the Newton matrix by its structure; both
//! left the default stop's trace the same to the bit (with Gaussian elimination and partial
//! pivoting before, and results returned by value) and took the simulation's instructions from
//! 9.70 to 7.35 G (callgrind, `antiskid simulate` with its reference stops).

use crate::dynamics::{Dyn, RhsEvaluation, WHEELS, rhs_evaluation_into, slip};
use crate::params::{AircraftParams, BrakeParams};
use crate::runway::Runway;
use crate::tyre::Pacejka;

/// Work done on the aircraft since the start of braking (J).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyLedger {
    /// Dissipated by tyre slip.
    pub tyre_slip_j: f64,
    /// Dissipated in the brakes.
    pub brake_j: f64,
    /// Dissipated by nose-wheel rolling friction.
    pub nose_rolling_j: f64,
    /// Dissipated by aerodynamic drag.
    pub drag_j: f64,
    /// Added by residual thrust.
    pub thrust_j: f64,
}

impl EnergyLedger {
    /// Net energy taken out of the aircraft.
    pub fn net_dissipated_j(&self) -> f64 {
        self.tyre_slip_j + self.brake_j + self.nose_rolling_j + self.drag_j - self.thrust_j
    }
}

/// The complete physical state of the aircraft and its brakes at a control-period boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantState {
    /// Control step index `k`; `t = k Δt`.
    pub step: u64,
    /// Time since the start of braking (s).
    pub t: f64,
    /// Distance travelled (m).
    pub x: f64,
    /// Aircraft ground speed (m/s).
    pub v: f64,
    /// Main-wheel angular speeds (rad/s), order lo, li, ri, ro.
    pub omega: [f64; WHEELS],
    /// Brake torque the actuator applies at this instant (N·m).
    pub torque: [f64; WHEELS],
    /// Wheels held at zero speed by their brake.
    pub locked: [bool; WHEELS],
    /// Index of the runway segment in force.
    pub segment: usize,
    pub energy: EnergyLedger,
}

impl PlantState {
    /// Wheels free-rolling at `ω = v0 / r`, no torque, first segment.
    pub fn initial(p: &AircraftParams, v0: f64) -> Self {
        Self {
            step: 0,
            t: 0.0,
            x: 0.0,
            v: v0,
            omega: [v0 / p.wheel_radius_m; WHEELS],
            torque: [0.0; WHEELS],
            locked: [false; WHEELS],
            segment: 0,
            energy: EnergyLedger::default(),
        }
    }

    /// Kinetic energy of body and main wheels (J).
    pub fn kinetic_energy(&self, p: &AircraftParams) -> f64 {
        0.5 * p.mass_kg * self.v * self.v + 0.5 * p.wheel_inertia_kgm2 * self.omega.iter().map(|w| w * w).sum::<f64>()
    }
}

/// Integrator settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegratorSettings {
    /// Largest sub-step (s).
    pub max_substep_s: f64,
    /// Upper bound on `h · g` for an unstable (beyond-peak) wheel mode with growth rate `g`.
    pub unstable_resolution: f64,
    /// Smallest sub-step (s): bounds the work per period.
    pub min_substep_s: f64,
}

impl Default for IntegratorSettings {
    fn default() -> Self {
        Self { max_substep_s: 2.5e-4, unstable_resolution: 0.2, min_substep_s: 1e-6 }
    }
}

impl IntegratorSettings {
    /// The same settings with every step bound halved (for convergence studies).
    pub fn halved(&self) -> Self {
        Self {
            max_substep_s: self.max_substep_s / 2.0,
            unstable_resolution: self.unstable_resolution / 2.0,
            min_substep_s: self.min_substep_s / 2.0,
        }
    }
}

/// Work counters of one control period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PeriodStats {
    pub substeps: u32,
    pub newton_iterations: u32,
    /// Sub-steps redone because a wheel locked inside them.
    pub lock_redos: u32,
    /// Stage solves that hit the iteration limit and were retried with half the step.
    pub newton_failures: u32,
}

const GAMMA: f64 = 1.0 - core::f64::consts::FRAC_1_SQRT_2;
const NEWTON_MAX: u32 = 25;
const NEWTON_TOL: f64 = 1e-13;

/// Applied torque at time `tau` into the period.
#[inline]
fn torque_at(start: &[f64; WHEELS], cmd: &[f64; WHEELS], lag_s: f64, tau: f64) -> [f64; WHEELS] {
    if lag_s <= 0.0 {
        return *cmd;
    }
    let e = (-tau / lag_s).exp();
    let mut t = [0.0; WHEELS];
    for i in 0..WHEELS {
        t[i] = cmd[i] + (start[i] - cmd[i]) * e;
    }
    t
}

/// Powers for the energy ledger at a stage value `y`, from the evaluation of eq. (1) there.
#[inline]
fn powers(p: &AircraftParams, y: &Dyn, at: &RhsEvaluation, torque: &[f64; WHEELS]) -> [f64; 5] {
    let v = y[0];
    let r = p.wheel_radius_m;
    let l = at.loads;
    let mut tyre = 0.0;
    let mut brake = 0.0;
    for i in 0..WHEELS {
        tyre += at.mu[i] * l.wheel * (v - r * y[i + 1]);
        brake += torque[i] * y[i + 1];
    }
    [tyre, brake, p.mu_front * l.front * v, p.drag_coeff * v * v * v, p.residual_thrust_n * v]
}

/// The 5 × 5 Newton matrix `M = I − hγ J` factored by its structure, kept for the solves that
/// share `M`: a stage's Newton step and the next stage's starting guess (module docs, "Work").
///
/// Unknowns `x = [x_v, x_1 … x_4]`. Row 0 (the body) is dense. A wheel row `i` has
/// `M_i0 x_v + d_i x_i + u_i S = b_i` with `S = Σ_k c_k x_k`: the wheels couple only through the
/// load, `J_ik = coupling_i · load_slope_k` for `i ≠ k` ([`RhsEvaluation`]), so the wheel block is
/// `diag(d) + u cᵀ` with `u_i = −hγ coupling_i`, `c = load_slope` and `d_i = M_ii − u_i c_i`.
/// Then `x_i = (b_i − M_i0 x_v − u_i S) / d_i`, and `(x_v, S)` solve the 2 × 2 system
///
/// ```text
/// (M_00 − Σ M_0i M_i0 / d_i) x_v − (Σ M_0i u_i / d_i) S = b_0 − Σ M_0i b_i / d_i
/// (Σ c_i M_i0 / d_i) x_v + (1 + Σ c_i u_i / d_i) S     = Σ c_i b_i / d_i
/// ```
///
/// No pivoting is needed: `d_i ≥ 1` for a wheel on the stable side of its curve, `d_i ≈ 1 − hγ g`
/// with `hγ g ≤ γ · unstable_resolution` beyond the peak, 1 for a locked wheel. The four
/// divisions are independent, where Gaussian elimination on the dense matrix chained five (with
/// the pivot search it took 30 % of the plant's instructions).
#[derive(Clone, Copy, Debug)]
struct Newton5 {
    /// `1 / d_i`.
    q: [f64; WHEELS],
    /// `M_i0`, `M_0i`, `u_i`, `c_i`.
    m_i0: [f64; WHEELS],
    m_0i: [f64; WHEELS],
    u: [f64; WHEELS],
    c: [f64; WHEELS],
    /// The 2 × 2 system in `(x_v, S)`: `[[g00, g01], [g10, g11]]`, and `1 / det`.
    g: [[f64; 2]; 2],
    inv_det: f64,
}

impl Newton5 {
    /// Placeholder factors, overwritten by [`Newton5::factor`] before use.
    const UNSET: Self = Self {
        q: [0.0; WHEELS],
        m_i0: [0.0; WHEELS],
        m_0i: [0.0; WHEELS],
        u: [0.0; WHEELS],
        c: [0.0; WHEELS],
        g: [[0.0; 2]; 2],
        inv_det: 0.0,
    };

    /// The factors of `I − hg J` for the evaluation `e`; `None` if they are not usable.
    #[cfg(test)]
    fn of(e: &RhsEvaluation, hg: f64) -> Option<Self> {
        let mut m = Self::UNSET;
        m.factor(e, hg).then_some(m)
    }

    /// Factor `I − hg J` of the evaluation `e` in place; `false` if a `d_i` or the 2 × 2
    /// determinant is zero or not finite (the factors are then not usable).
    #[inline]
    fn factor(&mut self, e: &RhsEvaluation, hg: f64) -> bool {
        let jac = &e.jac;
        let mut g = [[1.0 - hg * jac[(0, 0)], 0.0], [0.0, 1.0]];
        for i in 0..WHEELS {
            let (m_i0, m_0i) = (-hg * jac[(i + 1, 0)], -hg * jac[(0, i + 1)]);
            let (u, c) = (-hg * e.coupling[i], e.load_slope[i]);
            let d = 1.0 - hg * jac[(i + 1, i + 1)] - u * c;
            let q = 1.0 / d;
            g[0][0] -= m_0i * m_i0 * q;
            g[0][1] -= m_0i * u * q;
            g[1][0] += c * m_i0 * q;
            g[1][1] += c * u * q;
            (self.q[i], self.m_i0[i], self.m_0i[i], self.u[i], self.c[i]) = (q, m_i0, m_0i, u, c);
        }
        let det = g[0][0] * g[1][1] - g[0][1] * g[1][0];
        self.g = g;
        self.inv_det = 1.0 / det;
        det != 0.0 && self.inv_det.is_finite() && self.q.iter().all(|q| q.is_finite())
    }

    /// `M⁻¹ b`.
    #[inline]
    fn solve(&self, b: &Dyn) -> Dyn {
        let (mut r0, mut r1) = (b[0], 0.0);
        for i in 0..WHEELS {
            let qb = self.q[i] * b[i + 1];
            r0 -= self.m_0i[i] * qb;
            r1 += self.c[i] * qb;
        }
        let g = &self.g;
        let xv = (g[1][1] * r0 - g[0][1] * r1) * self.inv_det;
        let sum = (g[0][0] * r1 - g[1][0] * r0) * self.inv_det;
        let mut x = Dyn::zeros();
        x[0] = xv;
        for i in 0..WHEELS {
            x[i + 1] = self.q[i] * (b[i + 1] - self.m_i0[i] * xv - self.u[i] * sum);
        }
        x
    }
}

/// A solved stage: its value `Y`, eq. (1) evaluated there (its `f` at `Y` itself, the rest at
/// the last iterate) and the factors of its Newton matrix. The integrator keeps three of them
/// and solves into them in place (module docs, "Work"): they are a few hundred bytes each, and
/// moving them by value cost a tenth of the plant's instructions in copies.
#[derive(Clone, Copy, Debug)]
struct Stage {
    y: Dyn,
    e: RhsEvaluation,
    lu: Newton5,
}

impl Stage {
    /// Placeholder contents, overwritten by [`solve_stage`] before use.
    fn unset() -> Self {
        Self { y: Dyn::zeros(), e: RhsEvaluation::zeroed(), lu: Newton5::UNSET }
    }
}

/// Solve the stage equation `Y = base + hg f(Y)` by Newton's method from `guess` into `out`.
/// Returns the iterations; `None` if Newton does not converge (`out` is then not usable).
#[allow(clippy::too_many_arguments)]
fn solve_stage(
    p: &AircraftParams,
    curves: &[Pacejka; WHEELS],
    base: &Dyn,
    hg: f64,
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
    guess: Dyn,
    out: &mut Stage,
) -> Option<u32> {
    out.y = guess;
    for it in 1..=NEWTON_MAX {
        rhs_evaluation_into(p, curves, &out.y, torque, locked, &mut out.e);
        let g = out.y - base - out.e.f * hg;
        if !out.lu.factor(&out.e, hg) {
            return None;
        }
        let dy = out.lu.solve(&(-g));
        out.y += dy;
        // (f64::max would pass over a NaN: a non-finite iterate is a failure)
        if out.y.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut err = 0.0_f64;
        for q in 0..5 {
            err = err.max(dy[q].abs() / (1.0 + out.y[q].abs()));
        }
        if err < NEWTON_TOL {
            // f at the converged value by the linearisation from the last iterate: its error is
            // O(|Δy|²), |Δy| < 1e-13 relative, far below rounding; with it the stage equation
            // `Y = base + hγ f` holds exactly. The Jacobian, frictions and loads stay those of
            // the last iterate (1e-13 relative off: the energy ledger, the growth-rate limit).
            out.e.f += out.e.jac * dy;
            return Some(it);
        }
    }
    None
}

/// The starting guess of the stage `Y = base + hγ f(Y)` at torque `torque`: one Newton step
/// from `from`, where eq. (1) was evaluated (`at`) at torque `made_at`, with `lu` the factors of
/// `I − hγ J` of that evaluation. The torque enters only `ω̇_i = (… − T_i) / J`, linearly, so
/// `f` at the stage's torque follows without an evaluation; the guess spares the stage one
/// evaluation of eq. (1).
#[allow(clippy::too_many_arguments)]
#[inline]
fn predicted(
    p: &AircraftParams,
    base: &Dyn,
    hg: f64,
    from: &Dyn,
    at: &RhsEvaluation,
    lu: &Newton5,
    made_at: &[f64; WHEELS],
    torque: &[f64; WHEELS],
    locked: &[bool; WHEELS],
) -> Dyn {
    let mut f = at.f;
    for i in 0..WHEELS {
        if !locked[i] {
            f[i + 1] -= (torque[i] - made_at[i]) / p.wheel_inertia_kgm2;
        }
    }
    let d = lu.solve(&(f * hg + base - from));
    if d.iter().all(|v| v.is_finite()) { from + d } else { *from }
}

/// What the evaluation at the end of a sub-step (its last stage's, kept in a [`Stage`]) was made
/// for: the segment and locks, the torque it was made at and the `hγ` of its factors.
#[derive(Clone, Copy, Debug)]
struct AtEnd {
    segment: usize,
    locked: [bool; WHEELS],
    torque: [f64; WHEELS],
    hg: f64,
}

/// Why a period could not be integrated.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum IntegratorError {
    /// A stage solve did not converge even at `min_substep_s` (a non-finite state, or parameters
    /// far outside the model's range).
    #[error("the plant integrator's Newton iteration failed at the minimum sub-step (t = {t_s} s, v = {v_mps} m/s)")]
    NewtonFailed { t_s: f64, v_mps: f64 },
    /// The state to advance is not finite.
    #[error("the plant state at t = {t_s} s is not finite (v = {v_mps} m/s)")]
    NonFinite { t_s: f64, v_mps: f64 },
}

/// Advance `state` by one control period `dt` with brake command `cmd` (already limited to
/// `[0, T_max]` by the caller), on `runway`. On an error `state` is partly advanced: callers that
/// go on keep a copy (as `Plant::step` does).
pub fn advance_period(
    p: &AircraftParams,
    brake: &BrakeParams,
    runway: &Runway,
    settings: &IntegratorSettings,
    dt: f64,
    cmd: &[f64; WHEELS],
    state: &mut PlantState,
) -> Result<PeriodStats, IntegratorError> {
    let mut stats = PeriodStats::default();
    let finite = [state.t, state.x, state.v].iter().chain(&state.omega).chain(&state.torque).all(|v| v.is_finite());
    if !finite || cmd.iter().any(|t| !t.is_finite()) {
        return Err(IntegratorError::NonFinite { t_s: state.t, v_mps: state.v });
    }
    let t0 = state.t;
    let torque0 = state.torque;
    let lag = brake.actuator_time_constant_s;
    let r = p.wheel_radius_m;
    let mut tau = 0.0_f64;
    let mut h_cap = settings.max_substep_s;
    // the evaluation at the end of the last sub-step (`slots[cur]`, made for `at_end`): the start
    // of the next one, if nothing (segment, clamped or locked wheel) changed in between
    let mut at_end: Option<AtEnd> = None;
    let mut slots = [Stage::unset(); 2];
    let mut cur = 0;
    // the first stage, and eq. (1) at the sub-step's start with its factors where the last
    // sub-step's end does not serve
    let mut first = Stage::unset();
    let mut fresh = RhsEvaluation::zeroed();
    let mut fresh_lu = Newton5::UNSET;
    while dt - tau > 1e-12 {
        state.segment = runway.advance(state.segment, t0 + tau, state.x);
        let curves = runway.curves(state.segment);
        let t_start = torque_at(&torque0, cmd, lag, tau);

        let mut y0 = Dyn::zeros();
        y0[0] = state.v;
        for i in 0..WHEELS {
            y0[i + 1] = state.omega[i];
        }
        let (end, next) = {
            let [s0, s1] = &mut slots;
            if cur == 0 { (&*s0, s1) } else { (&*s1, s0) }
        };
        let reused = at_end.filter(|meta| end.y == y0 && meta.segment == state.segment);

        // locked wheels stay locked while the brake holds them
        let mu_now = match &reused {
            Some(_) => end.e.mu,
            None => core::array::from_fn(|i| curves[i].mu(slip(state.v, state.omega[i], r))),
        };
        let mu_mean_now = mu_now.iter().sum::<f64>() / 4.0;
        let n_wheel = crate::dynamics::loads(p, state.v, mu_mean_now).wheel;
        for i in 0..WHEELS {
            if state.locked[i] && t_start[i] < r * curves[i].mu(1.0) * n_wheel {
                state.locked[i] = false;
            }
        }

        // step size: the cap, the rest of the period, the unstable-mode limit
        let mut h = h_cap.min(dt - tau);
        // eq. (1) at the sub-step's start, and the torque it was evaluated at
        let start = reused.filter(|meta| meta.locked == state.locked);
        let (e0, e0_torque) = match start {
            Some(meta) => (&end.e, meta.torque),
            None => {
                rhs_evaluation_into(p, &curves, &y0, &t_start, &state.locked, &mut fresh);
                (&fresh, t_start)
            }
        };
        for i in 0..WHEELS {
            let growth = e0.jac[(i + 1, i + 1)];
            if !state.locked[i] && growth > 0.0 {
                h = h.min(settings.unstable_resolution / growth);
            }
        }
        h = h.max(settings.min_substep_s).min(dt - tau);

        let t1 = torque_at(&torque0, cmd, lag, tau + GAMMA * h);
        let t2 = torque_at(&torque0, cmd, lag, tau + h);
        let hg = h * GAMMA;
        // the factors of the Newton matrix at the start: the last stage's when its step was this one
        let lu0 = match start {
            Some(meta) if meta.hg == hg => Some(&end.lu),
            _ => fresh_lu.factor(e0, hg).then_some(&fresh_lu),
        };
        let mut locked = state.locked;
        let mut extra_brake_j = 0.0;
        let converged = loop {
            // (after a wheel locked inside the sub-step, y0 and the locks are not e0's)
            let guess1 = match lu0 {
                Some(lu) if locked == state.locked => predicted(p, &y0, hg, &y0, e0, lu, &e0_torque, &t1, &locked),
                _ => y0,
            };
            let Some(n1) = solve_stage(p, &curves, &y0, hg, &t1, &locked, guess1, &mut first) else { break false };
            let base2 = y0 + first.e.f * (h * (1.0 - GAMMA));
            let guess2 = predicted(p, &base2, hg, &first.y, &first.e, &first.lu, &t1, &t2, &locked);
            let Some(n2) = solve_stage(p, &curves, &base2, hg, &t2, &locked, guess2, next) else { break false };
            stats.newton_iterations += n1 + n2;
            // a free wheel that would turn backwards locks: redo the sub-step with it held
            let mut relock = false;
            for i in 0..WHEELS {
                if !locked[i] && (first.y[i + 1] < 0.0 || next.y[i + 1] < 0.0) {
                    locked[i] = true;
                    extra_brake_j += 0.5 * p.wheel_inertia_kgm2 * y0[i + 1] * y0[i + 1];
                    y0[i + 1] = 0.0;
                    relock = true;
                }
            }
            if relock {
                stats.lock_redos += 1;
                continue;
            }
            break true;
        };
        if !converged {
            // Newton failed: retry this sub-step with half the step (bounded by min_substep)
            stats.newton_failures += 1;
            if h <= settings.min_substep_s {
                return Err(IntegratorError::NewtonFailed { t_s: t0 + tau, v_mps: state.v });
            }
            h_cap = (h / 2.0).max(settings.min_substep_s);
            continue;
        }
        h_cap = settings.max_substep_s;
        let (y1, y2) = (&first.y, &next.y);

        // energy ledger with the method's quadrature weights
        let w1 = h * (1.0 - GAMMA);
        let w2 = h * GAMMA;
        let p1 = powers(p, y1, &first.e, &t1);
        let p2 = powers(p, y2, &next.e, &t2);
        let e = &mut state.energy;
        e.tyre_slip_j += w1 * p1[0] + w2 * p2[0];
        e.brake_j += w1 * p1[1] + w2 * p2[1] + extra_brake_j;
        e.nose_rolling_j += w1 * p1[2] + w2 * p2[2];
        e.drag_j += w1 * p1[3] + w2 * p2[3];
        e.thrust_j += w1 * p1[4] + w2 * p2[4];

        state.x += w1 * y1[0] + w2 * y2[0];
        state.v = y2[0];
        for i in 0..WHEELS {
            state.omega[i] = if locked[i] { 0.0 } else { y2[i + 1].max(0.0) };
        }
        state.locked = locked;
        at_end = Some(AtEnd { segment: state.segment, locked, torque: t2, hg });
        cur = 1 - cur;
        tau += h;
        stats.substeps += 1;
    }
    state.step += 1;
    state.t = state.step as f64 * dt;
    state.torque = torque_at(&torque0, cmd, lag, dt);
    state.segment = runway.advance(state.segment, state.t, state.x);
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{DynJac, rhs_evaluation};
    use crate::runway::{Runway, Surface};

    /// The structured factors solve `(I − hγ J) x = b` as nalgebra's LU of the dense matrix
    /// does, on evaluations of eq. (1) at random states: every surface under each wheel, speeds
    /// from 0.02 to 90 m/s (below and above the slip's low-speed floor), slips from −0.1 to 1
    /// (past the peak, where a wheel's mode is unstable), locked wheels, sub-steps from the
    /// minimum to the maximum; and the evaluation's `coupling` and `load_slope` are the Jacobian's
    /// off-diagonal wheel block.
    #[test]
    fn structured_factors_solve_the_newton_matrix() {
        let p = AircraftParams::default();
        let surfaces = Surface::paper_set();
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..2000 {
            let curves: [Pacejka; WHEELS] = core::array::from_fn(|_| surfaces[(next() * 3.0) as usize % 3].curve);
            let v = 0.02 * (4500.0_f64).powf(next());
            let mut y = Dyn::zeros();
            y[0] = v;
            for i in 0..WHEELS {
                y[i + 1] = (1.0 - (next() * 1.1 - 0.1)) * v / p.wheel_radius_m;
            }
            let locked: [bool; WHEELS] = core::array::from_fn(|_| next() < 0.15);
            let torque: [f64; WHEELS] = core::array::from_fn(|_| next() * 20_000.0);
            let e = rhs_evaluation(&p, &curves, &y, &torque, &locked);
            for i in 0..WHEELS {
                for k in 0..WHEELS {
                    if i != k {
                        let product = e.coupling[i] * e.load_slope[k];
                        let tol = 1e-12 * (product.abs() + e.jac[(i + 1, k + 1)].abs()) + 1e-300;
                        assert!((e.jac[(i + 1, k + 1)] - product).abs() <= tol, "case {case}: J[{i}][{k}]");
                    }
                }
            }
            // the sub-step the integrator would take: up to 0.25 ms, less for an unstable mode
            let mut h = 2.5e-4 * next().max(0.004);
            for i in 0..WHEELS {
                let growth = e.jac[(i + 1, i + 1)];
                if !locked[i] && growth > 0.0 {
                    h = h.min(0.2 / growth).max(1e-6);
                }
            }
            let hg = h * GAMMA;
            let b = Dyn::from_fn(|_, _| next() * 200.0 - 100.0);
            let m = DynJac::identity() - e.jac * hg;
            let x = Newton5::of(&e, hg).expect("regular").solve(&b);
            let reference = m.lu().solve(&b).expect("regular");
            let err = (x - reference).amax() / (1.0 + reference.amax());
            assert!(err < 1e-11, "case {case} (v {v}): {err:e}");
            assert!((m * x - b).amax() < 1e-9 * (1.0 + b.amax()), "case {case}: residual");
        }
        let mut singular =
            rhs_evaluation(&p, &[Pacejka::DRY; WHEELS], &Dyn::from_element(10.0), &[0.0; WHEELS], &[false; WHEELS]);
        singular.jac[(0, 0)] = 1.0 / 7.3e-5;
        singular.jac.row_mut(0).iter_mut().skip(1).for_each(|x| *x = 0.0);
        assert!(Newton5::of(&singular, 7.3e-5).is_none(), "a singular matrix is refused");
    }

    /// With each stage started from one Newton step off the last evaluation, a stage takes about
    /// one iteration (measured: 1.04 and 1.002; from the sub-step's start as the guess, 2.04): a
    /// dry stop from 72 m/s at a steady torque below the peak, and one that locks the wheels.
    #[test]
    fn a_stage_takes_about_one_newton_iteration() {
        let p = AircraftParams::default();
        let runway = Runway::uniform(Surface::paper_set(), 0);
        for (torque, at_most) in [(9_000.0, 1.1), (138_000.0, 1.1)] {
            let mut state = PlantState::initial(&p, 72.0);
            let (mut stages, mut iterations) = (0, 0);
            for _ in 0..400 {
                let s = advance_period(
                    &p,
                    &BrakeParams::default(),
                    &runway,
                    &IntegratorSettings::default(),
                    0.005,
                    &[torque; WHEELS],
                    &mut state,
                )
                .expect("integrates");
                stages += 2 * (s.substeps + s.lock_redos);
                iterations += s.newton_iterations;
            }
            let per_stage = f64::from(iterations) / f64::from(stages);
            assert!(per_stage <= at_most, "torque {torque}: {per_stage} Newton iterations per stage");
        }
    }
}
