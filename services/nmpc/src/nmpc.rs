//! MSD-NMPC (sections III.A, III.C, III.D) and slip-NMPC (the same with `α = 1`), solved by SQP.
//!
//! Each sample, per wheel, the controller predicts `ε = α λ + (1 − α) η̄` over `Np` samples with
//! the identified surface ([`crate::prediction`]), tracks the reference
//! `r = α λ_opt + (1 − α) η_opt` of that surface (`η_opt` from
//! [`antiskid_model::dynamics::optimal_eta`] at the current speed), penalises torque moves, and
//! keeps the slip under `λ_max` softly. The problem is nonlinear in the torques; it is solved
//! by sequential quadratic programming:
//!
//! 1. start from the shifted previous plan `U = [u(k|k−1), …, u(k+Nc−2|k−1), u(k+Nc−2|k−1)]`;
//! 2. linearise the prediction around `U` (exact sensitivities), solve the QP of [`crate::qp`]
//!    for the step, take the full step (clamped to `[0, T_max]`); the QP is block-diagonal per
//!    wheel, and `qp_solver = "structured"` (the default) solves each wheel's block with the dense
//!    solver of [`crate::dense`] (the last sample's active set first, refined by a few
//!    working-set changes and verified; the interior point otherwise), clarabel taking the sample's QP whenever a
//!    block fails that solver's own optimality check (`"clarabel"`: clarabel always; the two
//!    agree to 5.4e-8 of `T_max` on the 43 392 QPs of two recorded stops, a test);
//! 3. real-time iteration (`sqp = "rti"`) stops after one QP; `sqp = "converged"` repeats until
//!    the largest torque step is below `sqp_tolerance_nm` or `sqp_max_iterations` is reached.
//!
//! **Globalisation.** Near the friction peak, and above all at low speed where the slip follows
//! the torque almost instantly, the linearisation can be far off over a whole QP step (measured:
//! a full step from 2.8 to 5.7 kN·m on ice at 3.4 m/s that locked the wheel). Each wheel's step
//! is therefore accepted only if it lowers that wheel's *nonlinear* cost (the same `J` with the
//! slack at its optimum, `s = max(0, λ − λ_max, −λ)`), evaluated with the prediction model;
//! otherwise it is halved, up to `line_search_steps` times. The wheels are independent in the
//! prediction, so each gets its own step length. The current plan's cost comes from the
//! linearisation's own prediction, and the candidates are predicted without sensitivities
//! ([`WheelModel::outputs`]): usually the full step is accepted, one prediction.
//!
//! **Four wheels side by side.** The linearisation and the full steps' candidates predict the
//! four wheels together ([`WheelModel::predict_lanes`]): each wheel's arithmetic is the same as
//! alone (bit for bit, a test), but the processor overlaps the four dependency chains of Newton
//! steps, `atan`, `sincos` and divisions that one wheel alone leaves waiting. On the recorded
//! default stop the RTI step went from 33–35 to 24 µs (`cargo bench … nmpc_rti`, BENCHMARKS.md).
//!
//! **Sub-steps.** `prediction_substeps = 4` SDIRK2 steps per sample: the closed loop is
//! converged there (the default stop on dry, wet, ice and mixed, against 40 sub-steps: within
//! 0.3 mm of stop distance and 0.00002 pp of efficiency; the table is in `BENCHMARKS.md`), at
//! 40 % of the cost of the 10 used before.
//!
//! **Locked-wheel protection.** A wheel whose estimated slip exceeds `lock_release_slip` gets
//! zero torque until it spins up again, as real brake units do: at a locked state the prediction
//! has no sensitivity to the torque (the wheel stays at zero speed whatever the brake does
//! above `r μ(1) N`), so the QP alone cannot find the way out. When the wheel is back on the
//! stable side of its curve at the next sample, the plan re-applies from what the tyre can carry
//! (the capped capacity below, as on a new surface) and the move penalty is not charged for the
//! step from zero (the release was the protection's move): the real-time iteration from zero
//! took four periods to climb back to the peak (a dry → wet drop at 5 m/s: slip 0.056, 0.044,
//! 0.083, 0.105, where the causal reference was at 0.12 in one).
//!
//! **Low-speed torque cap.** Below `low_speed_mps` the slip follows the torque within
//! microseconds and a slip-estimation error of a percent (sensor noise) is a large share of the
//! optimal slip: holding the slip on the friction peak is then a knife edge, and a wheel pushed
//! past the unstable equilibrium locks at once (measured with the default noise: 43 slip > 0.5
//! excursions in the last 1.3 s of the mixed-runway stop, all below 2.5 m/s). Below that speed
//! the torque is therefore capped at `low_speed_cap_ratio · r μ_max N̂` (identified peak friction,
//! load at that peak, below) plus the torque the wheel's own deceleration takes while it holds the optimal
//! slip, `J (1 − λ_opt) a / r` (about 0.35 % of the dry capacity: without it a 0.995 cap held
//! 0.9915 of the peak friction, slip 0.098 on dry instead of 0.117). History and measurements
//! (`antiskid simulate`, msd-nmpc, default noise): the ratio was 0.98, then 0.995 below 5 m/s
//! (on dry 0.98 holds λ = 0.089, efficiency 0.92, 0.995 holds 0.101, 0.97; at 3 m/s the noisy
//! mixed stop locked 1–3 times per seed, at 2 m/s 5–17 times). Noisy 10 m/s stops on wet then
//! showed locks just above 5 m/s (seeds 4 and 9: 1 and 2 events, the torque chattering between
//! 4 500 and 6 900 N·m against a capacity of about 6 400): below `low_speed_mps` = 8 m/s with
//! the ratio at 0.998 and the inertia term, 0 lock events in 48 noisy stops (wet, ice and dry
//! from 10 m/s, wet from 20 m/s and the mixed runway, seeds 1–12), the noise-free 10 m/s dry
//! stop 97.95 → 98.13 %, the mixed runway 99.91 → 99.92 %. A cap at the full capacity at every
//! speed also stops the wet locks but costs the mixed runway 0.1 pp noise-free, 0.1–0.2 pp with
//! noise (the plan uses torques over the capacity for a sample or two to build slip at speed).
//! Eq. (20) charges a slip short of the optimum quadratically (0.998 held λ = 0.107 on dry,
//! efficiency 0.989 there). The cap's load is the load at the identified surfaces' peak,
//! `loads(v, μ̄_max)` (at most the estimate): the estimated load carries the last period's
//! braking, and after an ice → dry change at low speed it overrated the dry capacity (noisy
//! 0.2 s dry/ice patches, seeds 1–3: 14–27 lock events below 2.5 m/s beyond the reference's;
//! none with the peak load). With the peak load the 72 noisy stops below (dry, wet and ice from
//! 10 and 20 m/s, seeds 1–12) lock no wheel at ratios 0.9995, 0.9998 and 1.0 (before, 1.0 had
//! 13 events: dry from 20 m/s, seeds 2, 4 and 8); the ratio is 0.9998 (no lock in 144, seeds
//! 1–24): on dry λ = 0.111 at 0.9995, and the noise-free 5 m/s stop 98.02 % at 0.9995 against
//! 98.22 % at 0.9998 (causal reference 98.47 %). The inertia term takes the deceleration with
//! every wheel at its identified peak (the mean peak, like the load): with the wheel's own peak
//! it overrated the wet wheels' cap by ~4 N·m on a wet/ice split, more than the margin of
//! 0.9998, and the noisy `split-noise` stop locked them 5 times below 2.2 m/s.
//!
//! **The slip bound.** The paper's `λ_max = 0.13` is the optimal slip of its ice, above those of
//! its dry (0.117) and wet (0.120): a bound that never holds a wheel below the optimum of the
//! surface under it. A surface whose friction peaks at a larger slip (a low, flat curve) is held
//! below its optimum by that bound (issue 29's Monte Carlo runs: 4.5–32 pp of efficiency lost
//! against the causal reference on curves peaking at slip 0.2–0.3). With
//! `slip_max_follows_surface` each wheel's bound is `max(slip_max, λ_opt)` of the surface
//! identified under it (the paper's 0.13 on its three surfaces, 0.1300003 on ice). It trusts
//! the identified optimum: a misidentified late-peak surface drives the wheels past the true
//! peak, which the capacity cap below bounds. It was off while the identifier's noisy rises
//! and the uncapped torque made that costly (300 stops of seed 4: on, 36 stops with avoidable
//! locks, 445 events, 108 failing; off, 27, 388, 146); with the noise guards of the identifier
//! and the cap it is on by default (1000 stops of seed 1, `docs/montecarlo.md`: on and capped,
//! 49 stops with avoidable locks, 1 009 events, 301 failing, gap median 0.30 pp; off and
//! uncapped, 47, 904, 476, 1.18 pp).
//!
//! **Capacity cap.** From `low_speed_mps` up the torque the brake applies by the end of the
//! period is capped at `capacity_cap_ratio` (default 1.2) times the capacity above (at ratio 1,
//! with the inertia term). A wheel whose surface is identified with less grip than it has is then
//! held on the stable side of its true curve whatever slip the identified curve asks for
//! (`T ≤ 1.2 r μ_id N < r μ_true N` when the truth has 20 % more grip), and a wheel on a surface
//! identified right may still take 20 % over the capacity for a sample or two to build slip at
//! speed (a cap at the capacity itself cost the mixed runway 0.1 pp, above). Through a valve lag
//! the cap is on the lagged torque, not the command: `T₁ = u + (T₀ − u) e^{−Δt/τ} ≤ cap` gives
//! `u ≤ (cap − T₀ d) / (1 − d)`, so the command may lead (a cap of 1.2 on the command itself
//! slowed the lagged brakes down: 1000 stops of seed 1, noise-free built-in surfaces, gap p99
//! 0.55 → 1.63 pp and a stop with an avoidable lock). The first sample is not capped: it brakes
//! on the assumed surface (ice) before any evidence, and the start test needs its response
//! (capped, the default stop lost 0.43 m). Measured (`antiskid simulate`, the mixed runway):
//! 730.71 → 730.73 m, 99.95 % either way; the stress suite within 0.08 pp of the uncapped
//! (0.2 s dry/ice patches: 98.60 → 98.52 %, the others within 0.04 pp), 37 of 37 met; ratio 1.5
//! kept the stress suite within 0.003 pp but locked more (1000 stops of seed 1: 1 066 events,
//! 328 failing).
//!
//! The 20 % over the capacity is for building slip. From `NEAR_PEAK_SHARE` = 0.8 of the optimal
//! slip up the ratio is at most 1, and past the optimum at most `μ(λ)/μ_max` of the curve at the
//! wheel's slip, so a wheel at or past its peak is not pushed further: on a peaky curve (peak
//! 0.975 at slip 0.049, noise-free, a Monte Carlo stop) the 20 % carried a wheel from the peak to
//! slip 0.1 within one period at 24 m/s, and the stop cycled through release and re-application
//! with 34 lock events the reference avoids; with the ratio bounded near the peak, none.
//! Measured: 1000 Monte Carlo stops of seed 1 (`docs/montecarlo.md`), stops with avoidable locks
//! 74 → 60, avoidable lock events 831 → 423, the gap's median 0.435 → 0.507 pp; the cost is a
//! slower approach to the peak and less torque where noise reads the slip past it (`antiskid
//! campaign`: the default stop 99.946 → 99.940 %, 730.73 → 730.74 m; slip-NMPC on dry 99.94 →
//! 99.87 %; the noisy mixed stop 99.77 → 99.72 %, with the raw ground speed 99.42 → 99.05 %; the
//! noise study's drop under the paper's noise on dry, with the kinematic filter as by default,
//! 0.421 ± 0.023 → 0.609 ± 0.076 pp). A ratio of 1.05 in the band kept those figures (99.95 %,
//! 99.94 %, the drop 0.440 ± 0.062 pp) but left
//! twice the lock events on the four worst noisy stops of that run (254 against 129); safety
//! first, the band is at 1.
//!
//! **Grip is earned.** The caps above trust the identified surface. A verdict of *more* grip
//! than a wheel has (a wet verdict for two samples on a wheel braking at the peak of a low,
//! early-peak curve, under noise; the identifier is right again a sample later) restarted the
//! wheel's plan at the new surface's capacity, twelve times the torque the tyre carried, and
//! the wheel locked within 50 ms. A rise of grip shows in the measured friction at once: on a
//! better surface the tyre's force at the wheel's slip exceeds the brake's and eq. (12)'s `μ̂`
//! jumps to the new curve's value there. So a measurement the identified curve explains
//! (`μ̂ ≥ (1 − GRIP_CLAIM_TOLERANCE) μ_id(λ̂)`, the tolerance 0.1) earns the wheel its whole
//! capacity `C_k`; one it does not explain earns `E_k = min(C_k, max(E_{k−1}, (1 + m) r μ̂ N̂))`
//! (the tyre's measured torque with the load it was estimated with, `m = grip_evidence_margin`),
//! and while `E_k < C_k` the torque applied by the end of the period is at most `E_k` (through
//! the valve lag as above, and below `low_speed_mps` too). A fall of the capacity takes effect
//! at once; a rise the friction shows binds nothing (a test); the margin lets the slip build
//! where the new curve's friction at the present slip is still low (a late peak), compounding
//! `1 + m` per sample. The rule starts at the third sample: the first brakes before any evidence
//! and the second one's `μ̂` spans the wheel's spin-up (biased low: from the second sample the
//! dry stop lost 0.07 pp and 0.12 m on its first approach).
//!
//! **Below `cap_hold_mps`** (2 m/s, in a stop that was faster) a wheel's cap does not rise: at
//! that speed the wheel settles within a period, so neither the measured friction (the tyre
//! carries what the brake applies) nor a curve test tells a real rise of grip from a wrong
//! verdict (slip errors of 0.03 at 2.6 m/s), and a wrong verdict of more grip locks the wheel at
//! the next sample (seed 1's stop 244: mc1 identified as dry at 2.6 m/s, slip 0.07 → 1 within
//! 10 ms). A jump of the tyre's measured torque to `HOLD_RISE` = 1.5 times the held cap lifts
//! it. On the 53 seed-1 stops with avoidable locks (re-run alone): 352 events → 310 at 2 m/s,
//! 294 at 3, 288 at 5, 260 at 8, the gap's mean over them 4.24 → 4.24, 4.25, 4.47 and 4.34 pp;
//! the price is a rise of grip the hold does not see (the 0.2 s dry/ice patches of the stress
//! suite at the end of the stop: 98.35 → 98.32 % at 2 m/s, 98.21 % at 3; lifting the hold
//! instead when the measured friction is 1.5 times what the held surface's curve gives at the
//! measured slip kept that row but avoided none of the locks: the slip errors at that speed pass
//! the test).
//!
//! **A drop read in one period** releases the brake for that period: the estimated slip jumped
//! more than `DROP_RISE_SHARE` = 0.2 of the identified optimum past that optimum at a torque
//! that did not rise (the measured actuator within 5 %), and the measured friction lies below
//! 0.9 of what the identified curve gives at that slip. The identifier learns a drop one sample
//! later, like the causal reference; the reference, which sees the true slip, already lets go
//! at that sample (seed 1's stop 62, noise-free, dry → ice at 34 m/s, 15 ms lag: 127 N·m against
//! the plan's 3 544, peak slip 0.48 against 0.59 and four lock events; with the release 0 events,
//! 99.76 → 99.81 %). A slip-estimate spike alone does not release it (the friction, measured from
//! the wheel's deceleration, has not fallen: a test). On seed 1's 47 stops with avoidable locks,
//! re-run alone: 310 → 267 events, the gap's mean over them 4.19 → 4.18 pp; over the 1000 stops
//! of seed 1, 47 → 43 stops with avoidable locks, 310 → 274 events, of seed 2 59 → 54 stops but
//! 570 → 577 events; the paper's runs and the stress suite unchanged to the printed digits.
//!
//! Measured (`antiskid montecarlo --stops 1000 --seed 1 --shrink 0`, `docs/montecarlo.md`):
//! without the explained-measurement test (every rise earned at `1 + m`) the avoidable lock
//! events fell 423 → 273 but every start from the assumed ice waited for the friction to follow
//! 10 % a sample (gap median 0.51 → 0.82 pp, 139 stops more than 1 pp worse); with it, m = 0.1
//! and the start exempt, 60 → 53 stops with avoidable locks, 423 → 352 events, failing 335 → 314,
//! the gap's median 0.507 → 0.486 pp and mean 3.50 → 3.25 pp, its worst 61.3 → 50.7 pp; its
//! p99 34.8 → 37.1 pp (stops whose lucky escape from a crossing-curve capture, a jump to a
//! briefly identified late-peak curve, no longer happens). Margins on the 60 stops with
//! avoidable locks, re-run alone, before the test: 0.05 starves the build-up on late-peak curves
//! (gap mean over them 4.47 pp against 3.52 at 0.1 and 3.73 at 0.2); m = 100 is the rule off
//! (the same figures as before it). The paper's runs (`antiskid campaign`): 38 of 41 rows
//! unchanged to the printed digits, the default stop 99.94 %, 730.74 m; α = 0 with noise 80.88
//! → 81.20 %. The stress suite: 37 of 37 met, msd-nmpc's rows within 0.11 pp (0.2 s dry/ice
//! patches 98.43 → 98.35 %, with the hold below 2 m/s 98.32 %).
//!
//! **Per wheel.** Each wheel is predicted on the curve identified under it and tracks that
//! surface's reference (`RunwayEstimate::wheels`: on a split-μ runway the two gears differ).
//!
//! **Valve lag.** With `brake.actuator_time_constant_s = τ_a > 0` (and `model_valve_lag`), the
//! prediction integrates the torque as the valve delivers it, from the torque measured at the
//! sample ([`crate::prediction::Actuator`]), so a command is planned for when it takes effect.
//! Measured on the mixed runway (`antiskid simulate`, msd-nmpc), with the lag modelled / not:
//! τ_a = 10 ms 99.86 / 99.75 %, 731.97 / 733.04 m; 20 ms 99.76 / 99.50 %, 734.40 / 736.90 m;
//! 30 ms 99.47 / 99.06 %, 739.91 / 743.80 m; lock events 0, 4 and 8 either way (at the surface
//! changes, where the lagging torque outlasts the new surface's capacity).
//!
//! **A new surface.** When the surface identified under a wheel changes and the wheel is on the
//! stable side of the new curve, its plan starts at the (capped) capacity there, with the load it will carry at the new peak (braking harder moves load to the nose
//! wheel), instead of the old surface's torques: a real-time iteration climbs the convex
//! slip–torque curve in several samples (4 periods at the start of a dry stop before).
//!
//! A QP status other than `Solved`/`AlmostSolved` (or a non-finite solution) keeps the shifted
//! previous plan for this sample and is counted as a solver fallback. The torque returned is
//! always finite and in `[0, T_max]`.
//!
//! # Units of the move penalty
//!
//! The paper gives `S = 1`, `P = 2e-7` (tuned `2e-6`) and `κ = 1` but not the units of the torque
//! in `J2`. With ε dimensionless and the torque in N·m, a 1 kN·m move would cost `P·1e6 = 0.2`
//! while the sensitivity of ε to the torque is about 1e-5 per N·m, so closing a 0.01 error
//! costs ~1e-4 in `J1` against ~0.2 in `J2`: the controller would barely move and lock the
//! wheels at the first surface change. The torque in `J2` is therefore expressed in units of
//! `move_unit_nm` (config; the campaign sweeps it and the docs give the choice and its figures).

