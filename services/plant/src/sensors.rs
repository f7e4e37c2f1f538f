//! Sensors as a brake control unit sees them, with a seeded measurement-noise model.
//!
//! The BCU measures the four wheel speeds, an aircraft ground-speed reference and the applied
//! torques. Following section IV.B.2 of the paper, the noise model has two parts:
//!
//! - **Wheel-speed noise**: zero-mean band-limited white noise on each wheel speed, independent
//!   per wheel. It reaches the controller through the wheel deceleration (a derivative of the
//!   wheel speed) and, slightly, through the slip.
//! - **Ground-speed error**: a relative error on the ground-speed reference,
//!   `v_m = v (1 + n_v + spike)`, zero-mean band-limited white noise plus occasional spikes (a
//!   poor aircraft-speed estimate). Since `λ = 1 − ω r / v`, a relative speed error `n` is a slip
//!   error of `(1 − λ) n`: the relative form makes it a slip-estimation error of constant size
//!   over the stop, which is how the paper superimposes it ("on the slip rate signal"). An
//!   absolute error of, say, 0.3 m/s would be a slip error of 0.07 at 4 m/s, which no slip-based
//!   law could control.
//!
//! "Band-limited white noise" is realised as white Gaussian noise at the control rate through a
//! first-order low-pass of cut-off `f_c`, scaled so that its stationary standard deviation is the
//! configured `σ`:
//!
//! ```text
//! n_{k+1} = a n_k + σ √(1 − a²) w_k,     a = exp(−2π f_c Δt),   w_k ~ N(0, 1)
//! ```
//!
//! Spikes arrive as a Bernoulli process with probability `spike_rate_hz · Δt` per sample (when
//! none is active), each of relative amplitude `± spike_amplitude_rel` (random sign) held for
//! `spike_duration_s`.
//!
//! The generator is ChaCha8 seeded from `seed`, and the draws per sample are in a fixed order
//! (4 wheel normals, 1 ground normal, 1 spike uniform, 1 sign uniform), so a run is reproducible
//! bit for bit. With `enabled = false` nothing is drawn and the measurements are exact.
//!
//! # The paper's model: noise on the estimates (`model = "estimate"`)
//!
//! Section IV.B.2 states the noise differently: "zero mean band-limited white noises are
//! superimposed in the slip rate signal and deceleration rate signal as estimation error and
//! measurement noise", the slip's "larger variance than deceleration rate while characterized by
//! huge spikes". With `model = "estimate"` the sensors are exact and [`EstimateNoise`] adds
//!
//! ```text
//! λ̂_i ← λ̂_i + n_λ + spike + b        one slip error for all wheels (one aircraft-speed estimate)
//! η̂_i ← η̂_i + n_η,i                  each wheel's deceleration signal (its own speed sensor)
//! ```
//!
//! inside the estimator (so the friction, its slope and ε follow from the corrupted signals, as
//! they would in a BCU), with `n_λ`, `n_η,i` the band-limited noise above (`slip_sigma`,
//! `slip_bandwidth_hz`; `decel_sigma`, `decel_bandwidth_hz`, η in units of g), spikes as above
//! (`slip_spike_*`) and a constant bias `b` (`slip_bias`, 0 by default: a test of the output
//! feedback). The paper prints no amplitudes (Fig. 14 is a plot; its text gives only the
//! ordering), so the defaults keep the project's sensor-model sizes where they map: `slip_sigma`
//! 0.01 is the slip error of the sensor model's 1 % ground-speed error, spikes of 0.05 (40 % of
//! the dry optimum, "huge") at 1 Hz for 20 ms, and `decel_sigma` 0.005 g, half the slip's as the
//! text orders them. Draws per sample: 1 slip normal, 4 deceleration normals, 1 spike uniform, 1
//! sign uniform, from a ChaCha8 stream of its own; [`EstimateNoise::at`] gives the noise of a
//! step, fast-forwarding from step 0 when asked for a later one (a restarted estimator draws what
//! the dead one would have; the trace's copy in the plant draws the same).
//!
//! `level` scales every σ and spike amplitude of either model (not the bias): the noise study's
//! 0.5, 1, 2 and 4.

