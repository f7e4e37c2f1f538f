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

use antiskid_model::signals::SensorSample;
use antiskid_model::{PlantState, WHEELS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Measurement-noise settings (config section `[sensors.noise]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    pub enabled: bool,
    pub seed: u64,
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
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            seed: 20_220_101,
            wheel_speed_sigma_radps: 0.05,
            wheel_speed_bandwidth_hz: 50.0,
            ground_speed_sigma_rel: 0.01,
            ground_speed_bandwidth_hz: 10.0,
            spike_rate_hz: 1.0,
            spike_amplitude_rel: 0.08,
            spike_duration_s: 0.02,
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
        let noise = if self.cfg.enabled { self.draw() } else { NoiseSample::default() };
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
        let aw = (-2.0 * core::f64::consts::PI * c.wheel_speed_bandwidth_hz * self.dt).exp();
        let ag = (-2.0 * core::f64::consts::PI * c.ground_speed_bandwidth_hz * self.dt).exp();
        for i in 0..WHEELS {
            let w: f64 = self.rng.sample(StandardNormal);
            self.wheel_noise[i] = aw * self.wheel_noise[i] + c.wheel_speed_sigma_radps * (1.0 - aw * aw).sqrt() * w;
        }
        let w: f64 = self.rng.sample(StandardNormal);
        self.ground_noise = ag * self.ground_noise + c.ground_speed_sigma_rel * (1.0 - ag * ag).sqrt() * w;
        let u_spike: f64 = self.rng.random();
        let u_sign: f64 = self.rng.random();
        let spike = if self.spike_left > 0 {
            self.spike_left -= 1;
            self.spike_value
        } else if u_spike < c.spike_rate_hz * self.dt {
            self.spike_left = ((c.spike_duration_s / self.dt).round() as u32).max(1) - 1;
            self.spike_value = if u_sign < 0.5 { -c.spike_amplitude_rel } else { c.spike_amplitude_rel };
            self.spike_value
        } else {
            0.0
        };
        NoiseSample { wheel_speed_radps: self.wheel_noise, ground_speed_rel: self.ground_noise + spike }
    }
}