use crate::feedback::{FeedbackConfig, Predicted, SlipObserver};
use crate::prediction::{Actuator, Frozen, MAX_HORIZON, WheelModel, WheelPrediction};
use crate::qp::{Qp, Weights, WheelData};
use antiskid_model::signals::{Estimate, KinematicFilter, RunwayEstimate, WheelRunway, msd};
use antiskid_model::{AircraftParams, Pacejka, WHEELS};
use serde::{Deserialize, Serialize};

/// From this share of the optimal slip up, the capacity cap allows no torque over the capacity
/// (module docs, "Capacity cap").
const NEAR_PEAK_SHARE: f64 = 0.8;

/// How the SQP iterates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SqpMode {
    /// Real-time iteration: one QP per sample.
    Rti,
    /// Iterate to convergence.
    Converged,
}

/// Which solver takes the QP of each SQP iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QpSolver {
    /// The dense interior-point solver per wheel ([`crate::dense`]), checked; clarabel solves the
    /// sample's QP when any wheel's check fails.
    Structured,
    /// Clarabel on the whole block-diagonal QP (the reference).
    Clarabel,
}

/// NMPC settings (config section `[controller.nmpc]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NmpcConfig {
    pub np: usize,
    pub nc: usize,
    /// Tracking weight S of eq. (14).
    pub s: f64,
    /// Move weight P of eq. (15).
    pub p: f64,
    /// Slack weight κ of eq. (16).
    pub kappa: f64,
    /// Upper slip bound λ_max of eq. (17).
    pub slip_max: f64,
    /// The bound of each wheel is the larger of `slip_max` and the optimal slip of the surface
    /// identified under it (module docs, "The slip bound").
    pub slip_max_follows_surface: bool,
    /// Torque unit of the move penalty (N·m).
    pub move_unit_nm: f64,
    pub sqp: SqpMode,
    pub sqp_max_iterations: u32,
    pub sqp_tolerance_nm: f64,
    /// The QP solver.
    pub qp_solver: QpSolver,
    /// Sub-steps of the prediction per sample.
    pub prediction_substeps: usize,
    /// Objective scale handed to clarabel.
    pub cost_scale: f64,
    /// The slip reference as a share of the identified optimal slip (1 = the paper's λ_opt).
    pub reference_slip_ratio: f64,
    /// Halvings of the SQP step tried before the smallest is taken (0 = full steps only).
    pub line_search_steps: u32,
    /// Estimated slip above which a wheel's torque is released to zero.
    pub lock_release_slip: f64,
    /// Below this ground speed the torque is capped (m/s); 0 = never.
    pub low_speed_mps: f64,
    /// The cap as a share of the identified peak friction torque `r μ_max N̂`.
    pub low_speed_cap_ratio: f64,
    /// Below this ground speed (m/s) a wheel's cap no longer rises, once the stop has been
    /// faster (module docs: "Grip is earned"); 0 = never.
    pub cap_hold_mps: f64,
    /// At `low_speed_mps` and above the torque is capped at this multiple of the same capacity
    /// (at ratio 1), so that a wheel on a surface identified with less grip than it has cannot be
    /// driven past its true peak (module docs: capacity cap); 0 = no cap there.
    pub capacity_cap_ratio: f64,
    /// While the surface identified under a wheel promises more grip than the wheel has shown,
    /// the torque it applies by the end of the period is at most `1 + grip_evidence_margin`
    /// times the torque its measured friction carries (module docs: "Grip is earned"); a large
    /// value (100) turns the rule off.
    pub grip_evidence_margin: f64,
    /// Predict with the brake's valve lag (`brake.actuator_time_constant_s`) when one is
    /// configured ([`crate::prediction::Actuator`]).
    pub model_valve_lag: bool,
    /// Output feedback on the measured ε ([`crate::feedback`]).
    pub feedback: FeedbackConfig,
}