pub use antiskid_model::signals::EstimateError;
use antiskid_model::signals::SensorSample;
use antiskid_model::{PlantState, WHEELS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Where the noise is added.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseModel {
    /// On the sensors (wheel speeds, ground speed): the estimator sees it through its equations.
    #[default]
    Sensor,
    /// On the estimates (slip, wheel deceleration), the sensors exact: the paper's section IV.B.2.
    Estimate,
}

/// Measurement-noise settings (config section `[sensors.noise]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub enabled: bool,
    pub model: NoiseModel,
    pub seed: u64,
    /// Scales every σ and spike amplitude (both models).
    pub level: f64,
    /// Stationary standard deviation of the wheel-speed noise (rad/s).
    pub wheel_speed_sigma_radps: f64,
    /// Cut-off of the wheel-speed noise (Hz).
    pub wheel_speed_bandwidth_hz: f64,
    /// Stationary standard deviation of the relative ground-speed error (the slip-estimation
    /// error, dimensionless).
    pub ground_speed_sigma_rel: f64,
    /// Cut-off of the ground-speed error (Hz).
    pub ground_speed_bandwidth_hz: f64,
    /// Mean rate of ground-speed spikes (1/s).
    pub spike_rate_hz: f64,
    /// Relative size of a spike (dimensionless).
    pub spike_amplitude_rel: f64,
    /// How long a spike lasts (s).
    pub spike_duration_s: f64,
    /// `model = "estimate"`: stationary σ of the slip-estimate error.
    pub slip_sigma: f64,
    /// Its cut-off (Hz).
    pub slip_bandwidth_hz: f64,
    /// Rate of slip-estimate spikes (1/s).
    pub slip_spike_rate_hz: f64,
    /// Size of a slip spike (random sign).
    pub slip_spike_amplitude: f64,
    /// How long a slip spike lasts (s).
    pub slip_spike_duration_s: f64,
    /// A constant slip-estimate error (not scaled by `level`).
    pub slip_bias: f64,
    /// Stationary σ of the wheel-deceleration error (η, units of g).
    pub decel_sigma: f64,
    /// Its cut-off (Hz).
    pub decel_bandwidth_hz: f64,
}

impl NoiseConfig {
    /// Whether noise is added to the sensors.
    pub fn on_sensors(&self) -> bool {
        self.enabled && self.model == NoiseModel::Sensor
    }

    /// Whether noise is added to the estimates.
    pub fn on_estimates(&self) -> bool {
        self.enabled && self.model == NoiseModel::Estimate
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            model: NoiseModel::Sensor,
            seed: 20_220_101,
            level: 1.0,
            wheel_speed_sigma_radps: 0.05,
            wheel_speed_bandwidth_hz: 50.0,
            ground_speed_sigma_rel: 0.01,
            ground_speed_bandwidth_hz: 10.0,
            spike_rate_hz: 1.0,
            spike_amplitude_rel: 0.08,
            spike_duration_s: 0.02,
            slip_sigma: 0.01,
            slip_bandwidth_hz: 10.0,
            slip_spike_rate_hz: 1.0,
            slip_spike_amplitude: 0.05,
            slip_spike_duration_s: 0.02,
            slip_bias: 0.0,
            decel_sigma: 0.005,
            decel_bandwidth_hz: 50.0,
        }
    }
}

/// The sensor model: turns the true state into a [`SensorSample`].
#[derive(Clone, Debug)]
pub struct Sensors {
    cfg: NoiseConfig,
    dt: f64,
    rng: ChaCha8Rng,
    wheel_noise: [f64; WHEELS],
    ground_noise: f64,
    spike_left: u32,
    spike_value: f64,
    /// The paper's model's noise, drawn here only for the trace (the estimator adds its own copy).
    estimate: Option<EstimateNoise>,
}

