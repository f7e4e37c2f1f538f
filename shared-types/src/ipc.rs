//! What travels between the processes: each sample behind a [`Header`], the plant's state
//! snapshot, the heartbeats, and the service names with their run prefix.
//!
//! The header carries the step index, a per-publisher sequence number, the monotonic timestamp
//! of the sensor sample the message derives from, its own publish timestamp and a validity
//! field, so every hop and every stage's latency can be measured from the messages alone.

use iceoryx2::prelude::ZeroCopySend;

use crate::{CommandBody, EstimateBody, RowBody, RunwayBody, SensorBody, StateBody, WHEELS};

/// `Header::valid` of a message that may be used.
pub const VALID: u32 = 1;

/// Common header of every message.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("antiskid.Header.v3")]
pub struct Header {
    /// Control step index `k`.
    pub step: u64,
    /// Sequence number of this publisher, from 1.
    pub seq: u64,
    /// CLOCK_MONOTONIC time at which the plant published the sensor sample of step `k` (ns).
    pub sensor_ts_ns: u64,
    /// CLOCK_MONOTONIC time at which this message was published (ns).
    pub publish_ts_ns: u64,
    /// [`VALID`] or 0.
    pub valid: u32,
    /// The process that published the message (the plant applies torques only from the run's
    /// current controller process).
    pub pid: u32,
    /// CLOCK_MONOTONIC time at which this stage took the input this message derives from (ns;
    /// for the NMPC: when it had both the estimate and the runway result of the step).
    pub received_ns: u64,
    /// Publish time of that input (ns; for the NMPC the later of its two inputs).
    pub input_publish_ns: u64,
}

/// Plant → estimator. `truth` is the simulated plant's state at the sample: only the reference
/// controllers (the oracles) and ideal identification read it, which a real brake unit could not.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.SensorMsg.v3")]
pub struct SensorMsg {
    pub header: Header,
    pub body: SensorBody,
    pub truth: StateBody,
}

/// Estimator → identifier and controller (the sensor message's `truth` passed on).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.EstimateMsg.v4")]
pub struct EstimateMsg {
    pub header: Header,
    pub body: EstimateBody,
    pub truth: StateBody,
}

/// Identifier → controller.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.RunwayMsg.v4")]
pub struct RunwayMsg {
    pub header: Header,
    pub body: RunwayBody,
}

/// Controller → plant: the command with the estimate and runway result it was computed from (so
/// that the plant's trace row of the step is complete).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.TorqueMsg.v4")]
pub struct TorqueMsg {
    pub header: Header,
    pub body: CommandBody,
    /// The headers of the estimate and the runway result it used (for the hop latencies).
    pub inputs: [Header; 2],
}

/// One complete trace row (plant → supervisor), published once the torque of the step is in,
/// with the timestamps `--profile` rebuilds the step's timeline from.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.RowMsg.v6")]
pub struct RowMsg {
    pub header: Header,
    pub body: RowBody,
    /// The header of the torque message applied (default without a fresh one).
    pub torque_header: Header,
    /// The headers of the estimate and runway result that torque used.
    pub inputs: [Header; 2],
    /// Publish time of the step's sensor sample (ns).
    pub sensor_publish_ns: u64,
    /// When the plant took the step's torque (ns; 0 without a fresh one).
    pub torque_received_ns: u64,
    /// How late the plant woke for this step's tick (ns; realtime only).
    pub tick_late_ns: u64,
}

/// The torque of the step arrived in time.
pub const COMMAND_FRESH: u32 = 0;
/// The torque of the step was missing or late; the last valid one was held.
pub const COMMAND_LATE: u32 = 1;
/// The plant skipped the period (it woke too late) and held the last valid torque.
pub const COMMAND_SKIPPED: u32 = 2;

/// The controller's torque was applied.
pub const MODE_CONTROLLER: u32 = 0;
/// The brake unit held the last valid command (a late or missing one).
pub const MODE_HELD: u32 = 1;
/// The brake unit's local fallback anti-skid law set the torque.
pub const MODE_FALLBACK: u32 = 2;

