//! Runway identification, section III.B (pure: no IPC, no clock, no files).
//!
//! Every window of `window_s` (the paper's `T`) the identifier averages its inputs over the
//! window (the paper's mean filter), pooled over the four wheels, and classifies the surface
//! twice:
//!
//! 1. **Slip–friction plane (Fig. 4).** At the window's mean slip `λ̄`, each configured surface
//!    `s` predicts `μ_s(λ̄)`. The regions are bounded by the midpoints between neighbouring
//!    curves, i.e. the verdict is the surface whose curve is nearest to the mean friction `μ̄`.
//!    At low slip the curves crowd together (all start at μ = 0): the plane gives no verdict when
//!    the two curves nearest to `μ̄` are closer than `min_separation` at `λ̄`.
//! 2. **Friction–slope plane in the stable zone (Fig. 5).** Each surface traces the curve
//!    `(μ_s(λ), μ_s'(λ))` for `0 ≤ λ ≤ λ_opt,s`. The verdict is the surface whose curve passes
//!    nearest to the window's mean `(μ̄, κ̄)` of the fresh slope estimates of eq. (13) (slope axis
//!    divided by `slope_scale` to make the two axes comparable). This plane only judges windows in
//!    the stable zone (`λ̄` below the smallest optimal slip), with at least `min_fresh_share` of
//!    the samples carrying a fresh slope, and slopes clipped to `±slope_clip`. The plane has no
//!    slip axis, so a curve may pass near `(μ̄, κ̄)` at a slip far from `λ̄`: every curve passes
//!    `(μ_max, 0)` at its own optimum, and near wet's peak (0.40 at slip 0.12) a declared curve
//!    peaking at 0.3999 at slip 0.4 was as near; taken as the worse, it set the NMPC's slip target
//!    at 0.4 on wet and locked the wheels (a Monte Carlo stop: 69 lock events the reference
//!    avoids). So the plane weighs only the surfaces whose curve gives, at `λ̄`, a friction within
//!    `SLOPE_PLANE_MU_TOLERANCE` = 0.1 (twice the default `min_separation`) of `μ̄`: it still
//!    decides at low slip, where the curves crowd within it, and never names a surface that the
//!    friction measured at the measured slip rules out.
//!
//! The final verdict is the **worse** of the two (lower peak friction), as the paper's logic
//! takes the lower-adhesion result; with one verdict it is that one; with none (weak evidence,
//! e.g. at the very start when the slip is still zero) the last result is held. Before the
//! first verdict the identifier reports `initial_surface`.
//!
//! **Sudden loss of grip.** A window that straddles a drop of grip averages the two surfaces,
//! and its verdict is one between them (dry → ice passed through wet for 20–45 ms, while the
//! controller planned with the wrong curve). A drop shows within one sample in what the wheels
//! do: the friction they carry (eq. 12, from the measured wheel deceleration) falls below what
//! the surface in force gives at their slip. The friction estimate is the mean over the last
//! period (it comes from the wheel's speed change over the period), so each surface is judged by
//! the mean of its curve along the period's slip path, taken as linear from `λ_{k−1}` to `λ_k`
//! (`μ̄_s = mean μ_s(λ)` over that path, 9 points): paired with the end slip, a wheel spinning
//! up fast after a release looks like ice on a wet runway, and paired with the mid slip a
//! release to free rolling looks like a drop (the curve is concave there). With `detect_changes`,
//! a sample whose mean friction (over the wheels) lies more than `min_separation` below `μ̄` of
//! the surface in force moves the identifier at once, and starts a new window, to the worst
//! (least peak friction) of the surfaces that lie as near to it as the nearest, within
//! `min_separation` — provided the surface in force is not among them and that worst one has
//! less peak friction: with one such surface it is the nearest; with two curves that cannot be
//! told apart there (a declared surface much like ice beside ice) the drop is taken to the worse,
//! where a rule that asked for a unique nearest refused it and left the wheels on the old
//! surface's torques (a Monte Carlo stop: 2 160 lock events beyond the reference's). The other way round (more friction than the surface
//! in force gives along the path, nearest to a surface of higher peak friction) needs two
//! samples in a row that agree, since a false rise can lock a wheel where a false drop only
//! costs braking. One sample of the path rule was tried before the first verdict: a 10 m/s dry
//! stop went from 98.13 to 98.57 %, but noisy 10 m/s stops on wet rose to dry on their first
//! sample and locked (seeds 4 and 5: 3 and 2 lock events at 0.01 s): the wheel settles within
//! the period (its time constant `J v / (r² N μ')` is 2–5 ms at 10 m/s), so the linear slip
//! path misjudges the period's mean friction.
//!
//! **The start.** Until its first verdict a group's surface is only the assumption
//! (`initial_surface`), and the first braked period decides a short stop (a 5 m/s stop lasts
//! 150 periods). With detect_changes, each sample of that time is judged by what each surface
//! would have made the wheel do over the period: eq. (1)'s wheel equation `J ω̇ = r μ_s(λ) N −
//! T`, integrated over the period from the previous sample's slip and speed under the period's
//! torque and the estimated load (16 linearly implicit sub-steps), gives the slip `λ_s` the
//! wheel would end at on `s`. A surface of more grip holds the wheel at less slip, so `s` is
//! ruled out when the measured slip is more than `START_SLIP_TOLERANCE` = 0.01 below `λ_s`; the
//! verdict is the surface of least peak friction not ruled out, taken at once if it has more
//! grip than the assumption. It needs an accurate slip, which the estimator gives at the start
//! from the free-rolling wheels (0.1–0.5 % against the ground-speed sensor's 1 % and spikes):
//! under an ice-level torque at 5 m/s the wheel ends a period at slip 0.012 on dry, 0.04 on wet,
//! more on ice. With no torque all surfaces predict the same slip and nothing is ruled out.
//! With a valve lag (`with_actuator_lag`) the torque over the period is the first-order
//! response from the actuator torque of the sample before to the command that the two actuator
//! readings imply. Measured (`antiskid simulate`, msd-nmpc, noise-free): v0 = 5 m/s on the
//! mixed runway 97.21 → 98.16 % (causal reference 98.47 %), 10 m/s 98.63 → 99.07 % (99.27 %),
//! the default stop 99.93 → 99.95 %; noisy stops from 10 and 20 m/s on dry, wet and ice, seeds
//! 1–12: no lock in 72.
//!
//! **A rise.** Later in the stop the same test (with `RISE_SLIP_TOLERANCE` = 0.03, for the
//! observer's speed error) moves a group to a surface of more grip at once, where the path rule
//! needs two samples: it judges only a period that starts on the stable side of the surface in
//! force (slip ≤ 1.05 λ_opt; beyond it the wheel's response is ill-conditioned) at 6 m/s or
//! more (below, the slip estimate is poor: at 1.35 m/s a noise-free released wheel read slip 0.0
//! for 0.025 and rose to wet on ice; the floor was 3 m/s until the noisy stops below).
//! Measured on dry/ice patches of 0.2 s (`patchy-0.2s`, noise-free, at the floor of 3 m/s):
//! 97.82 → 98.60 % (causal reference 98.70 %), each ice → dry change reaching the
//! dry peak two periods sooner; at a tolerance of 0.02 within 0.06 pp of that, but without the
//! two conditions 0.5 s patches then had 68 lock events beyond the reference's (the released
//! wheels at 1.35 m/s); noisy 0.2 s patches, seeds 1–3: no lock beyond the reference's.
//!
//! **A false rise.** A rise is where noise does harm: a slip estimate that reads low (a spike of
//! the speed reference, or of the paper's estimate noise) looks like a wheel that slips less,
//! i.e. more grip, and the torque of the better surface locks the wheel within a period or two
//! at low speed. Three guards, each from the Monte Carlo runs (`docs/montecarlo.md`): the rise
//! test judges the group's slip after a [`KinematicFilter`] (what the wheel speeds show; the
//! NMPC's tuning), from 6 m/s up (`RISE_MIN_SPEED_MPS`; was 3: a rise found that late is worth
//! little, since the efficiency is a mean over distance and the stop has `v²/2a` ≈ 2–9 m to go);
//! and after a sample whose slip fell further than the wheel speeds show
//! (`KINEMATIC_SLIP_TOLERANCE`; a jump upwards cannot look like grip and is not judged) no rise
//! is taken for `INCONSISTENT_HOLD` samples, neither by the rise test, nor by the path rule, nor
//! by a window's verdict. Measured on 300 noisy stops on the built-in surfaces (seed 7,
//! `builtin_share = 1`, `noise_share = 1`, with the NMPC's kinematic filter on): 14 stops with a
//! lock the reference avoids (43 events) at a floor of 6 m/s against 32 (110) at 3 m/s; with
//! the filtered slip 12 (38); with the hold on all three rules 10 (26), the gap's median
//! unchanged (0.267 pp). A window's verdict of more grip is not taken below the rise test's
//! speed floor either (a released wheel's window at 5.9 m/s on ice, read as wet by the slope
//! plane on noisy estimates, locked a wheel: the campaign's `alpha-0-noise`).
//!
//! **Per wheel.** A split-μ runway puts different surfaces under the wheels, and the evidence
//! (each wheel's slip, friction and slope) is per wheel. With `pooling = "wheel"` (the default)
//! every wheel has its own window, planes and change detection, all as above on its own
//! samples; `"gear"` pools the two wheels of each main gear, `"runway"` all four (the paper's
//! identifier: one verdict). The verdict of the runway as a whole (`RunwayEstimate::surface`,
//! the trace's `runway_identified`) is the worst of the wheels'. Measured (`antiskid simulate`,
//! msd-nmpc): on the noisy mixed runway, seeds 1–5, the three give the same stop to the
//! centimetre (no wheel ever disagreed); on a runway with ice under one wheel from 3 s to 9 s
//! (`wheel_surfaces = { lo = "ice", li = "dry", ri = "dry", ro = "dry" }`), then wet/ice/dry/wet,
//! per-wheel pooling stops in 549.3 m at 99.89 % without a lock, per-gear pooling (the gear's
//! verdict between ice and dry) in 620.7 m at 88.1 % with 176 lock events.
//!
//! All region boundaries come from the configured curves ([`antiskid_model::Surface`]), so a
//! custom surface joins the classification without new constants.

