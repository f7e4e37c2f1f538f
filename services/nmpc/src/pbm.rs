//! MSD-PBM, eq. (19): a PD law on the MSD error plus the pressure-bias-modulation integral with
//! two thresholds, the classic anti-skid structure the paper compares against.
//!
//! # The law
//!
//! With `Δε = ε − ε_r` per wheel (ε from the estimator, ε_r the identified surface's MSD
//! reference), the output `y` is the torque the anti-skid valve *takes away* from the pilot's
//! demand `T_d`, and the brake torque is `T = clamp(T_d − y, 0, T_max)`:
//!
//! ```text
//! y     = K_P Δε + K_D dΔε/dt + y_PBM                                        (19)
//! y_PBM: Δε_T1 ≤ Δε < Δε_T2   ẏ_PBM = K_I (Δε − Δε_T1)       release in proportion
//!        Δε ≥ Δε_T2           ẏ_PBM = K_1                     release fast (deep skid)
//!        Δε < Δε_T1           ÿ_PBM = −K_2                    reapply, ever faster (∫∫K_2)
//! ```
//!
//! The paper writes the first branch as `∫(Δε − Δε_T1) dt`; `K_I` gives it torque units. The
//! reapply rate of the third branch restarts from zero each time the wheel leaves it, so the
//! pressure comes back gently after a skid and faster the longer the wheel stays below the
//! threshold. `y_PBM` is kept in `[0, T_d]` (anti-windup). The pilot demand is full braking
//! (`T_d = T_max`), and the brake starts at `initial_torque_nm` (the bias starts at
//! `T_d − initial_torque_nm`). The derivative is a backward difference of Δε.
//!
//! The gains, thresholds and rates are config values. The paper's are "manually tuned" and not
//! given; the defaults come from a seeded random search (`antiskid tune-pbm`, see
//! `supervisor/src/tune.rs`) that scores each gain set by its stopping distance against the
//! oracle on four runways and rejects any that locks a wheel. The search settles on
//! `α ≈ 0.99`: with the estimator's η (a backward difference, dominated at high speed by the
//! slip rate `v λ̇ / g`) in the feedback, a smaller α turns every slip change into a large
//! error and the law chatters (measured with α = 0.5: 82 % efficiency and 2 624 slip > 0.5
//! excursions on the mixed runway with the previous hand-set gains).
//!
//! # Low speed
//!
//! Near the stop the slip follows the torque within microseconds (the slip time constant
//! `J v / (r² N μ')` is about 20 µs at 1 m/s): one period of a torque above what the tyre can
//! carry locks the wheel. The reapply branch ramps the torque up until the wheel slips past
//! the thresholds, and below about 2.5 m/s that ramp goes from the optimum to a lock within one
//! period: with the default measurement noise the law locked wheels 2–26 times per stop on the
//! paper's four runways (seeds 1–3), every event below 2.5 m/s. Below `low_speed_mps` the torque
//! is therefore capped at `low_speed_cap_ratio` of the wheel's capacity `r μ_max N` on the
//! surface identified under it (`N` the estimated wheel load), as the NMPC's is, and the bias
//! is moved so that the law's own torque is the capped one (back-calculation: no wind-up, the
//! first release acts at once).

use antiskid_model::WHEELS;
use antiskid_model::signals::{Estimate, RunwayEstimate, WheelRunway, msd};
use serde::{Deserialize, Serialize};

/// MSD-PBM settings (config section `[controller.pbm]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PbmConfig {
    /// Proportional gain K_P (N·m per unit ε).
    pub kp: f64,
    /// Derivative gain K_D (N·m·s per unit ε).
    pub kd: f64,
    /// Gain of the proportional-release branch K_I (N·m/s per unit ε).
    pub ki: f64,
    /// Lower threshold Δε_T1.
    pub threshold_low: f64,
    /// Upper threshold Δε_T2.
    pub threshold_high: f64,
    /// Fast release rate K_1 (N·m/s).
    pub k1: f64,
    /// Reapply acceleration K_2 (N·m/s²).
    pub k2: f64,
    /// Torque at the start of braking (N·m).
    pub initial_torque_nm: f64,
    /// Speed below which K_P and K_D fall in proportion to the speed (m/s); 0 = no scheduling.
    /// Near the stop the slip follows the torque within microseconds, so the sampled PD loop
    /// gain `K_P ∂λ/∂T` must shrink there (see the module docs).
    pub pd_speed_mps: f64,
    /// MSD weight α of this controller (the paper gives none; tuned separately from the NMPC's).
    pub alpha: f64,
    /// Below this speed the torque is capped at the tyre's capacity (m/s; module docs).
    pub low_speed_mps: f64,
    /// The cap as a share of the capacity `r μ_max N`.
    pub low_speed_cap_ratio: f64,
}