/// `RowBody::rejected_rule`: the brake unit's monitor lane applied the controller's command (or
/// there was none to judge).
pub const MONITOR_PASSED: u32 = 0;
/// The monitor lane refused the command: a torque not finite or outside `[0, T_max]`.
pub const MONITOR_RANGE: u32 = 1;
/// The monitor lane refused the command: it would have driven a wheel deep past the friction peak.
pub const MONITOR_SLIP: u32 = 2;

/// [`AckMsg::kind`]: row `step` is recorded; the plant may go on (step `u64::MAX`: start).
pub const ACK_ROW: u32 = 0;
/// [`AckMsg::kind`]: the plant waits for the torque of `step` in vain (a stage of the chain was
/// found dead or hung): it stops waiting and treats the step as one without a fresh command.
pub const ACK_SKIP: u32 = 1;

/// The plant did not wait for a torque: the supervisor had declared a stage of the chain down.
pub const COMMAND_DOWN: u32 = 3;

/// [`AckMsg::resume_step`] of a start: a new stop from the configured initial state.
pub const START_FRESH: u64 = u64::MAX;

/// Supervisor → plant: the start of the plant's loop (step `u64::MAX`), then in lockstep mode
/// one acknowledgement per row (in realtime mode the plant's own deadlines rule, and it reads
/// only the controller's PID from them).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("antiskid.AckMsg.v4")]
pub struct AckMsg {
    pub header: Header,
    /// [`ACK_ROW`], [`ACK_SKIP`] or [`ACK_CONTROLLER`].
    pub kind: u32,
    /// With [`ACK_ROW`]: bit `1 << Stage` set for each stage declared down for the next step;
    /// while any is set the plant does not wait for a torque.
    pub down_mask: u32,
    /// The PID of the run's controller process: the only one whose torques the plant applies
    /// (0: none is up).
    pub controller_pid: u32,
    pub _pad: u32,
    /// With the start: the step of the snapshot the plant resumes from (it waits until that
    /// snapshot has arrived on `plant-resume`), or [`START_FRESH`].
    pub resume_step: u64,
}

/// [`AckMsg::kind`]: the controller process changed (realtime: the plant reads it every step).
pub const ACK_CONTROLLER: u32 = 2;

/// The plant's memory of the supervisor's [`ACK_SKIP`]s, fed every acknowledgement it takes,
/// oldest first, whatever it was waiting for. A skip names the step whose torque will not come;
/// an [`ACK_ROW`] (a row's, or the start) makes every skip before it stale, since the supervisor
/// skips only the step the plant waits for after the last acknowledgement. So a skip that comes
/// in together with the acknowledgement the plant waits for (a restarted plant's start, with the
/// chain found down a moment later) is kept rather than dropped with the rest, and a skip of a
/// stop that was before a restart does not end a wait of the new one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Skips {
    step: Option<u64>,
}

impl Skips {
    pub fn note(&mut self, ack: &AckMsg) {
        match ack.kind {
            ACK_SKIP => self.step = Some(ack.header.step),
            ACK_ROW => self.step = None,
            _ => {}
        }
    }

    /// Whether the wait for the torque of step `k` is over.
    pub fn skips(&self, k: u64) -> bool {
        self.step == Some(k)
    }
}

/// The plant's state after a step, so that a restarted plant can resume.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.PlantSnapshot.v4")]
pub struct PlantSnapshot {
    pub header: Header,
    pub state: StateBody,
    /// The limited command applied over the last step (N·m).
    pub last_cmd_nm: [f64; WHEELS],
    /// The sensor-noise generator: stream position (low and high 64 bits), band-limited noise
    /// states (four wheels, ground speed), spike state.
    pub noise_word_pos: [u64; 2],
    pub noise_wheel: [f64; WHEELS],
    pub noise_ground: f64,
    pub noise_spike_value: f64,
    pub noise_spike_left: u32,
    pub _pad: u32,
}

/// The stages of the loop (the supervisor core's: one type from the wire to the reports).
pub use antiskid_supervisor_core::Stage;