impl Default for NmpcConfig {
    fn default() -> Self {
        Self {
            np: 3,
            nc: 3,
            s: 1.0,
            p: 2e-6,
            kappa: 1.0,
            slip_max: 0.13,
            slip_max_follows_surface: true,
            move_unit_nm: 1000.0,
            sqp: SqpMode::Rti,
            sqp_max_iterations: 10,
            sqp_tolerance_nm: 1.0,
            qp_solver: QpSolver::Structured,
            prediction_substeps: 4,
            cost_scale: 1e4,
            reference_slip_ratio: 1.0,
            line_search_steps: 4,
            lock_release_slip: 0.5,
            low_speed_mps: 8.0,
            cap_hold_mps: 2.0,
            low_speed_cap_ratio: 0.9998,
            capacity_cap_ratio: 1.2,
            grip_evidence_margin: 0.1,
            model_valve_lag: true,
            feedback: FeedbackConfig::default(),
        }
    }
}

/// A step's torque limits per wheel: the identified capacity, what the wheel has earned of it,
/// and whether this is the first sample (no evidence yet).
#[derive(Clone, Copy, Debug)]
struct Limits {
    capacity: [f64; WHEELS],
    earned: [f64; WHEELS],
    first_sample: bool,
}

impl Limits {
    /// Whether wheel `i` has earned less than its identified capacity.
    fn unearned(&self, i: usize) -> bool {
        self.earned[i] < self.capacity[i]
    }
}