/// Everything the noise generator carries from one sample to the next: with it a restarted
/// plant draws the same noise as the one that died would have.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NoiseState {
    /// Position of the ChaCha8 stream (32-bit words drawn since the seed).
    pub word_pos: u128,
    pub wheel_noise: [f64; WHEELS],
    pub ground_noise: f64,
    pub spike_left: u32,
    pub spike_value: f64,
}

/// The noise added to one sample (for plots of the noise signals).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NoiseSample {
    pub wheel_speed_radps: [f64; WHEELS],
    /// Relative ground-speed error: `v_m = v (1 + ground_speed_rel)`.
    pub ground_speed_rel: f64,
    /// The paper's model: what the estimator adds to the slip and η of each wheel.
    pub estimate: EstimateError,
}

impl Sensors {
    pub fn new(cfg: NoiseConfig, dt: f64) -> Self {
        Self {
            cfg,
            dt,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            wheel_noise: [0.0; WHEELS],
            ground_noise: 0.0,
            spike_left: 0,
            spike_value: 0.0,
            estimate: cfg.on_estimates().then(|| EstimateNoise::new(cfg, dt)),
        }
    }

    /// The generator's state (for a snapshot).
    pub fn state(&self) -> NoiseState {
        NoiseState {
            word_pos: self.rng.get_word_pos(),
            wheel_noise: self.wheel_noise,
            ground_noise: self.ground_noise,
            spike_left: self.spike_left,
            spike_value: self.spike_value,
        }
    }

    /// Continue from a state taken with [`Sensors::state`] (same seed and configuration).
    pub fn restore(&mut self, s: &NoiseState) {
        self.rng.set_word_pos(s.word_pos);
        self.wheel_noise = s.wheel_noise;
        self.ground_noise = s.ground_noise;
        self.spike_left = s.spike_left;
        self.spike_value = s.spike_value;
    }

    /// Measure `state`; returns the sample and the noise that was added.
    pub fn measure(&mut self, state: &PlantState) -> (SensorSample, NoiseSample) {
        let mut noise = if self.cfg.on_sensors() { self.draw() } else { NoiseSample::default() };
        if let Some(e) = &mut self.estimate {
            noise.estimate = e.at(state.step);
        }
        let mut wheel = [0.0; WHEELS];
        for i in 0..WHEELS {
            wheel[i] = (state.omega[i] + noise.wheel_speed_radps[i]).max(0.0);
        }
        let sample = SensorSample {
            step: state.step,
            t_s: state.t,
            wheel_speed_radps: wheel,
            ground_speed_mps: (state.v * (1.0 + noise.ground_speed_rel)).max(0.0),
            torque_applied_nm: state.torque,
        };
        (sample, noise)
    }

    fn draw(&mut self) -> NoiseSample {
        let c = self.cfg;
        let (sw, sg, sa) =
            (c.level * c.wheel_speed_sigma_radps, c.level * c.ground_speed_sigma_rel, c.level * c.spike_amplitude_rel);
        let aw = (-2.0 * core::f64::consts::PI * c.wheel_speed_bandwidth_hz * self.dt).exp();
        let ag = (-2.0 * core::f64::consts::PI * c.ground_speed_bandwidth_hz * self.dt).exp();
        for i in 0..WHEELS {
            let w: f64 = self.rng.sample(StandardNormal);
            self.wheel_noise[i] = band_limited(self.wheel_noise[i], aw, sw, w);
        }
        let w: f64 = self.rng.sample(StandardNormal);
        self.ground_noise = band_limited(self.ground_noise, ag, sg, w);
        let u_spike: f64 = self.rng.random();
        let u_sign: f64 = self.rng.random();
        let spikes = Spikes { rate_hz: c.spike_rate_hz, amplitude: sa, duration_s: c.spike_duration_s };
        let spike = spikes.next(&mut self.spike_left, &mut self.spike_value, u_spike, u_sign, self.dt);
        NoiseSample {
            wheel_speed_radps: self.wheel_noise,
            ground_speed_rel: self.ground_noise + spike,
            ..NoiseSample::default()
        }
    }
}