/// What a stage's heartbeat says it is doing.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BeatState {
    Starting = 0,
    /// Its ports are open; it waits for its first input.
    Ready = 1,
    /// It has processed a step.
    Running = 2,
    /// It ends (its last heartbeat, after SIGTERM or the stop).
    Finished = 3,
}

impl BeatState {
    /// The state of wire value `v` (`None`: not a state).
    pub fn from_u32(v: u32) -> Option<Self> {
        [Self::Starting, Self::Ready, Self::Running, Self::Finished].get(v as usize).copied()
    }

    /// Ready or running: the process answers.
    pub fn answers(self) -> bool {
        matches!(self, Self::Ready | Self::Running)
    }
}

/// A stage's periodic status (each stage → supervisor).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("antiskid.Heartbeat.v3")]
pub struct Heartbeat {
    pub header: Header,
    /// [`Stage`] as u32.
    pub stage: u32,
    /// [`BeatState`] as u32: 0 starting, 1 ready, 2 running, 3 finished.
    pub state: u32,
    /// Steps processed.
    pub steps: u64,
    /// Deadline misses so far (latency from the sensor timestamp over the stage's budget).
    pub deadline_misses: u64,
    /// Samples rejected (non-finite fields, stale or out-of-order sequence).
    pub rejected: u64,
    /// Compute time of the last step (ns).
    pub last_compute_ns: u64,
    /// Latency from the sensor timestamp to this stage's publish, last step (ns).
    pub last_latency_ns: u64,
    /// Largest latency so far (ns).
    pub max_latency_ns: u64,
    /// Plant only: periods skipped because it woke too late.
    pub overruns: u64,
    /// The scheduling policy the stage's loop runs at, as the kernel has it (`sched(7)` codes:
    /// 0 SCHED_OTHER, 1 SCHED_FIFO, 2 SCHED_RR, ...), and its real-time priority (0 for the
    /// normal policies).
    pub sched_policy: u32,
    pub sched_priority: u32,
}

impl Heartbeat {
    /// What the heartbeat says the stage is doing (`None`: a state no stage sends).
    pub fn beat_state(&self) -> Option<BeatState> {
        BeatState::from_u32(self.state)
    }
}

/// What a receiver checks before it uses a sample: the validity flag and that every number a
/// consumer reads is finite. A sample that fails is rejected and counted; the receiver keeps
/// using the last valid one.
pub trait Checked {
    fn header(&self) -> &Header;
    /// Every field a consumer reads is finite.
    fn finite(&self) -> bool;
    fn usable(&self) -> bool {
        self.header().valid == VALID && self.finite()
    }
}

fn all_finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

fn state_finite(s: &StateBody) -> bool {
    all_finite(&[s.t_s, s.x_m, s.v_mps]) && all_finite(&s.omega_radps) && all_finite(&s.torque_nm)
}

impl Checked for SensorMsg {
    fn header(&self) -> &Header {
        &self.header
    }
    fn finite(&self) -> bool {
        let b = &self.body;
        all_finite(&[b.t_s, b.ground_speed_mps])
            && all_finite(&b.wheel_speed_radps)
            && all_finite(&b.torque_applied_nm)
            && state_finite(&self.truth)
    }
}

impl Checked for EstimateMsg {
    fn header(&self) -> &Header {
        &self.header
    }
    fn finite(&self) -> bool {
        let b = &self.body;
        all_finite(&[b.t_s, b.v_mps, b.load_wheel_n])
            && [b.slip, b.eta, b.omega_dot, b.mu, b.slope, b.eps, b.torque_nm, b.actuator_nm]
                .iter()
                .all(|a| all_finite(a))
            && state_finite(&self.truth)
    }
}

impl Checked for RunwayMsg {
    fn header(&self) -> &Header {
        &self.header
    }
    fn finite(&self) -> bool {
        let b = &self.body;
        all_finite(&[b.t_s, b.optimal_slip, b.eta_opt, b.eps_ref])
            && all_finite(&b.theta)
            && b.wheels.iter().all(|w| all_finite(&[w.optimal_slip, w.eta_opt, w.eps_ref]) && all_finite(&w.theta))
    }
}