use antiskid_model::runway::worst_wheel;
use antiskid_model::signals::{
    Estimate, KinematicFilter, KinematicTuning, RunwayEstimate, WheelRunway, kinematic_slip_change,
};
use antiskid_model::{AircraftParams, Pacejka, Surface, WHEELS};
use serde::{Deserialize, Serialize};

/// Which wheels share their evidence (config key `identifier.pooling`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pooling {
    /// All four wheels pooled into one verdict for the whole runway (the paper's identifier).
    Runway,
    /// The two wheels of each main gear pooled (left: lo, li; right: ri, ro): a verdict per
    /// side.
    Gear,
    /// Each wheel judged on its own evidence.
    #[default]
    Wheel,
}

impl Pooling {
    /// The group of each wheel and the number of groups.
    fn groups(self) -> ([usize; WHEELS], usize) {
        match self {
            Self::Runway => ([0; WHEELS], 1),
            Self::Gear => ([0, 0, 1, 1], 2),
            Self::Wheel => ([0, 1, 2, 3], WHEELS),
        }
    }
}

/// Identifier settings (config section `[identifier]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifierConfig {
    /// Window length T (s).
    pub window_s: f64,
    /// Smallest friction gap between the two nearest curves for the slip–friction plane to judge.
    pub min_separation: f64,
    /// Divisor of the slope axis in the friction–slope plane.
    pub slope_scale: f64,
    /// Slopes are clipped to ± this before averaging.
    pub slope_clip: f64,
    /// Share of samples with a fresh slope the friction–slope plane needs.
    pub min_fresh_share: f64,
    /// Surface reported until the first verdict.
    pub initial_surface: String,
    /// Go to a worse surface within one sample when the wheels show a sudden loss of grip, to a
    /// better one within two when they show more grip than the surface in force gives (module
    /// docs).
    pub detect_changes: bool,
    /// Which wheels pool their evidence into one verdict (module docs: split runways).
    pub pooling: Pooling,
}

impl Default for IdentifierConfig {
    fn default() -> Self {
        Self {
            window_s: 0.025,
            min_separation: 0.05,
            slope_scale: 20.0,
            slope_clip: 40.0,
            min_fresh_share: 0.5,
            initial_surface: "ice".into(),
            detect_changes: true,
            pooling: Pooling::default(),
        }
    }
}

const CURVE_POINTS: usize = 64;
/// Below this ground speed the start test gives no verdict (the slip's denominator).
const START_MIN_SPEED_MPS: f64 = 1.0;
/// Slip by which the wheels may fall short of a surface's prediction and still be on it (the
/// start test): the wheel-speed noise (0.4 % at 5 m/s) and the ground-speed estimate's error at
/// the start (about 0.1 %) with margin.
const START_SLIP_TOLERANCE: f64 = 0.01;
/// The same later in the stop, where the ground-speed estimate's error is that of the observer
/// (about 0.6 % RMS with the default noise): module docs, a rise.
const RISE_SLIP_TOLERANCE: f64 = 0.03;
/// Largest difference between the estimated slip's change over a period and the one the wheel
/// speeds and the speed estimate give for a rise to be judged (noise-free they agree to ~1e-5;
/// a 0.05 slip-estimate spike of the paper's noise model is rejected).
const KINEMATIC_SLIP_TOLERANCE: f64 = 0.02;
/// After such a jump no rise is judged for this many samples (50 ms at 5 ms: a spike of the
/// estimate lasts 20 ms by default, and its samples after the first agree with each other).
const INCONSISTENT_HOLD: u32 = 10;

/// Later in the stop the rise test judges only a period that starts at most this share of the
/// optimal slip of the surface in force (the stable side, where the wheel's response to the
/// torque is well conditioned).
const RISE_STABLE_SHARE: f64 = 1.05;
/// ... and at this ground speed or more (m/s): lower, the slip estimate is poor (module docs: a
/// rise).
const RISE_MIN_SPEED_MPS: f64 = 6.0;
/// The friction–slope plane only weighs a surface whose curve gives, at the window's mean slip,
/// a friction within this of the mean friction (module docs: the friction–slope plane).
const SLOPE_PLANE_MU_TOLERANCE: f64 = 0.1;