/// What one sample of the NMPC did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NmpcStep {
    pub torque: [f64; WHEELS],
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    /// The QP failed and the shifted previous plan was used.
    pub fallback: bool,
    /// SQP iterations whose QP the structured solver did not pass its check on (clarabel solved
    /// them).
    pub checked_fallbacks: u32,
    /// Largest torque step of the last SQP iteration (N·m).
    pub last_step_nm: f64,
    pub slack: [f64; WHEELS],
}

/// How far below the identified curve's friction at the measured slip the measured friction may
/// lie and still be explained by it (a share of that friction; module docs: "Grip is earned").
pub const GRIP_CLAIM_TOLERANCE: f64 = 0.1;

/// Below `cap_hold_mps`, the jump of the tyre's measured torque over the held cap (a ratio)
/// that lifts the hold to it (module docs: "Grip is earned").
pub const HOLD_RISE: f64 = 1.5;

/// A jump of the estimated slip in one period, as a share of the identified optimal slip, that
/// with the other signs of a drop of grip releases the brake for a period (module docs: "Grip
/// is earned").
pub const DROP_RISE_SHARE: f64 = 0.2;

/// The controller.
#[derive(Debug)]
pub struct Nmpc {
    cfg: NmpcConfig,
    p: AircraftParams,
    alpha: f64,
    dt: f64,
    /// The valve lag τ_a the prediction models (0: none).
    actuator_lag_s: f64,
    weights: Weights,
    qp: Qp,
    plan: [[f64; MAX_HORIZON]; WHEELS],
    previous: [f64; WHEELS],
    data: [WheelData; WHEELS],
    /// The surface under each wheel of the last runway result (a new one restarts that wheel's
    /// plan at its capacity).
    surface: Option<[usize; WHEELS]>,
    /// The wheels the locked-wheel protection released at the last sample.
    released: [bool; WHEELS],
    /// The torque each wheel's measured friction has earned (module docs: "Grip is earned");
    /// NaN until the first sample.
    earned: [f64; WHEELS],
    /// Below `cap_hold_mps`, each wheel's cap, which does not rise (NaN above that speed).
    held: [f64; WHEELS],
    /// Whether the stop has been at or above `cap_hold_mps` since the start.
    was_fast: bool,
    /// Each wheel's estimated slip and measured actuator torque at the last sample.
    last_slip: [f64; WHEELS],
    last_actuator: [f64; WHEELS],
    /// Each wheel's slip bound λ_max at this sample.
    slip_bound: [f64; WHEELS],
    /// Each wheel's estimate of its slip-estimate error (output feedback).
    observers: [SlipObserver; WHEELS],
    /// Each wheel's kinematic slip filter (output feedback's deceleration path).
    kinematic: [KinematicFilter; WHEELS],
}