impl Checked for TorqueMsg {
    fn header(&self) -> &Header {
        &self.header
    }
    fn finite(&self) -> bool {
        all_finite(&self.body.torque_nm)
    }
}

/// Service names of one run. Every name starts with the run prefix, so that runs and tests
/// never collide; the iceoryx2 domain prefix is derived from the same string (with the user's
/// uid: `antiskid_runtime::domain::shm_prefix`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    pub prefix: String,
}

/// The longest run prefix. Every path a run's domain makes (its root directory, iceoryx2's
/// unix-datagram sockets for the event services) has to fit a socket address (108 bytes); the
/// prefix appears twice in the longest of them. In `/tmp/antiskid-0` a prefix of 20 characters
/// fits; a longer runtime directory leaves room for fewer, which `Domain::new`
/// (`services/lib/runtime/src/domain.rs`) checks and says.
pub const MAX_PREFIX_LEN: usize = 20;

/// A run prefix [`ServiceNames::new`] refuses.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("run prefix {prefix:?}: must be 1 to {MAX_PREFIX_LEN} characters of A-Z, a-z, 0-9 or '-'")]
pub struct BadPrefix {
    pub prefix: String,
}

impl ServiceNames {
    /// `prefix` must be 1 to [`MAX_PREFIX_LEN`] characters of `[A-Za-z0-9-]`. No `_`: the domain
    /// prefix is `antiskid<uid>_<prefix>_`, so no run's files can then start with another run's
    /// domain prefix (`fpx` and `fpx-1` stay apart).
    pub fn new(prefix: &str) -> Result<Self, BadPrefix> {
        let ok = !prefix.is_empty()
            && prefix.len() <= MAX_PREFIX_LEN
            && prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-');
        if ok { Ok(Self { prefix: prefix.to_string() }) } else { Err(BadPrefix { prefix: prefix.to_string() }) }
    }

    /// The ports service `name` admits: exactly the run's own (see [`limits`]).
    pub fn limits_of(&self, name: &str) -> limits::Ports {
        let p = |publishers, subscribers| limits::Ports { publishers, subscribers };
        let tail = name.rsplit_once(&format!("antiskid/{}/", self.prefix)).map_or(name, |(_, t)| t);
        match tail {
            // plant → estimator, supervisor
            "sensor" => p(1, 2),
            // estimator → identifier, controller, supervisor
            "estimate" => p(1, 3),
            // identifier → controller, supervisor; controller → plant, supervisor
            "runway" | "torque" => p(1, 2),
            // row, ack, snapshots, heartbeats, and anything else: one to one
            _ => p(1, 1),
        }
    }

    pub fn sensor(&self) -> String {
        format!("antiskid/{}/sensor", self.prefix)
    }
    pub fn estimate(&self) -> String {
        format!("antiskid/{}/estimate", self.prefix)
    }
    pub fn runway(&self) -> String {
        format!("antiskid/{}/runway", self.prefix)
    }
    pub fn torque(&self) -> String {
        format!("antiskid/{}/torque", self.prefix)
    }
    pub fn row(&self) -> String {
        format!("antiskid/{}/row", self.prefix)
    }
    pub fn ack(&self) -> String {
        format!("antiskid/{}/ack", self.prefix)
    }
    pub fn snapshot(&self) -> String {
        format!("antiskid/{}/plant-snapshot", self.prefix)
    }
    /// Supervisor → a restarted plant: the snapshot to resume from.
    pub fn resume(&self) -> String {
        format!("antiskid/{}/plant-resume", self.prefix)
    }
    pub fn heartbeat(&self, stage: Stage) -> String {
        format!("antiskid/{}/heartbeat/{}", self.prefix, stage.name())
    }
}