/// The evidence and verdict of one group of wheels (module docs: pooling).
#[derive(Clone, Copy, Debug, Default)]
struct Group {
    /// The wheels of the group (a mask over the four).
    wheels: [bool; WHEELS],
    /// Samples in the window so far.
    n: u32,
    sum_slip: f64,
    sum_mu: f64,
    sum_slope: f64,
    n_slope: u32,
    /// The surface in force.
    current: usize,
    /// The previous sample's slip, mean over the group's wheels (for the period's slip path).
    previous_slip: f64,
    /// A better surface the previous sample showed (a rise needs two samples).
    rise: Option<usize>,
    /// The planes' verdicts of the group's last window (or change).
    by: (Option<usize>, Option<usize>),
    /// The surface in force is only the starting assumption (no verdict yet).
    assumed: bool,
    /// The previous sample's ground-speed estimate, 0 before the first sample.
    previous_v: f64,
    /// The previous sample's actuator torque, mean over the group's wheels.
    previous_torque: f64,
    /// Samples left during which no rise is judged: the slip estimate lately jumped beyond what
    /// the wheel speeds show (a spike of the estimate).
    inconsistent_hold: u32,
    /// The group's slip filtered with its wheels' deceleration (module docs: a rise), and its
    /// value at the previous sample.
    kinematic: KinematicFilter,
    previous_filtered: f64,
}

impl Group {
    fn size(&self) -> f64 {
        self.wheels.iter().filter(|&&w| w).count() as f64
    }

    /// The mean over the group's wheels of `x`.
    fn mean(&self, x: &[f64; WHEELS]) -> f64 {
        (0..WHEELS).filter(|&i| self.wheels[i]).map(|i| x[i]).sum::<f64>() / self.size()
    }

    fn restart_window(&mut self) {
        self.n = 0;
        self.sum_slip = 0.0;
        self.sum_mu = 0.0;
        self.sum_slope = 0.0;
        self.n_slope = 0;
    }
}

/// The identifier.
#[derive(Clone, Debug)]
pub struct Identifier {
    p: AircraftParams,
    cfg: IdentifierConfig,
    surfaces: Vec<Surface>,
    /// Surface indices by ascending peak friction (ties by index).
    by_peak: Vec<usize>,
    /// Stable-zone curves (μ, κ / slope_scale) per surface.
    curves: Vec<[(f64, f64); CURVE_POINTS]>,
    alpha: f64,
    window_steps: u32,
    dt: f64,
    /// The brake's valve lag τ_a (0: none), for the torque over a period.
    actuator_lag_s: f64,
    min_ops: f64,
    /// The group of each wheel, and the groups (the first `n_groups` are used).
    group_of: [usize; WHEELS],
    groups: [Group; WHEELS],
    n_groups: usize,
    last: RunwayEstimate,
    /// The step of the last estimate fed in.
    previous_step: Option<u64>,
}

impl Identifier {
    /// `initial` is the surface (an index into `surfaces`) to start from under each wheel (the
    /// index of `cfg.initial_surface` for a new stop); a group starts from the worst of its
    /// wheels'.
    pub fn new(
        p: AircraftParams,
        cfg: IdentifierConfig,
        surfaces: Vec<Surface>,
        initial: [usize; WHEELS],
        alpha: f64,
        dt: f64,
    ) -> Self {
        let curves = surfaces
            .iter()
            .map(|s| {
                let mut c = [(0.0, 0.0); CURVE_POINTS];
                for (j, pt) in c.iter_mut().enumerate() {
                    let lam = s.optimal_slip * j as f64 / (CURVE_POINTS - 1) as f64;
                    *pt = (s.curve.mu(lam), s.curve.dmu(lam) / cfg.slope_scale);
                }
                c
            })
            .collect();
        let window_steps = ((cfg.window_s / dt).round() as u32).max(1);
        let min_ops = surfaces.iter().map(|s| s.optimal_slip).fold(f64::INFINITY, f64::min);
        let (group_of, n_groups) = cfg.pooling.groups();
        let mut groups = [Group::default(); WHEELS];
        for (i, &g) in group_of.iter().enumerate() {
            // the group's first wheel, or one on a surface of less grip than the group's so far
            let first = !groups[g].wheels.iter().any(|&w| w);
            if first || surfaces[initial[i]].peak_mu < surfaces[groups[g].current].peak_mu {
                groups[g].current = initial[i];
            }
            groups[g].wheels[i] = true;
            groups[g].assumed = true;
        }
        let mut by_peak: Vec<usize> = (0..surfaces.len()).collect();
        by_peak.sort_by(|&a, &b| surfaces[a].peak_mu.total_cmp(&surfaces[b].peak_mu));
        let mut id = Self {
            p,
            cfg,
            surfaces,
            by_peak,
            curves,
            alpha,
            window_steps,
            dt,
            actuator_lag_s: 0.0,
            min_ops,
            group_of,
            groups,
            n_groups,
            last: RunwayEstimate::default(),
            previous_step: None,
        };
        id.last = id.report(0, 0.0, 0.0, false);
        id
    }

    /// The brake's valve lag τ_a (`brake.actuator_time_constant_s`; 0, the default: none): the
    /// torque over a period then moves from the actuator torque of the sample before towards the
    /// command.
    pub fn with_actuator_lag(mut self, lag_s: f64) -> Self {
        self.actuator_lag_s = lag_s.max(0.0);
        self
    }

    /// The torque over the last period as `(start, command, e^{−Δt/τ_a})`, from the actuator
    /// torques at its start and end: `T(t) = u + (T_0 − u) e^{−t/τ_a}`, so
    /// `u = (T_1 − T_0 e^{−Δt/τ_a}) / (1 − e^{−Δt/τ_a})`; without a lag `u = T_1` throughout.
    fn period_torque(&self, start: f64, end: f64) -> (f64, f64, f64) {
        if self.actuator_lag_s <= 0.0 {
            return (end, end, 0.0);
        }
        let decay = (-self.dt / self.actuator_lag_s).exp();
        (start, (end - start * decay) / (1.0 - decay), decay)
    }