impl Nmpc {
    /// `actuator_lag_s`: the brake's valve lag τ_a (0: none), which the prediction models.
    pub fn new(
        cfg: NmpcConfig,
        p: AircraftParams,
        max_torque_nm: f64,
        actuator_lag_s: f64,
        alpha: f64,
        dt: f64,
    ) -> Self {
        let weights = Weights {
            s: cfg.s,
            p: cfg.p,
            kappa: cfg.kappa,
            move_unit_nm: cfg.move_unit_nm,
            max_torque_nm,
            cost_scale: cfg.cost_scale,
        };
        let data = [WheelData::default(); WHEELS];
        let qp = Qp::new(cfg.np, cfg.nc, &data, &weights);
        Self {
            cfg,
            p,
            alpha,
            dt,
            actuator_lag_s,
            weights,
            qp,
            plan: [[0.0; MAX_HORIZON]; WHEELS],
            previous: [0.0; WHEELS],
            data,
            surface: None,
            released: [false; WHEELS],
            earned: [f64::NAN; WHEELS],
            held: [f64::NAN; WHEELS],
            was_fast: false,
            last_slip: [f64::NAN; WHEELS],
            last_actuator: [f64::NAN; WHEELS],
            slip_bound: [cfg.slip_max; WHEELS],
            observers: [SlipObserver::new(&cfg.feedback); WHEELS],
            kinematic: [KinematicFilter::default(); WHEELS],
        }
    }

    /// The wheels' QPs of the last SQP iteration (dense form).
    pub fn last_problems(&self) -> &[crate::dense::DenseQp; WHEELS] {
        self.qp.problems()
    }

    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The reference `α λ_ref + (1 − α) η_ref` for a wheel's runway verdict, with
    /// `λ_ref = reference_slip_ratio · λ_opt` and `η_ref` the quasi-steady deceleration at
    /// `λ_ref` (`η_opt` scaled by the friction and the `(1 − λ)` factor at `λ_ref`).
    pub fn reference(&self, rw: &WheelRunway) -> f64 {
        let q = self.cfg.reference_slip_ratio;
        if q == 1.0 {
            return msd(self.alpha, rw.optimal_slip, rw.eta_opt);
        }
        let curve = rw.curve();
        let lam = q * rw.optimal_slip;
        let share = curve.mu(lam) / curve.mu(rw.optimal_slip);
        let eta = rw.eta_opt * share * (1.0 - lam) / (1.0 - rw.optimal_slip);
        msd(self.alpha, lam, eta)
    }

    /// The slip bound λ_max for a wheel's runway verdict (module docs, "The slip bound").
    pub fn slip_bound(&self, rw: &WheelRunway) -> f64 {
        if self.cfg.slip_max_follows_surface { self.cfg.slip_max.max(rw.optimal_slip) } else { self.cfg.slip_max }
    }