/// Limits the services are created with (the supervisor creates, the stages open).
pub mod limits {
    /// Subscriber buffer of every data service: the newest few samples.
    pub const SUBSCRIBER_BUFFER: usize = 4;
    /// Buffer of the trace-row service (plant → supervisor): 2.5 s of rows at 5 ms, so that a
    /// descheduled supervisor loses none in realtime mode.
    pub const ROW_BUFFER: usize = 512;
    /// History for a late (or restarted) subscriber.
    pub const HISTORY: usize = 1;

    /// The ports a service admits. Exactly the run's own: a second publisher into a run (an
    /// intruder) cannot be created, and a restarted stage connects once its dead predecessor's
    /// ports are removed (the supervisor removes them when it finds the death).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub struct Ports {
        pub publishers: usize,
        pub subscribers: usize,
    }

    impl Ports {
        /// Every port is on a node of its own.
        pub fn nodes(&self) -> usize {
            self.publishers + self.subscribers
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn heartbeat_states_read_back_from_the_wire() {
        for st in [BeatState::Starting, BeatState::Ready, BeatState::Running, BeatState::Finished] {
            let h = Heartbeat { state: st as u32, ..Heartbeat::default() };
            assert_eq!(h.beat_state(), Some(st));
        }
        assert_eq!(Heartbeat { state: 4, ..Heartbeat::default() }.beat_state(), None);
        assert!(BeatState::Ready.answers() && BeatState::Running.answers());
        assert!(!BeatState::Starting.answers() && !BeatState::Finished.answers());
    }

    #[test]
    fn a_skip_that_comes_with_the_start_is_kept_and_one_before_it_is_stale() {
        let ack = |kind, step| AckMsg { header: Header { step, ..Header::default() }, kind, ..AckMsg::default() };
        let seen = |acks: &[AckMsg]| {
            let mut s = Skips::default();
            acks.iter().for_each(|a| s.note(a));
            s
        };
        // the start, then the skip of the step the resumed plant will wait for: kept
        assert!(seen(&[ack(ACK_ROW, u64::MAX), ack(ACK_SKIP, 350)]).skips(350));
        // a skip of the stop before the restart, then the start: stale
        assert!(!seen(&[ack(ACK_SKIP, 352), ack(ACK_ROW, u64::MAX)]).skips(352));
        // a row's acknowledgement and the next step's skip in one drain; a controller change keeps it
        let s = seen(&[ack(ACK_ROW, 9), ack(ACK_SKIP, 10), ack(ACK_CONTROLLER, 10)]);
        assert!(s.skips(10) && !s.skips(9) && !s.skips(11));
    }

    #[test]
    fn header_layout() {
        assert_eq!(size_of::<Header>(), 56);
        assert_eq!(offset_of!(Header, received_ns), 40);
        assert_eq!(offset_of!(Header, input_publish_ns), 48);
        assert_eq!(align_of::<Header>(), 8);
        assert_eq!(offset_of!(Header, seq), 8);
        assert_eq!(offset_of!(Header, sensor_ts_ns), 16);
        assert_eq!(offset_of!(Header, publish_ts_ns), 24);
        assert_eq!(offset_of!(Header, valid), 32);
    }

    #[test]
    fn message_layouts() {
        let state = size_of::<StateBody>();
        assert_eq!(size_of::<SensorMsg>(), 56 + 88 + state);
        assert_eq!(offset_of!(SensorMsg, body), 56);
        assert_eq!(offset_of!(SensorMsg, truth), 56 + 88);
        assert_eq!(size_of::<EstimateMsg>(), 56 + 296 + state);
        assert_eq!(offset_of!(EstimateMsg, truth), 56 + 296);
        assert_eq!(size_of::<RunwayMsg>(), 56 + 296);
        assert_eq!(size_of::<TorqueMsg>(), 56 + size_of::<CommandBody>() + 2 * 56);
        assert_eq!(offset_of!(TorqueMsg, inputs), 56 + size_of::<CommandBody>());
        assert_eq!(offset_of!(RowMsg, body), 56);
        assert_eq!(offset_of!(RowMsg, torque_header), 56 + size_of::<RowBody>());
        assert_eq!(size_of::<RowMsg>(), 56 + size_of::<RowBody>() + 3 * 56 + 24);
        assert_eq!(size_of::<AckMsg>(), 80);
        assert_eq!(offset_of!(AckMsg, controller_pid), 64);
        assert_eq!(offset_of!(Header, pid), 36);
        assert_eq!(offset_of!(AckMsg, kind), 56);
        assert_eq!(offset_of!(AckMsg, down_mask), 60);
        assert_eq!(offset_of!(AckMsg, resume_step), 72);
        assert_eq!(size_of::<PlantSnapshot>(), 56 + state + 32 + 16 + 32 + 16 + 8);
        assert_eq!(offset_of!(PlantSnapshot, last_cmd_nm), 56 + state);
        assert_eq!(size_of::<Heartbeat>(), 56 + 8 + 56 + 8);
        assert_eq!(offset_of!(Heartbeat, deadline_misses), 72);
        for a in [
            align_of::<SensorMsg>(),
            align_of::<EstimateMsg>(),
            align_of::<RunwayMsg>(),
            align_of::<TorqueMsg>(),
            align_of::<PlantSnapshot>(),
            align_of::<Heartbeat>(),
        ] {
            assert_eq!(a, 8);
        }
    }

    #[test]
    fn service_names_carry_the_run_prefix_and_reject_bad_ones() {
        let n = ServiceNames::new("run-42").unwrap();
        assert_eq!(n.sensor(), "antiskid/run-42/sensor");
        assert_eq!(n.heartbeat(Stage::Nmpc), "antiskid/run-42/heartbeat/nmpc");
        assert!(ServiceNames::new(&"x".repeat(MAX_PREFIX_LEN)).is_ok());
        for bad in ["", "a/b", "white space", "under_score", &"x".repeat(MAX_PREFIX_LEN + 1)] {
            assert!(ServiceNames::new(bad).is_err(), "{bad:?}");
        }
    }

    /// Every message derives `ZeroCopySend` (its versioned type name is in the derive attribute).
    #[test]
    fn every_message_is_zero_copy_send() {
        use iceoryx2::prelude::ZeroCopySend;
        fn is_zero_copy<T: ZeroCopySend>() {}
        is_zero_copy::<SensorMsg>();
        is_zero_copy::<EstimateMsg>();
        is_zero_copy::<RunwayMsg>();
        is_zero_copy::<TorqueMsg>();
        is_zero_copy::<PlantSnapshot>();
        is_zero_copy::<Heartbeat>();
        is_zero_copy::<RowMsg>();
        is_zero_copy::<AckMsg>();
    }

    #[test]
    fn a_sample_with_a_non_finite_field_or_no_valid_flag_is_not_usable() {
        let ok = EstimateMsg {
            header: Header { valid: VALID, ..Header::default() },
            body: EstimateBody::default(),
            truth: StateBody::default(),
        };
        assert!(ok.usable());
        let mut nan = ok;
        nan.body.mu[2] = f64::NAN;
        assert!(!nan.usable());
        let mut inf = ok;
        inf.body.v_mps = f64::INFINITY;
        assert!(!inf.usable());
        let invalid = EstimateMsg { header: Header::default(), ..ok };
        assert!(!invalid.usable());
        let mut t = TorqueMsg { header: Header { valid: VALID, ..Header::default() }, ..TorqueMsg::default() };
        assert!(t.usable());
        t.body.torque_nm[0] = f64::NAN;
        assert!(!t.usable());
        let mut r = RunwayMsg { header: Header { valid: VALID, ..Header::default() }, body: RunwayBody::default() };
        assert!(r.usable());
        r.body.optimal_slip = f64::NEG_INFINITY;
        assert!(!r.usable());
        let mut m = SensorMsg {
            header: Header { valid: VALID, ..Header::default() },
            body: SensorBody::default(),
            truth: StateBody::default(),
        };
        assert!(m.usable());
        m.body.wheel_speed_radps[3] = f64::NAN;
        assert!(!m.usable());
    }
}