/// One step of first-order band-limited white noise: `n ← a n + σ √(1 − a²) w` for a standard
/// normal `w`, with the pole `a = exp(−2π f_c Δt)` (stationary standard deviation σ).
fn band_limited(n: f64, a: f64, sigma: f64, w: f64) -> f64 {
    a * n + sigma * (1.0 - a * a).sqrt() * w
}

/// The spikes of a noise model: their rate (1/s), size and duration (s).
#[derive(Clone, Copy, Debug)]
struct Spikes {
    rate_hz: f64,
    amplitude: f64,
    duration_s: f64,
}

impl Spikes {
    /// The spike of this sample; `left` samples of the active one remain, of size `value`. When
    /// none is active one starts with probability `rate_hz · Δt` (`u_start` uniform), of size
    /// `± amplitude` (`u_sign` < 0.5: negative), held for `duration_s`.
    fn next(self, left: &mut u32, value: &mut f64, u_start: f64, u_sign: f64, dt: f64) -> f64 {
        if *left > 0 {
            *left -= 1;
            *value
        } else if u_start < self.rate_hz * dt {
            *left = ((self.duration_s / dt).round() as u32).max(1) - 1;
            *value = if u_sign < 0.5 { -self.amplitude } else { self.amplitude };
            *value
        } else {
            0.0
        }
    }
}

/// The generator of the paper's noise model (`model = "estimate"`, module docs).
#[derive(Clone, Debug)]
pub struct EstimateNoise {
    cfg: NoiseConfig,
    dt: f64,
    rng: ChaCha8Rng,
    /// The step the next draw belongs to.
    next_step: u64,
    slip_noise: f64,
    eta_noise: [f64; WHEELS],
    spike_left: u32,
    spike_value: f64,
    last: EstimateError,
}

/// Mixed into the seed so the estimate stream differs from the sensor stream of the same seed.
const ESTIMATE_STREAM: u64 = 0x6573_7469_6d61_7465;

impl EstimateNoise {
    pub fn new(cfg: NoiseConfig, dt: f64) -> Self {
        Self {
            cfg,
            dt,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ ESTIMATE_STREAM),
            next_step: 0,
            slip_noise: 0.0,
            eta_noise: [0.0; WHEELS],
            spike_left: 0,
            spike_value: 0.0,
            last: EstimateError::default(),
        }
    }

    /// The noise of step `step`. Steps are drawn in order from 0: a later step draws the ones
    /// between (a restarted estimator catches up), an earlier one than the last gets the last.
    pub fn at(&mut self, step: u64) -> EstimateError {
        while self.next_step <= step {
            self.last = self.draw();
            self.next_step += 1;
        }
        self.last
    }

    fn draw(&mut self) -> EstimateError {
        let c = self.cfg;
        let two_pi_dt = 2.0 * core::f64::consts::PI * self.dt;
        let (al, ae) = ((-two_pi_dt * c.slip_bandwidth_hz).exp(), (-two_pi_dt * c.decel_bandwidth_hz).exp());
        let w: f64 = self.rng.sample(StandardNormal);
        self.slip_noise = band_limited(self.slip_noise, al, c.level * c.slip_sigma, w);
        for n in &mut self.eta_noise {
            let w: f64 = self.rng.sample(StandardNormal);
            *n = band_limited(*n, ae, c.level * c.decel_sigma, w);
        }
        let u_spike: f64 = self.rng.random();
        let u_sign: f64 = self.rng.random();
        let spikes = Spikes {
            rate_hz: c.slip_spike_rate_hz,
            amplitude: c.level * c.slip_spike_amplitude,
            duration_s: c.slip_spike_duration_s,
        };
        let spike = spikes.next(&mut self.spike_left, &mut self.spike_value, u_spike, u_sign, self.dt);
        EstimateError { slip: [self.slip_noise + spike + c.slip_bias; WHEELS], eta: self.eta_noise }
    }
}