    /// The result in force.
    pub fn last(&self) -> &RunwayEstimate {
        &self.last
    }

    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }

    /// The result of the groups' verdicts in force at speed `v`: each wheel its group's, the
    /// runway the worst group's.
    fn report(&self, step: u64, t: f64, v: f64, fresh: bool) -> RunwayEstimate {
        let current = self.group_of.map(|g| self.groups[g].current);
        let wheels = WheelRunway::of_surfaces(&self.p, &self.surfaces, current, v, self.alpha);
        let worst = worst_wheel(&self.surfaces, &current);
        RunwayEstimate::of_wheels(step, t, fresh, self.groups[self.group_of[worst]].by, wheels, worst)
    }

    /// Verdict of the slip–friction plane for mean slip `slip` and mean friction `mu`.
    pub fn classify_slip_mu(&self, slip: f64, mu: f64) -> Option<usize> {
        let mut best = (f64::INFINITY, usize::MAX);
        for (j, s) in self.surfaces.iter().enumerate() {
            let d = (s.curve.mu(slip) - mu).abs();
            if d < best.0 {
                best = (d, j);
            }
        }
        // the nearest curve must stand clear of every other curve at this slip
        let nearest = self.surfaces[best.1].curve.mu(slip);
        let gap = self
            .surfaces
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != best.1)
            .map(|(_, s)| (s.curve.mu(slip) - nearest).abs())
            .fold(f64::INFINITY, f64::min);
        (slip > 0.0 && gap >= self.cfg.min_separation).then_some(best.1)
    }

    /// Verdict of the friction–slope plane for mean slip `slip`, mean friction `mu` and mean
    /// slope `slope`: among the surfaces whose curve gives about `mu` at `slip`
    /// (`SLOPE_PLANE_MU_TOLERANCE`), the one whose stable-zone curve passes nearest.
    pub fn classify_mu_slope(&self, slip: f64, mu: f64, slope: f64) -> Option<usize> {
        let k = slope / self.cfg.slope_scale;
        let mut best = (f64::INFINITY, usize::MAX);
        for (j, c) in self.curves.iter().enumerate() {
            if (self.surfaces[j].curve.mu(slip) - mu).abs() > SLOPE_PLANE_MU_TOLERANCE {
                continue;
            }
            let d = c.iter().map(|&(m, s)| (m - mu).powi(2) + (s - k).powi(2)).fold(f64::INFINITY, f64::min);
            if d < best.0 {
                best = (d, j);
            }
        }
        (best.1 != usize::MAX).then_some(best.1)
    }

    /// The surface this sample moves group `g` to, if any: one of lower peak friction at once,
    /// one of higher peak friction when the previous sample showed it too (module docs: sudden
    /// loss of grip). `slip` and `mu` are this sample's means over the group's wheels.
    fn change_in(&mut self, g: usize, slip: f64, mu: f64) -> Option<usize> {
        let group = &self.groups[g];
        let (from, to) = (group.previous_slip, slip);
        let path = |s: &Surface| (0..9).map(|j| s.curve.mu(from + (to - from) * f64::from(j) / 8.0)).sum::<f64>() / 9.0;
        let sep = self.cfg.min_separation;
        let now = &self.surfaces[group.current];
        let here = path(now);
        let (below, above) = (mu < here - sep, mu > here + sep);
        if !below && !above {
            self.groups[g].rise = None;
            return None;
        }
        // the nearest surface, clear of every other by the separation (the surface in force's
        // path mean is `here`)
        let current = group.current;
        let distance = |j: usize| (if j == current { here } else { path(&self.surfaces[j]) } - mu).abs();
        let (mut best, mut second) = ((f64::INFINITY, usize::MAX), f64::INFINITY);
        for j in 0..self.surfaces.len() {
            let d = distance(j);
            if d < best.0 {
                second = best.0;
                best = (d, j);
            } else if d < second {
                second = d;
            }
        }
        let clear = second - best.0 >= sep && best.1 != usize::MAX;
        let peak = if clear { self.surfaces[best.1].peak_mu } else { now.peak_mu };
        if below {
            // less grip: the surfaces as near to the sample as the nearest, within the
            // separation, cannot be told apart; if the surface in force is not among them, the
            // worst of them (least peak friction) is taken at once. With one such surface this
            // is the nearest; with two of nearly the same curve (a declared surface beside ice)
            // the drop is no longer refused for want of a unique nearest.
            let near = |j: &usize| distance(*j) < best.0 + sep;
            let worst = (0..self.surfaces.len())
                .filter(near)
                .min_by(|&a, &b| self.surfaces[a].peak_mu.total_cmp(&self.surfaces[b].peak_mu));
            let current_near = near(&current);
            self.groups[g].rise = None;
            if best.1 != usize::MAX
                && !current_near
                && let Some(w) = worst
                && self.surfaces[w].peak_mu < now.peak_mu
            {
                return Some(w);
            }
            return None;
        }
        // more grip than the surface in force gives: two samples in a row must show it, and
        // none while the slip estimate lately jumped beyond what the wheel speeds show
        let rise = (above && peak > now.peak_mu && group.inconsistent_hold == 0).then_some(best.1);
        let confirmed = rise.is_some() && rise == self.groups[g].rise;
        self.groups[g].rise = rise;
        if confirmed { rise } else { None }
    }

    /// The slip a wheel reaches at the end of one period on `curve`, from slip `from` at ground
    /// speed `v0` to speed `v1`, under torque `torque` and load `load` (eq. 1's wheel equation
    /// `J ω̇ = r μ(λ) N − T`, linearly implicit Euler in 16 sub-steps: stable where the tyre's
    /// time constant `J v / (r² N μ')` is shorter than a sub-step).
    fn slip_after(&self, curve: &Pacejka, from: f64, v0: f64, v1: f64, torque: (f64, f64, f64), load: f64) -> f64 {
        const SUBSTEPS: u32 = 16;
        let (r, j) = (self.p.wheel_radius_m, self.p.wheel_inertia_kgm2);
        let h = self.dt / f64::from(SUBSTEPS);
        let (t0, u, decay) = torque;
        let mut omega = v0 * (1.0 - from) / r;
        for n in 0..SUBSTEPS {
            let frac = f64::from(n) / f64::from(SUBSTEPS);
            let v = v0 + (v1 - v0) * frac;
            // the torque at the sub-step's middle (no valve lag: `decay` is 0, and so its power)
            let torque = if decay == 0.0 { u } else { u + (t0 - u) * decay.powf(frac + 0.5 / f64::from(SUBSTEPS)) };
            let slip = 1.0 - omega * r / v;
            let (mu, dmu) = curve.mu_and_slope(slip);
            let f = (r * mu * load - torque) / j;
            let df = -r * r * load * dmu / (j * v);
            omega = (omega + h * f / (1.0 - h * df).max(1.0)).max(0.0);
        }
        1.0 - omega * r / v1
    }

    /// A rise of group `g` from one sample (module docs: the start, and a rise): the surface of
    /// least peak friction whose curve could have let the wheels slip as little as they did over
    /// the last period, if that is one of more grip than the surface in force.
    fn rise_in(&self, g: usize, e: &Estimate, slip: f64) -> Option<usize> {
        let group = &self.groups[g];
        let (v0, v1) = (group.previous_v, e.v_mps);
        let torque = group.mean(&e.actuator_nm);
        if v0 < START_MIN_SPEED_MPS || v1 < START_MIN_SPEED_MPS || torque <= 0.0 {
            return None;
        }
        let tol = if group.assumed { START_SLIP_TOLERANCE } else { RISE_SLIP_TOLERANCE };
        // later in the stop: from the stable side only, above the speed floor
        let stable = group.previous_filtered <= RISE_STABLE_SHARE * self.surfaces[group.current].optimal_slip;
        if !group.assumed && (v1 < RISE_MIN_SPEED_MPS || !stable) {
            return None;
        }
        if group.inconsistent_hold > 0 {
            return None;
        }
        let from = group.previous_filtered;
        let torque = self.period_torque(group.previous_torque, torque);
        let load = e.load_wheel_n;
        // the surface of least grip that the wheels' slip allows, if it has more grip than the
        // one in force: no rise if one of no more grip allows it (the one in force, mostly, so
        // it is looked at first), else the first of more grip in peak order
        let allows = |j: usize| slip >= self.slip_after(&self.surfaces[j].curve, from, v0, v1, torque, load) - tol;
        let current_peak = self.surfaces[group.current].peak_mu;
        let no_more_grip = |j: &usize| *j != group.current && self.surfaces[*j].peak_mu <= current_peak;
        if allows(group.current) || self.by_peak.iter().copied().filter(no_more_grip).any(allows) {
            return None;
        }
        self.by_peak.iter().copied().filter(|&j| self.surfaces[j].peak_mu > current_peak).find(|&j| allows(j))
    }

    /// Whether group `g`'s slip fell over the last period no further than its wheel speeds show:
    /// over one period `λ = 1 − r ω / v` changes by `(g η Δt + (1 − λ) Δv) / v`, `η` the
    /// measured deceleration; a slip estimate that fell below that carries an estimation error (a
    /// spike of the speed reference or of the estimate), not the wheel slipping less. Only a fall
    /// is judged: a slip that reads too low is what looks like more grip (a jump upwards, the
    /// spike's end among them, cannot make a false rise).
    fn kinematically_consistent(&self, g: usize, e: &Estimate, slip: f64) -> bool {
        let group = &self.groups[g];
        let (v0, v1, from) = (group.previous_v, e.v_mps, group.previous_slip);
        if v0 <= 0.0 || v1 < START_MIN_SPEED_MPS {
            return true;
        }
        let kinematic = kinematic_slip_change(self.p.gravity_mps2, group.mean(&e.eta), self.dt, from, v1 - v0, v1);
        slip - from - kinematic >= -KINEMATIC_SLIP_TOLERANCE
    }

    /// The verdict of group `g`'s full window, if the evidence gives one.
    fn window_verdict(&self, g: usize) -> (Option<usize>, Option<usize>, Option<usize>) {
        let group = &self.groups[g];
        let samples = f64::from(group.n) * group.size();
        let slip = group.sum_slip / samples;
        let mu = group.sum_mu / samples;
        let v1 = self.classify_slip_mu(slip, mu);
        let stable = slip < self.min_ops && f64::from(group.n_slope) >= self.cfg.min_fresh_share * samples;
        let v2 =
            if stable { self.classify_mu_slope(slip, mu, group.sum_slope / f64::from(group.n_slope)) } else { None };
        let verdict = match (v1, v2) {
            (Some(a), Some(b)) => Some(if self.surfaces[b].peak_mu < self.surfaces[a].peak_mu { b } else { a }),
            (Some(a), None) => Some(a),
            (None, Some(b)) => Some(b),
            (None, None) => None,
        };
        (verdict, v1, v2)
    }

    /// Feed one estimate; at the end of each group's window a new verdict is taken (and, with
    /// `detect_changes`, on a sample that shows a sudden change of grip).
    pub fn update(&mut self, e: &Estimate) -> RunwayEstimate {
        let mut fresh = false;
        let mut changed = false;
        // the checks against one period's motion need the period before: after a gap (estimates
        // the identifier never saw) they wait a sample
        let consecutive = self.previous_step.is_some_and(|p| e.step == p + 1);
        self.previous_step = Some(e.step);
        for g in 0..self.n_groups {
            let slip = self.groups[g].mean(&e.slip);
            let hold = &mut self.groups[g].inconsistent_hold;
            *hold = hold.saturating_sub(1);
            if consecutive && !self.kinematically_consistent(g, e, slip) {
                self.groups[g].inconsistent_hold = INCONSISTENT_HOLD;
            }
            let group = &mut self.groups[g];
            if !consecutive {
                group.kinematic.restart();
            }
            let filtered = group.kinematic.update(
                &KinematicTuning::DEFAULT,
                self.dt,
                self.p.gravity_mps2,
                slip,
                group.mean(&e.eta),
                e.v_mps,
            );
            let change = if self.cfg.detect_changes {
                let rise = if consecutive { self.rise_in(g, e, filtered) } else { None };
                let change = self.change_in(g, slip, self.groups[g].mean(&e.mu));
                rise.or(change)
            } else {
                None
            };
            let group = &mut self.groups[g];
            group.previous_slip = slip;
            group.previous_filtered = filtered;
            group.previous_v = e.v_mps;
            group.previous_torque = group.mean(&e.actuator_nm);
            if let Some(s) = change {
                group.assumed = false;
                group.current = s;
                group.restart_window();
                group.by = (Some(s), None);
                fresh = true;
                changed = true;
                continue;
            }
            for i in (0..WHEELS).filter(|&i| group.wheels[i]) {
                group.sum_slip += e.slip[i];
                group.sum_mu += e.mu[i];
                if e.slope_fresh[i] {
                    group.sum_slope += e.slope[i].clamp(-self.cfg.slope_clip, self.cfg.slope_clip);
                    group.n_slope += 1;
                }
            }
            group.n += 1;
            if group.n < self.window_steps {
                continue;
            }
            let (verdict, v1, v2) = self.window_verdict(g);
            let group = &mut self.groups[g];
            // a window that would rise while the slip estimate lately jumped beyond what the
            // wheel speeds show, or below the rise test's speed floor, is not taken (module
            // docs: a false rise)
            let verdict = verdict.filter(|&s| {
                group.assumed
                    || (group.inconsistent_hold == 0 && e.v_mps >= RISE_MIN_SPEED_MPS)
                    || self.surfaces[s].peak_mu <= self.surfaces[group.current].peak_mu
            });
            if let Some(s) = verdict {
                group.current = s;
                group.assumed = false;
                fresh = true;
            }
            group.by = (v1, v2);
            group.restart_window();
            changed = true;
        }
        if changed {
            self.last = self.report(e.step, e.t_s, e.v_mps, fresh);
        } else {
            self.last.step = e.step;
            self.last.t_s = e.t_s;
            self.last.fresh = false;
        }
        self.last
    }

    /// Refresh the speed-dependent reference (η_opt) of the result in force at speed `v`.
    pub fn reference_at(&self, v: f64) -> RunwayEstimate {
        self.report(self.last.step, self.last.t_s, v, self.last.fresh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(window_s: f64) -> Identifier {
        let cfg = IdentifierConfig { window_s, ..IdentifierConfig::default() };
        Identifier::new(AircraftParams::default(), cfg, Surface::paper_set(), [2; 4], 0.5, 0.005)
    }

    /// The windows' verdicts alone (no per-sample change detection).
    fn windows_only(window_s: f64) -> Identifier {
        let cfg = IdentifierConfig { window_s, detect_changes: false, ..IdentifierConfig::default() };
        Identifier::new(AircraftParams::default(), cfg, Surface::paper_set(), [2; 4], 0.5, 0.005)
    }

    /// A synthetic window on surface `s` at slip `lam`: the curve's μ and slope, with an optional
    /// bias on μ.
    fn window(idf: &mut Identifier, s: &Surface, lam: f64, mu_bias: f64, fresh: bool) -> RunwayEstimate {
        let mut out = *idf.last();
        for k in 0..idf.window_steps {
            let l = lam + 0.002 * (k as f64 * 0.7).sin();
            let e = Estimate {
                step: u64::from(k),
                v_mps: 50.0,
                slip: [l; 4],
                mu: [s.curve.mu(l) + mu_bias; 4],
                slope: [s.curve.dmu(l); 4],
                slope_fresh: [fresh; 4],
                ..Estimate::default()
            };
            out = idf.update(&e);
        }
        out
    }

    /// The mean of `s`'s friction along a slip path from `from` to `to` (50 points).
    fn path_mean(s: &Surface, from: f64, to: f64) -> f64 {
        (0..50).map(|j| s.curve.mu(from + (to - from) * f64::from(j) / 49.0)).sum::<f64>() / 50.0
    }

    /// One sample at the end of a period over which the slip went from `from` to `to` on
    /// `s`: the friction estimate is the period's mean along that path (as eq. 12 gives it).
    fn period(idf: &mut Identifier, s: &Surface, from: f64, to: f64) -> RunwayEstimate {
        let mu = path_mean(s, from, to);
        let e = Estimate { v_mps: 5.0, slip: [to; 4], mu: [mu; 4], ..Estimate::default() };
        idf.update(&e)
    }

    /// The same drop with a second ice-like curve declared beside ice (peak 0.2 at slip 0.125:
    /// the two cannot be told apart within the separation): the drop is taken at once, to the
    /// worse of the two, not refused for want of a unique nearest surface (a Monte Carlo stop,
    /// seed 1 stop 847 shrunk: 2 160 lock events beyond the reference's before, none after).
    #[test]
    fn a_drop_to_two_surfaces_that_cannot_be_told_apart_takes_the_worse() {
        let mut surfaces = Surface::paper_set();
        surfaces.push(Surface::new("ice-like", Pacejka::new(0.2, 2.0, 8.0).unwrap()));
        surfaces.push(Surface::new("dry-ish", Pacejka::new(0.5, 1.2, 22.0).unwrap()));
        let cfg = IdentifierConfig::default();
        let mut idf = Identifier::new(AircraftParams::default(), cfg, surfaces.clone(), [2; 4], 0.5, 0.005);
        window(&mut idf, &surfaces[4], 0.17, 0.0, true);
        assert_eq!(idf.last().surface, 4, "dry-ish identified first");
        let r = period(&mut idf, &surfaces[2], 0.17, 0.35);
        let worse = if surfaces[2].peak_mu <= surfaces[3].peak_mu { 2 } else { 3 };
        assert_eq!((r.surface, r.fresh), (worse, true), "{r:?}");
    }

    /// Dry in force, the wheels on ice from one period on: the identifier reports ice at the
    /// end of that period, without a window and without passing through wet.
    #[test]
    fn a_sudden_drop_to_ice_is_reported_at_the_sample_it_shows() {
        let surfaces = Surface::paper_set();
        let mut idf = id(0.025);
        window(&mut idf, &surfaces[0], 0.117, 0.0, true);
        assert_eq!(idf.last().surface, 0);
        let r = period(&mut idf, &surfaces[2], 0.117, 0.3);
        assert_eq!((r.surface, r.fresh), (2, true), "{r:?}");
        // without the detection the window's verdict comes later
        let mut idf = Identifier::new(
            AircraftParams::default(),
            IdentifierConfig { detect_changes: false, ..IdentifierConfig::default() },
            surfaces.clone(),
            [2; 4],
            0.5,
            0.005,
        );
        window(&mut idf, &surfaces[0], 0.117, 0.0, true);
        assert_eq!(period(&mut idf, &surfaces[2], 0.117, 0.3).surface, 0);
    }

    /// The start of a stop on dry with ice in force, judged by the friction along the slip path
    /// alone (the samples carry no torque, so the start test cannot judge): the first sample
    /// that shows dry's grip is not enough (a false rise could lock a wheel), the second in a
    /// row is.
    #[test]
    fn a_rise_needs_two_samples_that_agree() {
        let surfaces = Surface::paper_set();
        let mut idf = id(0.025);
        assert_eq!(idf.last().surface, 2);
        // at the smallest slips the curves crowd: no evidence yet
        assert_eq!(period(&mut idf, &surfaces[0], 0.0, 0.009).surface, 2);
        assert_eq!(period(&mut idf, &surfaces[0], 0.009, 0.013).surface, 2);
        let r = period(&mut idf, &surfaces[0], 0.013, 0.016);
        assert_eq!((r.surface, r.fresh), (0, true), "{r:?}");
        // one sample of more grip, then one that agrees with the surface in force: no rise
        let mut idf = id(0.025);
        period(&mut idf, &surfaces[0], 0.0, 0.013);
        period(&mut idf, &surfaces[2], 0.013, 0.014);
        assert_eq!(period(&mut idf, &surfaces[0], 0.014, 0.016).surface, 2);
    }

    /// Wet in force: a wheel that slips deep and spins up again after the brake's release
    /// (the slip falls from 0.71 to 0.18 in one period) is no drop, although its mean friction
    /// paired with the end slip would look like ice.
    #[test]
    fn a_wheel_spinning_up_after_a_release_is_no_drop() {
        let surfaces = Surface::paper_set();
        let wet = &surfaces[1];
        let mut idf = id(0.025);
        window(&mut idf, wet, 0.12, 0.0, true);
        assert_eq!(idf.last().surface, 1);
        for (from, to) in [(0.12, 0.71), (0.71, 0.18), (0.18, 0.12)] {
            let r = period(&mut idf, wet, from, to);
            assert_eq!(r.surface, 1, "{from} -> {to}: {r:?}");
        }
        assert_eq!(
            idf.classify_slip_mu(0.18, path_mean(wet, 0.71, 0.18)),
            Some(2),
            "the end-slip pairing would say ice"
        );
    }

    /// One braked period, simulated apart from the identifier (explicit Euler in 2 000 steps):
    /// from slip `from` (0: free rolling) at `v0`, torque `torque`, the wheel on `s`. Returns the
    /// two samples the identifier sees: the one at the start of the period (no torque applied
    /// when free rolling) and the one at its end.
    fn one_period(p: &AircraftParams, s: &Surface, v0: f64, torque: f64, from: f64) -> [Estimate; 2] {
        let dt = 0.005;
        let load = antiskid_model::dynamics::loads(p, v0, 0.2).wheel;
        let a = antiskid_model::dynamics::deceleration_at(p, v0, 0.2);
        let (r, j) = (p.wheel_radius_m, p.wheel_inertia_kgm2);
        let n = 2000;
        let h = dt / f64::from(n);
        let mut omega = v0 * (1.0 - from) / r;
        let omega0 = omega;
        for k in 0..n {
            let v = v0 - a * h * f64::from(k);
            omega += h * (r * s.curve.mu(1.0 - omega * r / v) * load - torque) / j;
        }
        let v1 = v0 - a * dt;
        let mu = (torque + j * (omega - omega0) / dt) / (r * load);
        let free = Estimate {
            v_mps: v0,
            slip: [from; 4],
            load_wheel_n: load,
            torque_nm: [if from > 0.0 { torque } else { 0.0 }; 4],
            actuator_nm: [if from > 0.0 { torque } else { 0.0 }; 4],
            ..Estimate::default()
        };
        let braked = Estimate {
            step: 1,
            t_s: dt,
            v_mps: v1,
            slip: [1.0 - omega * r / v1; 4],
            eta: [-(omega - omega0) / dt * r / p.gravity_mps2; 4],
            mu: [mu; 4],
            torque_nm: [torque; 4],
            actuator_nm: [torque; 4],
            load_wheel_n: load,
            ..Estimate::default()
        };
        [free, braked]
    }

    /// The start test: from the initial assumption (ice), the first braked period under an
    /// ice-level torque says dry on dry and wet on wet at once, and keeps ice on ice, at 3 to
    /// 20 m/s (faster it may keep the assumption); at every speed up to 60 m/s, with a slip error of ±0.004 (the wheel-speed noise at 5 m/s) it
    /// never says more grip than the truth; with no torque it says nothing.
    #[test]
    fn the_first_braked_period_gives_the_first_verdict() {
        let p = AircraftParams::default();
        let surfaces = Surface::paper_set();
        let torque = p.wheel_radius_m * 0.2 * antiskid_model::dynamics::loads(&p, 10.0, 0.2).wheel;
        for v0 in [3.0, 5.0, 10.0, 20.0, 40.0, 60.0] {
            for (truth, s) in surfaces.iter().enumerate() {
                let [free, braked] = one_period(&p, s, v0, torque, 0.0);
                let mut idf = id(0.025);
                assert_eq!(idf.update(&free).surface, 2);
                let r = idf.update(&braked);
                if v0 <= 20.0 {
                    assert_eq!(r.surface, truth, "{} at {v0} m/s: slip {}", s.name, braked.slip[0]);
                } else {
                    // faster, a period builds less slip and the surfaces' predictions may stand
                    // closer than the tolerance: the assumption may be kept, never exceeded
                    assert!(surfaces[r.surface].peak_mu <= s.peak_mu, "{} at {v0} m/s", s.name);
                }
                for err in [-0.004, 0.004] {
                    let mut idf = id(0.025);
                    idf.update(&free);
                    let noisy = Estimate { slip: braked.slip.map(|l| l + err), ..braked };
                    let r = idf.update(&noisy);
                    assert!(
                        surfaces[r.surface].peak_mu <= s.peak_mu,
                        "{} at {v0} m/s, slip error {err}: {}",
                        s.name,
                        surfaces[r.surface].name
                    );
                }
            }
            let [free, braked] = one_period(&p, &surfaces[0], v0, 0.0, 0.0);
            let mut idf = id(0.025);
            idf.update(&free);
            assert_eq!(idf.update(&braked).surface, 2, "no torque, no evidence at {v0} m/s");
        }
    }

    /// Later in the stop, ice in force and the wheels at the ice peak under the ice torque: a
    /// period on dry rises at once (to wet or dry: the tolerance may leave wet possible for one
    /// period), a period on ice
    /// keeps ice, also with a slip error of ±0.01; from beyond the peak, or below 6 m/s
    /// (`RISE_MIN_SPEED_MPS`), the test does not judge.
    #[test]
    fn a_rise_later_in_the_stop_takes_one_period() {
        let p = AircraftParams::default();
        let surfaces = Surface::paper_set();
        let ice = &surfaces[2];
        for v0 in [7.0, 10.0, 20.0] {
            let torque = p.wheel_radius_m * ice.peak_mu * antiskid_model::dynamics::loads(&p, v0, 0.2).wheel;
            let on = |s: &Surface, from: f64, err: f64| {
                let mut idf = id(0.025);
                window(&mut idf, ice, ice.optimal_slip, 0.0, true);
                assert_eq!(idf.last().surface, 2);
                let [before, after] = one_period(&p, s, v0, torque, from);
                // held: the steady state the period starts from (and past the kinematic hold
                // that the window's synthetic speed jump to `v0` sets off)
                for _ in 0..=INCONSISTENT_HOLD {
                    idf.update(&before);
                }
                idf.update(&Estimate { slip: after.slip.map(|l| l + err), ..after }).surface
            };
            for err in [-0.01, 0.0, 0.01] {
                let dry = on(&surfaces[0], ice.optimal_slip, err);
                assert!(dry != 2, "dry at {v0} m/s, error {err}: ice kept");
                assert_eq!(on(ice, ice.optimal_slip, err), 2, "ice at {v0} m/s, error {err}");
            }
            // beyond the peak the period is not judged (the path rule may still see it later)
            assert_eq!(on(&surfaces[0], 0.4, 0.0), 2, "from slip 0.4 at {v0} m/s");
        }
        let torque = p.wheel_radius_m * ice.peak_mu * antiskid_model::dynamics::loads(&p, 5.0, 0.2).wheel;
        let mut idf = id(0.025);
        window(&mut idf, ice, ice.optimal_slip, 0.0, true);
        let [before, after] = one_period(&p, &surfaces[0], 5.0, torque, ice.optimal_slip);
        for _ in 0..=INCONSISTENT_HOLD {
            idf.update(&before);
        }
        assert_eq!(idf.update(&after).surface, 2, "below 6 m/s");
    }

    /// A slip estimate that jumps beyond what the wheel speeds show (a spike of the estimate, here
    /// 0.05 below the truth on a period that stays on ice) judges no rise, then or for the hold
    /// that follows; the same period with the spike gone keeps ice too.
    #[test]
    fn a_slip_spike_is_not_taken_for_a_rise() {
        let p = AircraftParams::default();
        let surfaces = Surface::paper_set();
        let ice = &surfaces[2];
        let v0 = 10.0;
        let torque = p.wheel_radius_m * ice.peak_mu * antiskid_model::dynamics::loads(&p, v0, 0.2).wheel;
        let mut idf = id(0.025);
        window(&mut idf, ice, ice.optimal_slip, 0.0, true);
        let [before, after] = one_period(&p, ice, v0, torque, ice.optimal_slip);
        for _ in 0..=INCONSISTENT_HOLD {
            idf.update(&before);
        }
        let spiked = Estimate { slip: after.slip.map(|l| l - 0.05), ..after };
        assert_eq!(idf.update(&spiked).surface, 2, "the spike's first sample");
        // the spike's next samples agree with each other: the hold keeps them from judging
        for k in 0..3 {
            assert_eq!(idf.update(&Estimate { step: 2 + k, ..spiked }).surface, 2, "spike sample {k}");
        }
    }

    /// Only a fall of the slip estimate beyond what the wheel speeds show holds rises back: a
    /// jump upwards (the end of a low spike) cannot look like grip and starts no hold.
    #[test]
    fn only_a_slip_that_falls_beyond_the_wheel_speeds_holds_rises_back() {
        let p = AircraftParams::default();
        let surfaces = Surface::paper_set();
        let ice = &surfaces[2];
        let v0 = 10.0;
        let torque = p.wheel_radius_m * ice.peak_mu * antiskid_model::dynamics::loads(&p, v0, 0.2).wheel;
        let [before, after] = one_period(&p, ice, v0, torque, ice.optimal_slip);
        for (jump, hold) in [(-0.05, true), (0.05, false), (0.0, false)] {
            let mut idf = id(0.025);
            window(&mut idf, ice, ice.optimal_slip, 0.0, true);
            for _ in 0..=INCONSISTENT_HOLD {
                idf.update(&before);
            }
            assert_eq!(idf.groups[0].inconsistent_hold, 0);
            idf.update(&Estimate { slip: after.slip.map(|l| l + jump), ..after });
            assert_eq!(idf.groups[0].inconsistent_hold > 0, hold, "a jump of {jump}");
        }
    }

    /// With a valve lag the torque over a period is the first-order response the two actuator
    /// readings imply: the command recovered from them, and no lag means the end reading.
    #[test]
    fn the_period_torque_follows_the_valve_lag() {
        let idf = id(0.025).with_actuator_lag(0.02);
        let decay = (-0.005_f64 / 0.02).exp();
        let (t0, u) = (1000.0, 6000.0);
        let end = u + (t0 - u) * decay;
        let (start, command, d) = idf.period_torque(t0, end);
        assert_eq!(start, t0);
        assert!((command - u).abs() < 1e-9 && (d - decay).abs() < 1e-15, "{command} {d}");
        assert_eq!(id(0.025).period_torque(t0, end), (end, end, 0.0));
    }

    #[test]
    fn identifies_each_surface_on_synthetic_windows() {
        let surfaces = Surface::paper_set();
        for (j, s) in surfaces.iter().enumerate() {
            for lam in [0.03, 0.06, 0.1, 0.12, 0.2, 0.5] {
                let mut idf = windows_only(0.05);
                let r = window(&mut idf, s, lam, 0.0, true);
                assert!(r.fresh, "{} at {lam}", s.name);
                assert_eq!(r.surface, j, "{} at slip {lam}: {r:?}", s.name);
                assert_eq!(r.optimal_slip, s.optimal_slip);
                assert_eq!(r.theta, [s.curve.theta1, s.curve.theta2, s.curve.theta3]);
            }
        }
    }

    #[test]
    fn holds_the_last_result_while_evidence_is_weak() {
        let surfaces = Surface::paper_set();
        let mut idf = id(0.05);
        // free rolling: zero slip and friction, no slope: no verdict, the initial surface holds
        let r = window(&mut idf, &surfaces[0], 0.0, 0.0, false);
        assert_eq!((r.fresh, r.surface), (false, 2));
        // braking on dry: two samples show it (a rise), before the window ends
        let r = window(&mut idf, &surfaces[0], 0.1, 0.0, true);
        assert_eq!(r.surface, 0);
        // the brake released to free rolling over one period: no drop either
        assert_eq!(period(&mut idf, &surfaces[0], 0.1, 0.0).surface, 0);
        let r = window(&mut idf, &surfaces[0], 0.0, 0.0, false);
        assert_eq!((r.fresh, r.surface), (false, 0));
    }

    #[test]
    fn takes_the_worse_of_the_two_planes() {
        let surfaces = Surface::paper_set();
        let (dry, wet) = (&surfaces[0], &surfaces[1]);
        // at slip 0.005 the dry curve stands just clear of wet (the slip–friction plane says
        // dry), and within the slope plane's tolerance of it; a slope that is the wet curve's
        // where wet gives the same friction makes the slope plane say wet
        let lam = 0.005;
        let mu = dry.curve.mu(lam);
        let (mut lo, mut hi) = (0.0, wet.optimal_slip);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if wet.curve.mu(mid) < mu { lo = mid } else { hi = mid }
        }
        let slope = wet.curve.dmu(lo);
        let idf = id(0.05);
        assert_eq!(idf.classify_slip_mu(lam, mu), Some(0));
        assert_eq!(idf.classify_mu_slope(lam, mu, slope), Some(1));
        let mut idf = windows_only(0.05);
        for k in 0..idf.window_steps {
            let e = Estimate {
                step: u64::from(k),
                slip: [lam; 4],
                mu: [mu; 4],
                slope: [slope; 4],
                slope_fresh: [true; 4],
                ..Estimate::default()
            };
            idf.update(&e);
        }
        let r = idf.last();
        assert_eq!((r.by_slip_mu, r.by_mu_slope, r.surface), (Some(0), Some(1), 1), "{r:?}");
        assert!(wet.peak_mu < dry.peak_mu);
    }

    /// The slope plane weighs no surface the friction at the measured slip rules out: μ = 0.42
    /// with a slope of 0 is the wet curve's peak, but at slip 0.027 wet gives 0.17 and dry
    /// 0.42; and the peak of a declared curve that matches wet's (0.3999, at slip 0.4) is not
    /// taken for a wheel at wet's optimum.
    #[test]
    fn the_slope_plane_weighs_only_surfaces_the_slip_allows() {
        let idf = id(0.05);
        assert_eq!(idf.classify_mu_slope(0.027, 0.42, 0.0), Some(0));
        let mut surfaces = Surface::paper_set();
        surfaces.push(Surface::new("late", Pacejka::new(0.3999, 1.9361, 3.266).unwrap()));
        let late = surfaces.len() - 1;
        assert!(surfaces[late].optimal_slip > 0.3 && surfaces[late].peak_mu < surfaces[1].peak_mu);
        let cfg = IdentifierConfig::default();
        let idf = Identifier::new(AircraftParams::default(), cfg, surfaces.clone(), [2; WHEELS], 0.75, 0.005);
        let lam = 0.115;
        let mu = surfaces[1].curve.mu(lam);
        assert_eq!(idf.classify_mu_slope(lam, mu, surfaces[1].curve.dmu(lam)), Some(1));
        assert_eq!(idf.classify_mu_slope(lam, mu, 0.0), Some(1));
    }

    #[test]
    fn window_length_sets_the_verdict_period() {
        let mut idf = id(0.1);
        assert_eq!(idf.window_steps, 20);
        let s = &Surface::paper_set()[1];
        let mut fresh = 0;
        for k in 0..100u64 {
            let e = Estimate { step: k, slip: [0.1; 4], mu: [s.curve.mu(0.1); 4], ..Estimate::default() };
            fresh += u32::from(idf.update(&e).fresh);
        }
        assert_eq!(fresh, 5);
        assert_eq!(idf.last().surface, 1);
    }

    /// Per-wheel pooling: ice under the right gear only (dry under the left) is reported under
    /// those wheels, the left keeps dry, and the runway as a whole is ice (the worst); pooled
    /// over the runway, all four wheels get one verdict.
    #[test]
    fn per_wheel_pooling_reports_the_surface_under_each_wheel() {
        let surfaces = Surface::paper_set();
        let (dry, ice) = (&surfaces[0], &surfaces[2]);
        let sample = |k: u64, lam: f64| {
            let curve = |i: usize| if i < 2 { dry.curve } else { ice.curve };
            Estimate {
                step: k,
                v_mps: 50.0,
                slip: [lam; 4],
                mu: std::array::from_fn(|i| curve(i).mu(lam)),
                slope: std::array::from_fn(|i| curve(i).dmu(lam)),
                slope_fresh: [true; 4],
                ..Estimate::default()
            }
        };
        let mut idf = id(0.025);
        for k in 0..20 {
            idf.update(&sample(k, 0.1 + 0.002 * (k as f64).sin()));
        }
        let r = idf.last();
        assert_eq!(r.wheels.map(|w| w.surface), [0, 0, 2, 2], "{r:?}");
        assert_eq!((r.surface, r.optimal_slip), (2, ice.optimal_slip));
        assert!(r.split());
        // each wheel's reference is its own surface's optimum
        assert_eq!(r.wheels[0].optimal_slip, dry.optimal_slip);
        let cfg = IdentifierConfig { pooling: Pooling::Runway, ..IdentifierConfig::default() };
        let mut pooled = Identifier::new(AircraftParams::default(), cfg, surfaces.clone(), [2; 4], 0.5, 0.005);
        for k in 0..20 {
            pooled.update(&sample(k, 0.1 + 0.002 * (k as f64).sin()));
        }
        let p = pooled.last();
        assert!(!p.split(), "{p:?}");
        assert_eq!(p.wheels[0].surface, p.surface);
    }
}