    /// Wheel `i`'s prediction model at this sample.
    fn model<'a>(&'a self, est: &Estimate, curve: &'a Pacejka, fz: &'a Frozen, i: usize) -> WheelModel<'a> {
        WheelModel {
            p: &self.p,
            curve,
            fz,
            act: self.actuator(est, i),
            alpha: self.alpha,
            dt: self.dt,
            substeps: self.cfg.prediction_substeps,
        }
    }

    fn linearise(
        &mut self,
        est: &Estimate,
        curves: &[Pacejka; WHEELS],
        fz: &[Frozen; WHEELS],
        reference: &[f64; WHEELS],
        iterate: &[[f64; MAX_HORIZON]; WHEELS],
    ) {
        let (np, nc) = (self.cfg.np, self.cfg.nc);
        let models = std::array::from_fn(|i| self.model(est, &curves[i], &fz[i], i));
        let plans = std::array::from_fn(|i| &iterate[i][..nc]);
        let preds = WheelModel::predict_lanes(&models, &est.slip, &plans, np);
        for (i, pred) in preds.iter().enumerate() {
            let d = &mut self.data[i];
            d.deps = pred.deps;
            d.dslip = pred.dslip;
            d.eps = pred.eps;
            d.slip = pred.slip;
            d.iterate = iterate[i];
            d.previous = self.previous[i];
            d.reference = reference[i];
            d.slip_max = self.slip_bound[i];
        }
    }

    /// Wheel `i`'s actuator: the configured valve lag, from the torque measured at the sample.
    fn actuator(&self, est: &Estimate, i: usize) -> Actuator {
        Actuator { lag_s: self.actuator_lag_s, torque_nm: est.actuator_nm[i] }
    }

    /// Nonlinear cost of wheel `i`'s plan `u` whose predicted slip and ε are `slip`, `eps` (the
    /// QP's `J` with the optimal slack).
    fn plan_cost(&self, i: usize, reference: f64, slip: &[f64], eps: &[f64], u: &[f64]) -> f64 {
        let (np, nc) = (self.cfg.np, self.cfg.nc);
        let w = &self.weights;
        let mut j = 0.0;
        let mut slack = 0.0_f64;
        for k in 0..np {
            j += w.s * (eps[k] - reference).powi(2);
            slack = slack.max(slip[k] - self.slip_bound[i]).max(-slip[k]);
        }
        let mut prev = self.previous[i];
        for &t in &u[..nc] {
            j += w.p * ((t - prev) / w.move_unit_nm).powi(2);
            prev = t;
        }
        j + w.kappa * slack.max(0.0).powi(2)
    }

    /// Nonlinear cost of wheel `i`'s plan `u`, predicted without sensitivities.
    fn wheel_cost(&self, est: &Estimate, curve: &Pacejka, fz: &Frozen, reference: f64, i: usize, u: &[f64]) -> f64 {
        let pred: WheelPrediction = self.model(est, curve, fz, i).outputs(est.slip[i], &u[..self.cfg.nc], self.cfg.np);
        self.plan_cost(i, reference, &pred.slip, &pred.eps, u)
    }

    /// The torque each wheel can carry on its identified curve: `r μ_max N` (times
    /// `low_speed_cap_ratio` below `low_speed_mps`) plus what the wheel's own deceleration takes
    /// while it holds the optimal slip, `J (1 − λ_opt) a / r`; within `[0, T_max]`. `N` and `a`
    /// are the load and the aircraft's deceleration with every wheel at its identified peak (the
    /// mean peak friction: on a split runway less than one wheel's), the load at most the
    /// estimate: more braking moves load to the nose wheel, and the estimate, which carries the
    /// last period's braking, overrates the capacity just after a rise.
    fn capacities(&self, est: &Estimate, curves: &[Pacejka; WHEELS], tmax: f64) -> [f64; WHEELS] {
        let (r, v) = (self.p.wheel_radius_m, est.v_mps);
        let peak = curves.iter().map(Pacejka::peak_mu).sum::<f64>() / WHEELS as f64;
        let load = antiskid_model::dynamics::loads(&self.p, v, peak).wheel.min(est.load_wheel_n);
        let decel = antiskid_model::dynamics::deceleration_at(&self.p, v, peak);
        let ratio = if v < self.cfg.low_speed_mps { self.cfg.low_speed_cap_ratio } else { 1.0 };
        curves.map(|curve| {
            // holding the slip while the aircraft decelerates takes the wheel's own deceleration
            let inertia = self.p.wheel_inertia_kgm2 * (1.0 - curve.optimal_slip()) * decel / r;
            let cap = ratio * (r * curve.peak_mu() * load) + inertia;
            if cap.is_finite() { cap.clamp(0.0, tmax) } else { 0.0 }
        })
    }

    /// Wheel `i`'s tyre torque as measured, `r μ̂ N̂` (eq. (12) with the load `μ̂` was estimated
    /// with), at least 0 and 0 where the estimate is not finite.
    fn tyre_torque(&self, est: &Estimate, i: usize) -> f64 {
        let tyre = self.p.wheel_radius_m * est.mu[i] * est.load_wheel_n;
        if tyre.is_finite() { tyre.max(0.0) } else { 0.0 }
    }

    /// The capacity cap's ratio for a wheel at slip `slip` on `curve` (module docs, "Capacity
    /// cap"): `capacity_cap_ratio` below `NEAR_PEAK_SHARE` of the optimal slip, where torque
    /// over the capacity builds slip; at most 1 from there to the optimum, and past it at most
    /// the share of the peak friction the curve gives at `slip`, so that the torque does not
    /// push a wheel at or past its peak further.
    fn cap_ratio_at(&self, slip: f64, curve: &Pacejka) -> f64 {
        let ratio = self.cfg.capacity_cap_ratio;
        let optimum = curve.optimal_slip();
        if !(slip >= NEAR_PEAK_SHARE * optimum) {
            ratio
        } else if slip <= optimum {
            ratio.min(1.0)
        } else {
            ratio.min(curve.mu(slip) / curve.peak_mu())
        }
    }

    /// The slip-estimate errors the output feedback has estimated (zero without it).
    pub fn slip_corrections(&self) -> [f64; WHEELS] {
        self.observers.map(|o| o.disturbance)
    }

    /// Take over the brakes at the torques `torque` now applied (a brake unit handing over to
    /// this controller mid-stop): the plan and the last move start from them, the next sample
    /// is treated as the first (a wheel on the stable side of its surface's curve starts from its
    /// capacity), and the output-feedback filters start again.
    pub fn take_over_from(&mut self, torque: &[f64; WHEELS]) {
        let tmax = self.weights.max_torque_nm;
        for i in 0..WHEELS {
            let t = if torque[i].is_finite() { torque[i].clamp(0.0, tmax) } else { 0.0 };
            self.plan[i] = [t; MAX_HORIZON];
            self.previous[i] = t;
            self.observers[i].restart(&self.cfg.feedback);
            self.kinematic[i].restart();
        }
        self.surface = None;
        self.released = [false; WHEELS];
        self.earned = [f64::NAN; WHEELS];
        self.held = [f64::NAN; WHEELS];
        self.was_fast = false;
    }

    /// One sample: estimate and runway result in, torques out.
    pub fn command(&mut self, measured: &Estimate, rw: &RunwayEstimate) -> NmpcStep {
        let est = self.corrected(measured, rw);
        let est = &est;
        let tmax = self.weights.max_torque_nm;
        let curves = rw.wheels.map(|w| w.curve());
        let reference = rw.wheels.map(|w| self.reference(&w));
        self.slip_bound = rw.wheels.map(|w| self.slip_bound(&w));
        let mut iterate = self.shifted_plan();
        // a new surface (and the first sample): a wheel on the stable side of the new curve
        // starts its plan from what the tyre can carry there, the capped peak-friction torque,
        // instead of the old surface's torques (a real-time iteration climbs the convex
        // slip-torque curve in several samples: 4 periods at the start of a dry stop); a wheel
        // past the new optimum keeps its plan (the capacity would hold it there)
        let capacity = self.capacities(est, &curves, tmax);
        // the first sample brakes on the assumed surface, before any evidence (module docs:
        // capacity cap)
        let first_sample = self.surface.is_none();
        let earned = self.earned_capacity(est, &curves, &capacity, first_sample);
        let surfaces = rw.wheels.map(|w| w.surface);
        self.restart_renewed(est, rw, &surfaces, &earned, &mut iterate);
        // the other wheels' friction relative to each wheel's (zero unless the wheels stand on
        // different curves or slips: a split runway)
        let mu = std::array::from_fn::<f64, WHEELS, _>(|i| curves[i].mu(est.slip[i]));
        let frozen = Frozen::new(&self.p, est.v_mps.max(0.5));
        let fz = mu.map(|m| frozen.with_offset(mu.iter().map(|o| o - m).sum::<f64>() / WHEELS as f64));
        let mut out = NmpcStep::default();
        self.sqp(est, &curves, &fz, &reference, &mut iterate, &mut out);
        let limits = Limits { capacity, earned, first_sample };
        for i in 0..WHEELS {
            self.cap_and_protect(i, measured, est, rw, &curves, &limits, &mut iterate[i]);
            let t = iterate[i][0];
            out.torque[i] = if t.is_finite() { t.clamp(0.0, tmax) } else { self.previous[i] };
        }
        self.plan = iterate;
        self.previous = out.torque;
        if self.cfg.feedback.enabled {
            self.predict_measurements(est, &curves, &fz, &surfaces, &out.torque);
        }
        out
    }

    /// The estimate the plan starts from: the measured slip through the kinematic filter and
    /// the model-based feedback where they are on (module docs of [`crate::feedback`]).
    fn corrected(&mut self, measured: &Estimate, rw: &RunwayEstimate) -> Estimate {
        let feedback = self.cfg.feedback;
        if !(feedback.enabled || feedback.kinematic) {
            return *measured;
        }
        let g = self.p.gravity_mps2;
        let kinematic = feedback.kinematic_tuning();
        let slip = std::array::from_fn(|i| {
            let mut slip = measured.slip[i];
            if feedback.kinematic {
                slip = self.kinematic[i].update(&kinematic, self.dt, g, slip, measured.eta[i], measured.v_mps);
            }
            if feedback.enabled {
                let y = msd(self.alpha, slip, measured.eta[i]);
                slip = self.observers[i].update(&feedback, self.alpha, self.dt, slip, y, rw.wheels[i].surface);
            }
            slip
        });
        Estimate { slip, ..*measured }
    }

    /// The previous plan shifted by one sample, its last torque held.
    fn shifted_plan(&self) -> [[f64; MAX_HORIZON]; WHEELS] {
        let nc = self.cfg.nc;
        let mut iterate = [[0.0; MAX_HORIZON]; WHEELS];
        for i in 0..WHEELS {
            for j in 0..nc {
                iterate[i][j] = self.plan[i][(j + 1).min(nc - 1)];
            }
        }
        iterate
    }

    /// Each wheel's bound from what it has shown it can carry (module docs, "Grip is earned"):
    /// a rise of the identified capacity over the tyre's measured torque is taken at most
    /// `grip_evidence_margin` a sample, a fall at once; below the hold speed (in a stop that was
    /// faster) it does not rise unless the measured torque jumps.
    fn earned_capacity(
        &mut self,
        est: &Estimate,
        curves: &[Pacejka; WHEELS],
        capacity: &[f64; WHEELS],
        first_sample: bool,
    ) -> [f64; WHEELS] {
        let tyre: [f64; WHEELS] = std::array::from_fn(|i| self.tyre_torque(est, i));
        let earned: [f64; WHEELS] = std::array::from_fn(|i| {
            let measured = tyre[i];
            // a measurement the identified curve explains (within GRIP_CLAIM_TOLERANCE of its
            // friction at the measured slip) earns its whole capacity
            let claimed = curves[i].mu(est.slip[i]);
            let explained = est.mu[i] >= (1.0 - GRIP_CLAIM_TOLERANCE) * claimed;
            let held = if self.earned[i].is_nan() || first_sample || explained { capacity[i] } else { self.earned[i] };
            held.max((1.0 + self.cfg.grip_evidence_margin) * measured).min(capacity[i])
        });
        // the first sample brakes before any evidence and the second one's friction estimate
        // spans the wheel's spin-up (biased low): the rule starts at the third
        self.earned = if first_sample { [f64::NAN; WHEELS] } else { earned };
        // below the hold speed (a stop that was faster) the cap does not rise: there a verdict
        // of more grip than the tyre has locks the wheel within one period
        let mut earned = earned;
        self.was_fast |= est.v_mps >= self.cfg.cap_hold_mps;
        let hold = self.was_fast && est.v_mps < self.cfg.cap_hold_mps && !first_sample;
        for i in 0..WHEELS {
            if hold {
                if self.held[i].is_finite() {
                    // a rise the friction shows by a jump lifts the hold
                    if tyre[i] >= HOLD_RISE * self.held[i] {
                        self.held[i] = tyre[i];
                    }
                    earned[i] = earned[i].min(self.held[i]);
                }
                self.held[i] = earned[i];
            } else {
                self.held[i] = f64::NAN;
            }
        }
        earned
    }

    /// A wheel on a new surface (or just released) and on the stable side of its curve starts
    /// its plan from its earned capacity.
    fn restart_renewed(
        &mut self,
        est: &Estimate,
        rw: &RunwayEstimate,
        surfaces: &[usize; WHEELS],
        earned: &[f64; WHEELS],
        iterate: &mut [[f64; MAX_HORIZON]; WHEELS],
    ) {
        let nc = self.cfg.nc;
        let renewed = std::array::from_fn::<bool, WHEELS, _>(|i| {
            self.released[i] || self.surface.is_none_or(|s| s[i] != surfaces[i])
        });
        if renewed.iter().any(|&r| r) {
            for i in 0..WHEELS {
                if renewed[i] && est.slip[i] < rw.wheels[i].optimal_slip {
                    iterate[i][..nc].fill(earned[i]);
                    if self.released[i] {
                        // the release was the protection's move, not the plan's: the
                        // re-application is not charged as a move from zero
                        self.previous[i] = earned[i];
                    }
                }
            }
            self.surface = Some(*surfaces);
        }
    }

    /// The SQP iterations from `iterate` (one for the real-time iteration), each a QP and a
    /// backtracking line search per wheel on the nonlinear cost; `iterate` ends as the plan, the
    /// shifted one if a QP failed.
    fn sqp(
        &mut self,
        est: &Estimate,
        curves: &[Pacejka; WHEELS],
        fz: &[Frozen; WHEELS],
        reference: &[f64; WHEELS],
        iterate: &mut [[f64; MAX_HORIZON]; WHEELS],
        out: &mut NmpcStep,
    ) {
        let nc = self.cfg.nc;
        let tmax = self.weights.max_torque_nm;
        let shifted = *iterate;
        let max_iter = match self.cfg.sqp {
            SqpMode::Rti => 1,
            SqpMode::Converged => self.cfg.sqp_max_iterations.max(1),
        };
        for _ in 0..max_iter {
            self.linearise(est, curves, fz, reference, iterate);
            let res = self.qp.solve(&self.data, &self.weights, self.cfg.qp_solver == QpSolver::Structured);
            out.checked_fallbacks += u32::from(res.checked_fallback);
            out.sqp_iterations += 1;
            out.qp_iterations += res.iterations;
            if !res.ok {
                out.fallback = true;
                *iterate = shifted;
                break;
            }
            let mut largest = 0.0_f64;
            // the full steps' nonlinear costs, the four wheels predicted side by side (each
            // wheel's halvings, if any, alone below)
            let full: [[f64; MAX_HORIZON]; WHEELS] =
                std::array::from_fn(|i| stepped(&iterate[i], &self.qp.step_nm[i], 1.0, nc, tmax));
            let full_cost = (self.cfg.line_search_steps > 0).then(|| {
                let models = std::array::from_fn(|i| self.model(est, &curves[i], &fz[i], i));
                let plans = std::array::from_fn(|i| &full[i][..nc]);
                let preds = WheelModel::outputs_lanes(&models, &est.slip, &plans, self.cfg.np);
                std::array::from_fn::<f64, WHEELS, _>(|i| {
                    self.plan_cost(i, reference[i], &preds[i].slip, &preds[i].eps, &full[i])
                })
            });
            for i in 0..WHEELS {
                let current = iterate[i];
                let candidate = self.line_search(i, est, &curves[i], &fz[i], reference[i], &current, full_cost);
                for j in 0..nc {
                    largest = largest.max((candidate[j] - current[j]).abs());
                }
                iterate[i] = candidate;
            }
            out.slack = self.qp.slack;
            out.last_step_nm = largest;
            if largest < self.cfg.sqp_tolerance_nm {
                break;
            }
        }
    }

    /// Wheel `i`'s step from `current` along the QP's step, halved while its nonlinear cost is
    /// above the current plan's (`line_search_steps` halvings at most; `full_cost`: the full
    /// steps' costs, computed side by side).
    #[allow(clippy::too_many_arguments)] // the wheel's model inputs, as `wheel_cost` takes them
    fn line_search(
        &self,
        i: usize,
        est: &Estimate,
        curve: &Pacejka,
        fz: &Frozen,
        reference: f64,
        current: &[f64; MAX_HORIZON],
        full_cost: Option<[f64; WHEELS]>,
    ) -> [f64; MAX_HORIZON] {
        let (nc, tmax) = (self.cfg.nc, self.weights.max_torque_nm);
        let step = self.qp.step_nm[i];
        // the linearisation's own prediction is the current plan's
        let base_cost = if self.cfg.line_search_steps > 0 {
            let d = &self.data[i];
            self.plan_cost(i, reference, &d.slip, &d.eps, current)
        } else {
            f64::NEG_INFINITY
        };
        let mut scale = 1.0;
        let mut candidate = *current;
        for attempt in 0..=self.cfg.line_search_steps {
            candidate = stepped(current, &step, scale, nc, tmax);
            if attempt == self.cfg.line_search_steps {
                break;
            }
            let cost = match full_cost {
                Some(costs) if attempt == 0 => costs[i],
                _ => self.wheel_cost(est, curve, fz, reference, i, &candidate),
            };
            if cost <= base_cost {
                break;
            }
            scale *= 0.5;
        }
        candidate
    }

    /// Wheel `i`'s plan capped (module docs, "Capacity cap": below the low speed the earned
    /// capacity; else through the valve lag the command that keeps the applied torque within the
    /// cap), released on a drop of grip read in one period and by the locked-wheel protection.
    #[allow(clippy::too_many_arguments)] // the step's inputs and the limits computed from them
    fn cap_and_protect(
        &mut self,
        i: usize,
        measured: &Estimate,
        est: &Estimate,
        rw: &RunwayEstimate,
        curves: &[Pacejka; WHEELS],
        limits: &Limits,
        plan: &mut [f64; MAX_HORIZON],
    ) {
        let (nc, tmax) = (self.cfg.nc, self.weights.max_torque_nm);
        let Limits { capacity, earned, first_sample } = *limits;
        let unearned = limits.unearned(i);
        let cap = if est.v_mps < self.cfg.low_speed_mps {
            earned[i]
        } else if (self.cfg.capacity_cap_ratio > 0.0 || unearned) && !first_sample {
            // on the torque the brake applies by the end of the period: through a valve lag
            // the command may lead (T₁ = u + (T₀ − u) e^{−Δt/τ} ≤ cap ⇔ u ≤ (cap − T₀ d)/(1 − d))
            let applied = if unearned { earned[i] } else { self.cap_ratio_at(est.slip[i], &curves[i]) * capacity[i] };
            let lead = if self.actuator_lag_s > 0.0 {
                let d = (-self.dt / self.actuator_lag_s).exp();
                let t0 = if est.actuator_nm[i].is_finite() { est.actuator_nm[i] } else { 0.0 };
                (applied - t0 * d) / (1.0 - d)
            } else {
                applied
            };
            lead.clamp(0.0, tmax)
        } else {
            tmax
        };
        for t in plan.iter_mut().take(nc) {
            *t = t.min(cap);
        }
        // a drop of grip read in one period: the slip jumped past the identified optimum at
        // a torque that did not rise, and the measured friction fell below what the curve
        // gives there; the identifier learns it a sample later, the brake lets go now
        let optimum = rw.wheels[i].optimal_slip;
        let jumped = measured.slip[i] - self.last_slip[i] > DROP_RISE_SHARE * optimum;
        let not_raised = est.actuator_nm[i] <= 1.05 * self.last_actuator[i];
        let fell = est.mu[i] < (1.0 - GRIP_CLAIM_TOLERANCE) * curves[i].mu(measured.slip[i]);
        if !first_sample && measured.slip[i] > optimum && jumped && not_raised && fell {
            *plan = [0.0; MAX_HORIZON];
        }
        self.last_slip[i] = measured.slip[i];
        self.last_actuator[i] = est.actuator_nm[i];
        // the protection reads the estimate as it is, not the model-corrected slip
        self.released[i] = measured.slip[i] > self.cfg.lock_release_slip;
        if self.released[i] {
            self.kinematic[i].restart();
            // locked-wheel protection: release; the next plan starts from zero, or from the
            // capacity once the wheel is back on the stable side
            *plan = [0.0; MAX_HORIZON];
        }
    }

    /// What each wheel's next measured output will be under `torque` (module docs of
    /// [`crate::feedback`]): the prediction over one sample from the corrected slip, and its
    /// derivative to `d̂` by a finite difference of the initial slip.
    fn predict_measurements(
        &mut self,
        est: &Estimate,
        curves: &[Pacejka; WHEELS],
        fz: &[Frozen; WHEELS],
        surfaces: &[usize; WHEELS],
        torque: &[f64; WHEELS],
    ) {
        const H: f64 = 1e-4;
        let (r, g, dt, a) = (self.p.wheel_radius_m, self.p.gravity_mps2, self.dt, self.alpha);
        for i in 0..WHEELS {
            if self.released[i] {
                self.observers[i].restart(&self.cfg.feedback);
                continue;
            }
            let output = |x0: f64| {
                let pred = self.model(est, &curves[i], &fz[i], i).outputs(x0, &torque[i..=i], 1);
                let omega0 = (1.0 - x0) * fz[i].v0 / r;
                (a * pred.slip[0], (1.0 - a) * r * (omega0 - pred.omega[0]) / (g * dt))
            };
            let x0 = est.slip[i];
            let (s0, e0) = output(x0);
            let (s1, e1) = output(x0 + H);
            // ŷ(d̂) = α (λ_1(λ̂ − d̂) + d̂) + (1 − α) η̄_1(λ̂ − d̂)
            let gain = a - (s1 - s0) / H - (e1 - e0) / H;
            let output = s0 + e0;
            self.observers[i].pending =
                (output.is_finite() && gain.is_finite()).then_some(Predicted { output, gain, surface: surfaces[i] });
        }
    }
}

/// The plan `current` moved by `scale` times the QP's `step` in its first `nc` torques, each
/// within `[0, tmax]` (the rest of the horizon as it was): a line-search candidate.
fn stepped(
    current: &[f64; MAX_HORIZON],
    step: &[f64; MAX_HORIZON],
    scale: f64,
    nc: usize,
    tmax: f64,
) -> [f64; MAX_HORIZON] {
    let mut candidate = *current;
    for j in 0..nc {
        candidate[j] = (current[j] + scale * step[j]).clamp(0.0, tmax);
    }
    candidate
}