impl Default for PbmConfig {
    /// The best of 25 seeded random gain sets (`antiskid tune-pbm --trials 25 --seed 1`,
    /// rounded): mean stop ratio to the oracle 1.018 over the mixed, dry, wet and ice runways,
    /// no locked wheel.
    fn default() -> Self {
        Self {
            kp: 130.0,
            kd: 0.0,
            ki: 2.43e5,
            threshold_low: -0.0096,
            threshold_high: 0.0768,
            k1: 3.13e5,
            k2: 5.76e5,
            initial_torque_nm: 0.0,
            pd_speed_mps: 25.4,
            alpha: 0.99,
            low_speed_mps: 5.0,
            low_speed_cap_ratio: 0.995,
        }
    }
}

/// The MSD-PBM controller.
#[derive(Clone, Debug)]
pub struct Pbm {
    cfg: PbmConfig,
    alpha: f64,
    dt: f64,
    demand: f64,
    tmax: f64,
    wheel_radius_m: f64,
    bias: [f64; WHEELS],
    reapply_rate: [f64; WHEELS],
    prev_err: Option<[f64; WHEELS]>,
}

impl Pbm {
    /// The MSD weight is `cfg.alpha`; `wheel_radius_m` is the tyre's rolling radius (for its
    /// capacity at low speed).
    pub fn new(cfg: PbmConfig, max_torque_nm: f64, wheel_radius_m: f64, dt: f64) -> Self {
        let alpha = cfg.alpha;
        let demand = max_torque_nm;
        let start = (demand - cfg.initial_torque_nm).clamp(0.0, demand);
        Self {
            cfg,
            alpha,
            dt,
            demand,
            tmax: max_torque_nm,
            wheel_radius_m,
            bias: [start; WHEELS],
            reapply_rate: [0.0; WHEELS],
            prev_err: None,
        }
    }

    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Bumpless transfer: set the bias so that, with zero error, the law continues from the
    /// torques `torque` now applied (used when a brake unit hands over to this law).
    pub fn take_over_from(&mut self, torque: &[f64; WHEELS]) {
        for i in 0..WHEELS {
            self.bias[i] = (self.demand - torque[i]).clamp(0.0, self.demand);
            self.reapply_rate[i] = 0.0;
        }
        self.prev_err = None;
    }

    /// The MSD reference `α λ_opt + (1 − α) η_opt` of a wheel's runway verdict.
    pub fn reference(&self, rw: &WheelRunway) -> f64 {
        msd(self.alpha, rw.optimal_slip, rw.eta_opt)
    }

    /// The torques of one sample; each wheel tracks the reference of the surface identified
    /// under it.
    pub fn command(&mut self, est: &Estimate, rw: &RunwayEstimate) -> [f64; WHEELS] {
        let reference = rw.wheels.map(|w| self.reference(&w));
        let c = &self.cfg;
        let schedule = if c.pd_speed_mps > 0.0 { (est.v_mps / c.pd_speed_mps).clamp(0.0, 1.0) } else { 1.0 };
        let mut out = [0.0; WHEELS];
        let mut err = [0.0; WHEELS];
        for i in 0..WHEELS {
            let eps = msd(self.alpha, est.slip[i], est.eta[i]);
            let e = if eps.is_finite() { eps - reference[i] } else { 0.0 };
            err[i] = e;
            let de = self.prev_err.map_or(0.0, |p| (e - p[i]) / self.dt);
            if e >= c.threshold_high {
                self.bias[i] += c.k1 * self.dt;
                self.reapply_rate[i] = 0.0;
            } else if e >= c.threshold_low {
                self.bias[i] += c.ki * (e - c.threshold_low) * self.dt;
                self.reapply_rate[i] = 0.0;
            } else {
                self.reapply_rate[i] += c.k2 * self.dt;
                self.bias[i] -= self.reapply_rate[i] * self.dt;
            }
            let pd = schedule * (c.kp * e + c.kd * de);
            if est.v_mps < c.low_speed_mps {
                // the tyre's capacity on the surface under the wheel; the bias follows the cap
                let cap =
                    c.low_speed_cap_ratio * self.wheel_radius_m * rw.wheels[i].curve().peak_mu() * est.load_wheel_n;
                if cap.is_finite() {
                    self.bias[i] = self.bias[i].max(self.demand - pd - cap);
                }
            }
            self.bias[i] = self.bias[i].clamp(0.0, self.demand);
            let t = self.demand - (pd + self.bias[i]);
            out[i] = if t.is_finite() { t.clamp(0.0, self.tmax) } else { 0.0 };
        }
        self.prev_err = Some(err);
        out
    }
}
