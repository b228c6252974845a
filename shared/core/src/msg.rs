//! Payloads of the shared-memory services: fixed-layout `#[repr(C)]` records, one per service.
//!
//! Every payload is `Copy`, has no pointers and no implicit padding (explicit `_pad` fields,
//! checked by the size assertions below and by the wire-format test), and carries a sequence
//! number `seq` and a time stamp `t_ns`: `CLOCK_MONOTONIC` nanoseconds in a real-time run,
//! simulated nanoseconds in a lockstep run. Samples on the critical path (camera, estimator, smc,
//! pressure-io) carry the originating camera frame's `frame_seq` and one stamp per hop, so that
//! a late command can be traced back to the hop that made it late.
//!
//! The layout of every type is documented for Python and C clients in `docs/wire-format.md`;
//! a test parses that file and compares it with these definitions. The `#[type_name("...")]`
//! of each type is part of the wire contract: iceoryx2 refuses to connect ports whose type name,
//! size or alignment differ.
//!
//! Arrays are plain `[f64; N]` (nalgebra types are not `ZeroCopySend`); the accessors returning
//! nalgebra vectors convert at the edge.
//!
//! `#[derive(ZeroCopySend)]` expands to an `unsafe impl` (the trait is `unsafe`: the derive
//! cannot check the layout itself, the assertions and tests here do). The workspace's
//! `unsafe_code = "forbid"` does not fire on that expansion, so no `allow` is needed and no
//! hand-written `unsafe` can creep in.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// Number of pressure chambers: two sections of three, in order 1..6 (section 1 chambers 1-3,
/// then section 2 chambers 4-6).
pub const CHAMBERS: usize = 6;
/// Number of coordinates of the controller's model: 2 segments x (l, ux, uy).
pub const CONTROLLER_COORDS: usize = 6;
/// Number of coordinates of the simulated plant: 4 segments x (l, ux, uy).
pub const PLANT_COORDS: usize = 12;

/// The `frame_seq` of a sample with no camera frame behind it: the lockstep "no frame" marker,
/// an estimate before the first accepted frame, a command computed from such an estimate or a
/// safe command, and a safe-state applied sample. Not 0, which is a real frame's number (the
/// cameras count their frames from 0). A sample's [`Default`] carries it.
pub const NO_FRAME: u64 = u64::MAX;

/// The name of every shared-memory service, defined once. The service specs of the io crate
/// (`softarm::services`, where each name is paired with its payload and QoS) take their names
/// from here, and so do the nodes of this crate that name the service they watch. A service's
/// event companion has the same name.
pub mod service_names {
    /// Camera -> estimator, [`super::MarkerSample`].
    pub const MARKER: &str = "softarm/marker";
    /// Estimator -> smc, [`super::StateEstimate`].
    pub const STATE: &str = "softarm/state";
    /// Feedforward -> smc, [`super::Setpoint`].
    pub const SETPOINT: &str = "softarm/setpoint";
    /// Smc -> pressure-io, [`super::PressureCommand`].
    pub const COMMAND: &str = "softarm/command";
    /// Pressure-io -> rig-sim and recorder, [`super::AppliedPressure`].
    pub const APPLIED: &str = "softarm/applied";
    /// Rig-sim -> camera-sim and recorder, [`super::RigState`].
    pub const RIG: &str = "softarm/rig";
    /// Pressure-io -> monitors, [`super::LatencySummary`].
    pub const LATENCY: &str = "softarm/latency";
    /// Launcher -> pressure-io, [`super::LauncherHeartbeat`].
    pub const HEARTBEAT: &str = "softarm/heartbeat";
    /// Clients -> feedforward, [`super::Goal`].
    pub const GOAL: &str = "softarm/goal";
    /// Feedforward -> clients, [`super::GoalStatus`].
    pub const GOAL_STATUS: &str = "softarm/goal-status";
}

/// Common access to the sequence number and time stamp every payload carries.
pub trait Stamped {
    /// Sequence number of this sample on its service, incremented by one per published sample.
    fn seq(&self) -> u64;
    /// Time stamp of the sample, ns (`CLOCK_MONOTONIC` in real time, simulated in lockstep).
    fn t_ns(&self) -> u64;
}

macro_rules! impl_stamped {
    ($($t:ty),* $(,)?) => {
        $(impl Stamped for $t {
            fn seq(&self) -> u64 {
                self.seq
            }
            fn t_ns(&self) -> u64 {
                self.t_ns
            }
        })*
    };
}

/// Counts samples missing from a stream by the gaps in its sequence numbers.
///
/// A consumer feeds every received `seq`; a gap `seq - last - 1 > 0` is counted as lost. A
/// sequence number that does not increase (a restarted publisher starting again from 0, or a
/// duplicate) is counted as a restart and resynchronises without counting losses.
///
/// ```
/// # use softarm_core::msg::LossCounter;
/// let mut c = LossCounter::default();
/// assert_eq!(c.observe(0), 0);
/// assert_eq!(c.observe(3), 2); // 1 and 2 were lost
/// assert_eq!(c.lost(), 2);
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LossCounter {
    last: Option<u64>,
    lost: u64,
    restarts: u64,
    received: u64,
}

impl LossCounter {
    /// Records the sequence number `seq` of a received sample; returns how many samples were
    /// lost just before it (0 if none or after a restart).
    pub fn observe(&mut self, seq: u64) -> u64 {
        self.received += 1;
        let gap = match self.last {
            Some(last) if seq > last => seq - last - 1,
            Some(_) => {
                self.restarts += 1;
                0
            }
            None => 0,
        };
        self.last = Some(seq);
        self.lost += gap;
        gap
    }

    /// Total samples lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Total samples received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// How often the sequence went backwards or repeated (publisher restarts).
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The last sequence number seen.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

/// Tip marker measured by the camera (service `softarm/marker`, camera -> estimator).
///
/// Its [`Default`] is all zero but `frame_seq` = [`NO_FRAME`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("MarkerSample")]
pub struct MarkerSample {
    /// Sequence number on `softarm/marker`.
    pub seq: u64,
    /// Time the sample was published, ns.
    pub t_ns: u64,
    /// Sequence number of the camera frame this marker was found in.
    pub frame_seq: u64,
    /// Time the frame was captured (exposure mid-point), ns.
    pub t_capture_ns: u64,
    /// Marker position in the base frame, m.
    pub position_m: [f64; 3],
    /// Marker velocity in the base frame, m/s (valid if [`Self::FLAG_HAS_VELOCITY`]).
    pub velocity_m_s: [f64; 3],
    /// Bit 0 [`Self::FLAG_VALID`], bit 1 [`Self::FLAG_HAS_VELOCITY`], bit 2
    /// [`Self::FLAG_TICK_COMPLETE`].
    pub flags: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl Default for MarkerSample {
    fn default() -> Self {
        Self {
            seq: 0,
            t_ns: 0,
            frame_seq: NO_FRAME,
            t_capture_ns: 0,
            position_m: [0.0; 3],
            velocity_m_s: [0.0; 3],
            flags: 0,
            _pad: [0; 4],
        }
    }
}

impl MarkerSample {
    /// Flag bit 0: the marker was found in the frame and `position_m` is a measurement.
    pub const FLAG_VALID: u32 = 1 << 0;
    /// Flag bit 1: `velocity_m_s` holds a velocity estimate.
    pub const FLAG_HAS_VELOCITY: u32 = 1 << 1;
    /// Flag bit 2 (lockstep runs only): the last marker sample of the control tick at `t_ns`.
    /// In lockstep the camera publishes exactly one sample per tick carrying this flag: either
    /// the last of the frames delivered in that tick (valid), or, if none was delivered, a
    /// "no frame" sample with only this flag set (not valid, `frame_seq` [`NO_FRAME`]). The estimator
    /// publishes its estimate of the tick when it sees this flag. Never set in real time.
    pub const FLAG_TICK_COMPLETE: u32 = 1 << 2;

    /// The "no frame in this tick" sample of a lockstep run at tick time `t_ns`.
    pub fn no_frame(seq: u64, t_ns: u64) -> Self {
        Self {
            seq,
            t_ns,
            flags: Self::FLAG_TICK_COMPLETE,
            ..Self::default()
        }
    }

    /// Whether this sample completes its lockstep tick ([`Self::FLAG_TICK_COMPLETE`]).
    pub fn completes_tick(&self) -> bool {
        self.flags & Self::FLAG_TICK_COMPLETE != 0
    }

    /// A valid position measurement without velocity.
    pub fn new(
        seq: u64,
        t_ns: u64,
        frame_seq: u64,
        t_capture_ns: u64,
        position_m: [f64; 3],
    ) -> Self {
        Self {
            seq,
            t_ns,
            frame_seq,
            t_capture_ns,
            position_m,
            flags: Self::FLAG_VALID,
            ..Self::default()
        }
    }

    /// Whether the marker was found ([`Self::FLAG_VALID`]).
    pub fn is_valid(&self) -> bool {
        self.flags & Self::FLAG_VALID != 0
    }

    /// The velocity, if the sample has one ([`Self::FLAG_HAS_VELOCITY`]), m/s.
    pub fn velocity(&self) -> Option<Vector3<f64>> {
        (self.flags & Self::FLAG_HAS_VELOCITY != 0).then(|| Vector3::from(self.velocity_m_s))
    }

    /// The position as a nalgebra vector, m.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::from(self.position_m)
    }
}

/// Estimated state of the arm (service `softarm/state`, estimator -> smc).
///
/// Its [`Default`] is all zero but `frame_seq` = [`NO_FRAME`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("StateEstimate")]
pub struct StateEstimate {
    /// Sequence number on `softarm/state`.
    pub seq: u64,
    /// Time the sample was published, ns.
    pub t_ns: u64,
    /// Camera frame of the last measurement fused into this estimate ([`NO_FRAME`] before the
    /// first).
    pub frame_seq: u64,
    /// Capture time of that frame, ns.
    pub t_capture_ns: u64,
    /// Time the camera published the marker, ns.
    pub t_camera_publish_ns: u64,
    /// Time the estimator received the marker, ns.
    pub t_estimator_receive_ns: u64,
    /// Time the estimator published this estimate, ns (equals `t_ns`).
    pub t_estimator_publish_ns: u64,
    /// Time the estimate refers to (it may be predicted ahead of the capture), ns.
    pub t_state_ns: u64,
    /// Tip position in the base frame, m.
    pub tip_position_m: [f64; 3],
    /// Tip velocity in the base frame, m/s.
    pub tip_velocity_m_s: [f64; 3],
    /// Controller-model coordinates, 2 segments x (l m, ux rad, uy rad).
    pub q: [f64; CONTROLLER_COORDS],
    /// Their rates, 2 segments x (l m/s, ux rad/s, uy rad/s).
    pub qd: [f64; CONTROLLER_COORDS],
    /// Norm of the measurement innovation (measured minus predicted tip), m.
    pub innovation_m: f64,
    /// Bit 0 [`Self::FLAG_STALE`], bit 1 [`Self::FLAG_REJECTED`], bit 2 [`Self::FLAG_FXG`],
    /// bit 3 [`Self::FLAG_PREDICTED`].
    pub flags: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl Default for StateEstimate {
    fn default() -> Self {
        Self {
            seq: 0,
            t_ns: 0,
            frame_seq: NO_FRAME,
            t_capture_ns: 0,
            t_camera_publish_ns: 0,
            t_estimator_receive_ns: 0,
            t_estimator_publish_ns: 0,
            t_state_ns: 0,
            tip_position_m: [0.0; 3],
            tip_velocity_m_s: [0.0; 3],
            q: [0.0; CONTROLLER_COORDS],
            qd: [0.0; CONTROLLER_COORDS],
            innovation_m: 0.0,
            flags: 0,
            _pad: [0; 4],
        }
    }
}

impl StateEstimate {
    /// Flag bit 0: no fresh measurement; the estimate is a prediction only.
    pub const FLAG_STALE: u32 = 1 << 0;
    /// Flag bit 1: the last measurement was rejected by the innovation gate.
    pub const FLAG_REJECTED: u32 = 1 << 1;
    /// Flag bit 2: the estimator flagged the measurement function f_xg (e.g. near-singular).
    pub const FLAG_FXG: u32 = 1 << 2;
    /// Flag bit 3: no good frame within the frame timeout, but the last one is at most the
    /// estimator's prediction limit old: the estimate is predicted across the gap (it stays
    /// usable; [`Self::FLAG_STALE`] is set instead once the gap is longer).
    pub const FLAG_PREDICTED: u32 = 1 << 3;

    /// Whether the estimate is a prediction without a fresh measurement.
    pub fn is_stale(&self) -> bool {
        self.flags & Self::FLAG_STALE != 0
    }

    /// Whether the estimate is predicted across a short gap of frames (still usable).
    pub fn is_predicted(&self) -> bool {
        self.flags & Self::FLAG_PREDICTED != 0
    }

    /// The model coordinates as a nalgebra vector.
    pub fn q_vector(&self) -> SVector<f64, CONTROLLER_COORDS> {
        SVector::from(self.q)
    }

    /// The model coordinate rates as a nalgebra vector.
    pub fn qd_vector(&self) -> SVector<f64, CONTROLLER_COORDS> {
        SVector::from(self.qd)
    }

    /// The tip position as a nalgebra vector, m.
    pub fn tip_position(&self) -> Vector3<f64> {
        Vector3::from(self.tip_position_m)
    }
}

/// Desired motion and its feedforward, computed ahead of time (service `softarm/setpoint`,
/// feedforward -> smc).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("Setpoint")]
pub struct Setpoint {
    /// Sequence number on `softarm/setpoint`.
    pub seq: u64,
    /// Time the sample was published, ns.
    pub t_ns: u64,
    /// Time this setpoint is for (the control tick it applies to), ns.
    pub t_setpoint_ns: u64,
    /// Desired tip position x_d, m.
    pub x_d_m: [f64; 3],
    /// Desired tip velocity, m/s.
    pub xd_d_m_s: [f64; 3],
    /// Desired tip acceleration, m/s^2.
    pub xdd_d_m_s2: [f64; 3],
    /// Feedforward model coordinates, 2 segments x (l m, ux rad, uy rad).
    pub q_ff: [f64; CONTROLLER_COORDS],
    /// Feedforward chamber pressures, chamber order 1..6, Pa.
    pub p_ff_pa: [f64; CHAMBERS],
    /// Contact point on the obstacle, base frame, m (valid if `contact == 1`).
    pub contact_point_m: [f64; 3],
    /// Tip residual of the feedforward solve, m.
    pub residual_m: f64,
    /// 0 no contact, 1 contact.
    pub contact: u32,
    /// Index of the segment in contact (0-based; meaningful if `contact == 1`).
    pub contact_segment: u32,
    /// Bit 0 [`Self::FLAG_BOUND_ACTIVE`], bit 1 [`Self::FLAG_UNREACHABLE`].
    pub flags: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl Setpoint {
    /// `contact` value: no contact.
    pub const CONTACT_NONE: u32 = 0;
    /// `contact` value: the arm is in contact with an obstacle.
    pub const CONTACT: u32 = 1;
    /// Flag bit 0: a pressure bound is active in the feedforward solution.
    pub const FLAG_BOUND_ACTIVE: u32 = 1 << 0;
    /// Flag bit 1: the target is unreachable; the setpoint is the closest solution.
    pub const FLAG_UNREACHABLE: u32 = 1 << 1;

    /// Whether the setpoint is in contact with an obstacle.
    pub fn in_contact(&self) -> bool {
        self.contact == Self::CONTACT
    }
}

/// Chamber pressure command of the sliding mode controller (service `softarm/command`,
/// smc -> pressure-io).
///
/// Its [`Default`] is all zero but `frame_seq` = [`NO_FRAME`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("PressureCommand")]
pub struct PressureCommand {
    /// Sequence number on `softarm/command`.
    pub seq: u64,
    /// Time the sample was published, ns.
    pub t_ns: u64,
    /// Camera frame behind the state estimate this command was computed from.
    pub frame_seq: u64,
    /// Control tick time, ns.
    pub t_tick_ns: u64,
    /// Capture time of the frame, ns.
    pub t_capture_ns: u64,
    /// Time the camera published the marker, ns.
    pub t_camera_publish_ns: u64,
    /// Time the estimator received the marker, ns.
    pub t_estimator_receive_ns: u64,
    /// Time the estimator published the state, ns.
    pub t_estimator_publish_ns: u64,
    /// Time the smc received the state, ns.
    pub t_smc_receive_ns: u64,
    /// Time the smc published this command, ns (equals `t_ns`).
    pub t_smc_publish_ns: u64,
    /// Sequence number of the setpoint used.
    pub setpoint_seq: u64,
    /// Commanded chamber pressures, chamber order 1..6, Pa.
    pub pressures_pa: [f64; CHAMBERS],
    /// Bit 0 [`Self::FLAG_SATURATED`], bit 1 [`Self::FLAG_SAFE`], bit 2
    /// [`Self::FLAG_TIMER_TICK`], bit 3 [`Self::FLAG_START`].
    pub flags: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl Default for PressureCommand {
    fn default() -> Self {
        Self {
            seq: 0,
            t_ns: 0,
            frame_seq: NO_FRAME,
            t_tick_ns: 0,
            t_capture_ns: 0,
            t_camera_publish_ns: 0,
            t_estimator_receive_ns: 0,
            t_estimator_publish_ns: 0,
            t_smc_receive_ns: 0,
            t_smc_publish_ns: 0,
            setpoint_seq: 0,
            pressures_pa: [0.0; CHAMBERS],
            flags: 0,
            _pad: [0; 4],
        }
    }
}

impl PressureCommand {
    /// Flag bit 0: the controller output was saturated at a pressure limit.
    pub const FLAG_SATURATED: u32 = 1 << 0;
    /// Flag bit 1: a safe command (the controller has no valid input).
    pub const FLAG_SAFE: u32 = 1 << 1;
    /// Flag bit 2 (real time): the tick was started by the control timer (it may also have
    /// taken a new estimate that arrived with it); its `t_tick_ns` measures the period
    /// jitter. A tick started by a new estimate alone does not have it.
    pub const FLAG_TIMER_TICK: u32 = 1 << 2;
    /// Flag bit 3: a command of the start sequence from vented valves (the ramp to the start
    /// pose's feedforward, then its hold until the tip has settled), not of the control law
    /// ([`crate::node::start`]).
    pub const FLAG_START: u32 = 1 << 3;

    /// Copies the hop stamps of the state estimate `s` this command is computed from.
    pub fn trace_from(&mut self, s: &StateEstimate, t_smc_receive_ns: u64) {
        self.frame_seq = s.frame_seq;
        self.t_capture_ns = s.t_capture_ns;
        self.t_camera_publish_ns = s.t_camera_publish_ns;
        self.t_estimator_receive_ns = s.t_estimator_receive_ns;
        self.t_estimator_publish_ns = s.t_estimator_publish_ns;
        self.t_smc_receive_ns = t_smc_receive_ns;
    }
}

/// Pressures written to the actuator backend (service `softarm/applied`,
/// pressure-io -> rig-sim and recorder).
///
/// Its [`Default`] is all zero but `command_seq` = [`AppliedPressure::NO_COMMAND`] and
/// `frame_seq` = [`NO_FRAME`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("AppliedPressure")]
pub struct AppliedPressure {
    /// Sequence number on `softarm/applied`.
    pub seq: u64,
    /// Time the sample was published, ns.
    pub t_ns: u64,
    /// Sequence number of the command applied ([`Self::NO_COMMAND`] in the safe state).
    pub command_seq: u64,
    /// Camera frame behind that command.
    pub frame_seq: u64,
    /// Capture time of that frame, ns.
    pub t_capture_ns: u64,
    /// Time the pressures were written to the actuator backend, ns.
    pub t_written_ns: u64,
    /// Pressures sent to the backend after limits, chamber order 1..6, Pa.
    pub pressures_pa: [f64; CHAMBERS],
    /// Pressures measured by the backend, Pa (0 if the backend cannot measure).
    pub measured_pa: [f64; CHAMBERS],
    /// Bit 0 [`Self::FLAG_SAFE_STATE`], bit 1 [`Self::FLAG_CLAMPED`], bit 2
    /// [`Self::FLAG_STALE_COMMAND`], bit 3 [`Self::FLAG_DEVICE_FAULT`], bit 4
    /// [`Self::FLAG_DEVICE_FALLBACK`], bit 5 [`Self::FLAG_HELD`], bit 6 [`Self::FLAG_RAMP`].
    pub flags: u32,
    /// Number of chambers clamped to a limit in this sample.
    pub clamp_count: u32,
}

impl Default for AppliedPressure {
    fn default() -> Self {
        Self {
            seq: 0,
            t_ns: 0,
            command_seq: Self::NO_COMMAND,
            frame_seq: NO_FRAME,
            t_capture_ns: 0,
            t_written_ns: 0,
            pressures_pa: [0.0; CHAMBERS],
            measured_pa: [0.0; CHAMBERS],
            flags: 0,
            clamp_count: 0,
        }
    }
}

impl AppliedPressure {
    /// The `command_seq` of a sample that applies no command of the smc: a safe-state sample
    /// (the safe pressures, whatever the command was). Not 0, the first command's number.
    pub const NO_COMMAND: u64 = u64::MAX;
    /// Flag bit 0: the backend is in its safe state.
    pub const FLAG_SAFE_STATE: u32 = 1 << 0;
    /// Flag bit 1: at least one pressure was clamped to a limit.
    pub const FLAG_CLAMPED: u32 = 1 << 1;
    /// Flag bit 2: the command was older than allowed when written.
    pub const FLAG_STALE_COMMAND: u32 = 1 << 2;
    /// Flag bit 3: the actuator device is not answering (serial backend: no valid reply within
    /// its timeout); only safe pressures are written until it answers again.
    pub const FLAG_DEVICE_FAULT: u32 = 1 << 3;
    /// Flag bit 4: the actuator device reports that its own fallback is active (it missed the
    /// host's frames for its deadline).
    pub const FLAG_DEVICE_FALLBACK: u32 = 1 << 4;
    /// Flag bit 5: nothing was written (safe state `hold` before the first command): the
    /// valves keep what they have and `pressures_pa` means nothing.
    pub const FLAG_HELD: u32 = 1 << 5;
    /// Flag bit 6: the pressures are on a bumpless ramp, rate-limited from the last written
    /// ones towards the safe pressures (with [`Self::FLAG_SAFE_STATE`]) or, after an outage,
    /// towards the commands (without it); the target is not reached yet.
    pub const FLAG_RAMP: u32 = 1 << 6;

    /// Whether pressures were written (not [`Self::FLAG_HELD`]).
    pub fn was_written(&self) -> bool {
        self.flags & Self::FLAG_HELD == 0
    }
}

/// The simulated plant's truth and, in lockstep, the clock (service `softarm/rig`,
/// rig-sim -> camera-sim and recorder).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("RigState")]
pub struct RigState {
    /// Sequence number on `softarm/rig`.
    pub seq: u64,
    /// Simulated time of this state, ns.
    pub t_ns: u64,
    /// Tip position in the base frame, m.
    pub tip_position_m: [f64; 3],
    /// Tip velocity in the base frame, m/s.
    pub tip_velocity_m_s: [f64; 3],
    /// Plant coordinates, 4 segments x (l m, ux rad, uy rad).
    pub q: [f64; PLANT_COORDS],
    /// Actual actuator (chamber) pressures, chamber order 1..6, Pa.
    pub chamber_pa: [f64; CHAMBERS],
    /// Pressures commanded to the actuator model, chamber order 1..6, Pa.
    pub commanded_pa: [f64; CHAMBERS],
    /// Total contact force on the arm, base frame, N.
    pub contact_force_n: [f64; 3],
    /// Bit 0 [`Self::FLAG_CONTACT`], bit 1 [`Self::FLAG_LOCKSTEP`].
    pub flags: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl RigState {
    /// Flag bit 0: the arm touches an obstacle.
    pub const FLAG_CONTACT: u32 = 1 << 0;
    /// Flag bit 1: lockstep run; `t_ns` is the simulation clock the other processes follow.
    pub const FLAG_LOCKSTEP: u32 = 1 << 1;
}

/// The launcher's heartbeat (service `softarm/heartbeat`, launcher -> pressure-io): published
/// every [`LauncherHeartbeat::PERIOD_MS`] ms from the launcher's supervision loop while it
/// supervises a real-time run. pressure-io, started with `--launcher-heartbeat-ms N`, goes to
/// its safe pressures and stops when none has come for N ms (a launcher that is stopped or
/// hung; a dead one is reported at once by the kernel's parent-death signal).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("LauncherHeartbeat")]
pub struct LauncherHeartbeat {
    /// Sequence number on `softarm/heartbeat`.
    pub seq: u64,
    /// Time the heartbeat was published, ns (`CLOCK_MONOTONIC`).
    pub t_ns: u64,
    /// The launcher's process id.
    pub launcher_pid: u32,
    /// Explicit padding, always zero.
    pub _pad: [u8; 4],
}

impl LauncherHeartbeat {
    /// How often the launcher publishes a heartbeat, ms.
    pub const PERIOD_MS: u64 = 10;
}

/// A target point for the tip from a client of an external run (service `softarm/goal`,
/// client -> feedforward). The feedforward validates it ([`crate::goal::GoalValidator`]) and
/// answers with a [`GoalStatus`] of the same `client_id` and `seq` on `softarm/goal-status`;
/// an accepted goal is reached along a rate-limited minimum-jerk path that starts where the
/// previous accepted goal ends (goals queue; a client sends a trajectory as a sequence).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("Goal")]
pub struct Goal {
    /// The client's sequence number of this goal (echoed in the status as `goal_seq`).
    pub seq: u64,
    /// Time the client sent it, ns (the client's `CLOCK_MONOTONIC`; informational).
    pub t_ns: u64,
    /// The client's own id, echoed in the status so that several clients can tell their
    /// replies apart (0 is the id of the scenario's scripted goals: use another).
    pub client_id: u64,
    /// Target tip position, base frame, m.
    pub target_m: [f64; 3],
    /// Time to reach it from where the previous goal ends, s; 0: as fast as the run's speed
    /// limit allows.
    pub duration_s: f64,
    /// Peak tip speed on the way, m/s; 0: the run's limit (a larger value is refused).
    pub max_speed_m_s: f64,
}

/// The feedforward's answer to one [`Goal`] (service `softarm/goal-status`, feedforward ->
/// clients): accepted with the times the path starts and arrives, or refused with a reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("GoalStatus")]
pub struct GoalStatus {
    /// Sequence number on `softarm/goal-status`.
    pub seq: u64,
    /// Time the status was published, ns.
    pub t_ns: u64,
    /// The goal's `client_id`.
    pub client_id: u64,
    /// The goal's `seq`.
    pub goal_seq: u64,
    /// Tick time the path to the goal starts, ns (0 if refused); same clock as
    /// `Setpoint::t_setpoint_ns`.
    pub t_start_ns: u64,
    /// Tick time the setpoint arrives at the goal, ns (0 if refused).
    pub t_arrival_ns: u64,
    /// The goal's target, base frame, m.
    pub target_m: [f64; 3],
    /// [`Self::ACCEPTED`] or [`Self::REFUSED`].
    pub status: u32,
    /// Why it was refused: one of `GoalStatus::REASON_*` (0 when accepted).
    pub reason: u32,
}

impl GoalStatus {
    /// `status`: the goal is queued; the setpoint moves to it from `t_start_ns`.
    pub const ACCEPTED: u32 = 1;
    /// `status`: the goal is refused (`reason` says why); the setpoint does not move for it.
    pub const REFUSED: u32 = 2;
    /// `reason`: none (accepted).
    pub const REASON_NONE: u32 = 0;
    /// `reason`: a field is NaN or infinite, a duration or speed is negative, or the duration
    /// is longer than an hour.
    pub const REASON_MALFORMED: u32 = 1;
    /// `reason`: the target is at or above the mount (z <= 0).
    pub const REASON_ABOVE_MOUNT: u32 = 2;
    /// `reason`: the target is farther from the mount than the arm reaches.
    pub const REASON_OUTSIDE_WORKSPACE: u32 = 3;
    /// `reason`: within reach, but the feedforward's `f_xg` finds no equilibrium inside the
    /// pressure limits there (what the feedforward flags as unreachable).
    pub const REASON_NOT_REACHABLE: u32 = 4;
    /// `reason`: the duration or max speed asks for a peak tip speed above the run's limit, or
    /// a duration below its shortest leg.
    pub const REASON_TOO_FAST: u32 = 5;
    /// `reason`: the run is not in external mode (its scenario has no `[external]` table).
    pub const REASON_NOT_EXTERNAL: u32 = 6;
    /// `reason`: the run's queue of pending goals is full.
    pub const REASON_QUEUE_FULL: u32 = 7;

    /// Whether the goal was accepted.
    pub fn accepted(&self) -> bool {
        self.status == Self::ACCEPTED
    }
}

/// A stage of the pipeline whose latency [`LatencySummary`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum LatencyStage {
    /// Camera publish to estimator receive.
    CameraToEstimator = 0,
    /// Estimator receive to estimator publish.
    EstimatorCompute = 1,
    /// Estimator publish to smc receive.
    EstimatorToSmc = 2,
    /// Smc receive to smc publish.
    SmcCompute = 3,
    /// Smc publish to pressure-io write.
    SmcToPressureIo = 4,
    /// Frame capture to pressure-io write.
    EndToEnd = 5,
    /// Deviation of the control period from its nominal value (timer ticks only).
    PeriodJitter = 6,
    /// Camera publish to pressure-io write: the pipeline's critical path (stages 0 to 4).
    CriticalPath = 7,
}

impl LatencyStage {
    /// Number of stages.
    pub const COUNT: usize = 8;
    /// Every stage, in row order of [`LatencySummary::stage_ns`].
    pub const ALL: [LatencyStage; Self::COUNT] = [
        Self::CameraToEstimator,
        Self::EstimatorCompute,
        Self::EstimatorToSmc,
        Self::SmcCompute,
        Self::SmcToPressureIo,
        Self::EndToEnd,
        Self::PeriodJitter,
        Self::CriticalPath,
    ];

    /// A short label of the stage, for tables and logs.
    pub fn label(self) -> &'static str {
        match self {
            Self::CameraToEstimator => "camera -> estimator (hop)",
            Self::EstimatorCompute => "estimator compute",
            Self::EstimatorToSmc => "estimator -> smc (hop)",
            Self::SmcCompute => "smc compute",
            Self::SmcToPressureIo => "smc -> pressure-io (hop)",
            Self::EndToEnd => "frame capture -> written (end to end)",
            Self::PeriodJitter => "control period jitter",
            Self::CriticalPath => "camera publish -> written (critical path)",
        }
    }

    /// Row index in [`LatencySummary::stage_ns`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Latency percentiles of one stage, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Percentiles {
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

impl From<[u64; 4]> for Percentiles {
    fn from(v: [u64; 4]) -> Self {
        Self {
            p50_ns: v[0],
            p99_ns: v[1],
            p999_ns: v[2],
            max_ns: v[3],
        }
    }
}

impl From<Percentiles> for [u64; 4] {
    fn from(p: Percentiles) -> Self {
        [p.p50_ns, p.p99_ns, p.p999_ns, p.max_ns]
    }
}

/// Periodic latency statistics of the critical path (service `softarm/latency`,
/// pressure-io -> monitors).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("LatencySummary")]
pub struct LatencySummary {
    /// Sequence number on `softarm/latency`.
    pub seq: u64,
    /// Time the summary was published, ns.
    pub t_ns: u64,
    /// Number of commands the statistics are computed over (every command since pressure-io
    /// started: the statistics are cumulative).
    pub count: u64,
    /// Per stage (rows in [`LatencyStage`] order): p50, p99, p99.9, max, ns.
    pub stage_ns: [[u64; 4]; LatencyStage::COUNT],
    /// Control ticks that missed their deadline: a tick on a new estimate whose estimate was
    /// published more than one control period before the tick, or a timer tick more than one
    /// period late.
    pub missed_deadlines: u64,
    /// Camera frames that never produced a command (gaps in the commands' `frame_seq`).
    pub lost_frames: u64,
}

impl LatencySummary {
    /// The percentiles of one stage.
    pub fn stage(&self, stage: LatencyStage) -> Percentiles {
        Percentiles::from(self.stage_ns[stage.index()])
    }

    /// Sets the percentiles of one stage.
    pub fn set_stage(&mut self, stage: LatencyStage, p: Percentiles) {
        self.stage_ns[stage.index()] = p.into();
    }
}

impl_stamped!(
    MarkerSample,
    StateEstimate,
    Setpoint,
    PressureCommand,
    AppliedPressure,
    RigState,
    LatencySummary,
    LauncherHeartbeat,
    Goal,
    GoalStatus,
);

// Sizes and alignments are part of the wire contract (docs/wire-format.md): a change here is a
// change of the protocol and must be made in the document too.
const _: () = assert!(size_of::<MarkerSample>() == 88 && align_of::<MarkerSample>() == 8);
const _: () = assert!(size_of::<StateEstimate>() == 224 && align_of::<StateEstimate>() == 8);
const _: () = assert!(size_of::<Setpoint>() == 240 && align_of::<Setpoint>() == 8);
const _: () = assert!(size_of::<PressureCommand>() == 144 && align_of::<PressureCommand>() == 8);
const _: () = assert!(size_of::<AppliedPressure>() == 152 && align_of::<AppliedPressure>() == 8);
const _: () = assert!(size_of::<RigState>() == 288 && align_of::<RigState>() == 8);
const _: () = assert!(size_of::<LatencySummary>() == 296 && align_of::<LatencySummary>() == 8);
const _: () = assert!(size_of::<LauncherHeartbeat>() == 24 && align_of::<LauncherHeartbeat>() == 8);
const _: () = assert!(size_of::<Goal>() == 64 && align_of::<Goal>() == 8);
const _: () = assert!(size_of::<GoalStatus>() == 80 && align_of::<GoalStatus>() == 8);

/// Parser of `docs/wire-format.md`, shared by the tests that keep the document and the code in
/// agreement.
#[cfg(any(test, feature = "wire-doc"))]
#[doc(hidden)]
pub mod wire_doc {
    /// The wire-format document, as compiled in.
    pub const DOC: &str = include_str!("../../docs/wire-format.md");

    /// One row of a payload's field table.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct DocField {
        pub offset: usize,
        pub name: String,
        pub rust: String,
        pub c: String,
        pub unit: String,
    }

    /// One `### `Type`` section.
    #[derive(Debug, Clone)]
    pub struct DocType {
        pub name: String,
        pub size: usize,
        pub align: usize,
        pub service: String,
        pub fields: Vec<DocField>,
    }

    /// The cells of a Markdown table row, trimmed and without backticks.
    pub fn cells(line: &str) -> Vec<String> {
        let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
        inner
            .split('|')
            .map(|c| c.trim().trim_matches('`').to_string())
            .collect()
    }

    fn number(s: &str, what: &str) -> usize {
        s.trim()
            .parse()
            .unwrap_or_else(|_| panic!("wire-format.md: {what} `{s}` is not a number"))
    }

    /// Every payload section of the document.
    pub fn types() -> Vec<DocType> {
        let mut out: Vec<DocType> = Vec::new();
        let mut lines = DOC.lines().peekable();
        while let Some(line) = lines.next() {
            if let Some(name) = line.strip_prefix("### `") {
                let name = name.trim_end_matches('`').to_string();
                let header = lines
                    .by_ref()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or_else(|| panic!("wire-format.md: `{name}` has no size line"));
                // "size 88, alignment 8, service `softarm/marker`. ..."
                let parts: Vec<&str> = header.splitn(4, ',').collect();
                assert!(parts.len() >= 3, "wire-format.md: bad size line `{header}`");
                let size = number(parts[0].trim().trim_start_matches("size"), "size");
                let align = number(parts[1].trim().trim_start_matches("alignment"), "alignment");
                let service = parts[2]
                    .trim()
                    .trim_start_matches("service")
                    .split('.')
                    .next()
                    .unwrap_or("")
                    .trim()
                    .trim_matches('`')
                    .to_string();
                out.push(DocType {
                    name,
                    size,
                    align,
                    service,
                    fields: Vec::new(),
                });
            } else if let Some(current) = out.last_mut() {
                if line.starts_with("## ") {
                    // A new top-level section ends the payload sections' tables.
                    break;
                }
                let c = cells(line);
                if line.starts_with('|') && c.len() == 6 && c[0].parse::<usize>().is_ok() {
                    current.fields.push(DocField {
                        offset: number(&c[0], "offset"),
                        name: c[1].clone(),
                        rust: c[2].clone(),
                        c: c[3].clone(),
                        unit: c[4].clone(),
                    });
                }
            }
        }
        out
    }

    /// The C spelling of a Rust field type: `[[u64; 4]; 7]` -> `uint64_t[7][4]`.
    pub fn c_type(rust: &str) -> String {
        if let Some(body) = rust.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            let (inner, n) = body
                .rsplit_once("; ")
                .unwrap_or_else(|| panic!("not an array type: {rust}"));
            let inner = c_type(inner);
            let (base, dims) = inner.split_at(inner.find('[').unwrap_or(inner.len()));
            return format!("{base}[{n}]{dims}");
        }
        match rust {
            "u64" => "uint64_t",
            "u32" => "uint32_t",
            "u8" => "uint8_t",
            "f64" => "double",
            other => panic!("no C type for {other}"),
        }
        .to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wire_doc::{DocField, c_type};

    /// A field of a payload as the compiler lays it out.
    struct RsField {
        name: &'static str,
        offset: usize,
        size: usize,
        rust: &'static str,
    }

    fn field_size<T, F>(_: impl Fn(&T) -> &F) -> usize {
        size_of::<F>()
    }

    fn field_type<T, F>(_: impl Fn(&T) -> &F) -> &'static str {
        std::any::type_name::<F>()
    }

    macro_rules! layout {
        ($t:ident: $($f:ident),+ $(,)?) => {
            (
                stringify!($t),
                size_of::<$t>(),
                align_of::<$t>(),
                vec![$(RsField {
                    name: stringify!($f),
                    offset: std::mem::offset_of!($t, $f),
                    size: field_size(|x: &$t| &x.$f),
                    rust: field_type(|x: &$t| &x.$f),
                }),+],
            )
        };
    }

    fn layouts() -> Vec<(&'static str, usize, usize, Vec<RsField>)> {
        vec![
            layout!(MarkerSample: seq, t_ns, frame_seq, t_capture_ns, position_m, velocity_m_s,
                flags, _pad),
            layout!(StateEstimate: seq, t_ns, frame_seq, t_capture_ns, t_camera_publish_ns,
                t_estimator_receive_ns, t_estimator_publish_ns, t_state_ns, tip_position_m,
                tip_velocity_m_s, q, qd, innovation_m, flags, _pad),
            layout!(Setpoint: seq, t_ns, t_setpoint_ns, x_d_m, xd_d_m_s, xdd_d_m_s2, q_ff,
                p_ff_pa, contact_point_m, residual_m, contact, contact_segment, flags, _pad),
            layout!(PressureCommand: seq, t_ns, frame_seq, t_tick_ns, t_capture_ns,
                t_camera_publish_ns, t_estimator_receive_ns, t_estimator_publish_ns,
                t_smc_receive_ns, t_smc_publish_ns, setpoint_seq, pressures_pa, flags, _pad),
            layout!(AppliedPressure: seq, t_ns, command_seq, frame_seq, t_capture_ns,
                t_written_ns, pressures_pa, measured_pa, flags, clamp_count),
            layout!(RigState: seq, t_ns, tip_position_m, tip_velocity_m_s, q, chamber_pa,
                commanded_pa, contact_force_n, flags, _pad),
            layout!(LatencySummary: seq, t_ns, count, stage_ns, missed_deadlines, lost_frames),
            layout!(LauncherHeartbeat: seq, t_ns, launcher_pid, _pad),
            layout!(Goal: seq, t_ns, client_id, target_m, duration_s, max_speed_m_s),
            layout!(GoalStatus: seq, t_ns, client_id, goal_seq, t_start_ns, t_arrival_ns,
                target_m, status, reason),
        ]
    }

    /// The field lists above are complete and the types have no implicit padding: the fields,
    /// in offset order, tile the struct exactly.
    #[test]
    fn payloads_have_no_implicit_padding() {
        for (name, size, align, mut fields) in layouts() {
            assert_eq!(align, 8, "{name}");
            fields.sort_by_key(|f| f.offset);
            let mut end = 0;
            for f in &fields {
                assert_eq!(f.offset, end, "{name}.{}: gap or overlap before it", f.name);
                end = f.offset + f.size;
            }
            assert_eq!(
                end, size,
                "{name}: fields do not fill the struct (missing field?)"
            );
        }
    }

    /// `docs/wire-format.md` lists every payload with its size, alignment and every field's
    /// offset, Rust type and C type, in layout order; and documents nothing else.
    #[test]
    fn wire_format_doc_matches_layouts() {
        let doc = wire_doc::types();
        let rust = layouts();
        for (name, size, align, mut fields) in rust.iter().map(|(n, s, a, f)| {
            let f: Vec<_> = f.iter().map(|f| (f.offset, f.name, f.rust)).collect();
            (*n, *s, *a, f)
        }) {
            fields.sort();
            let d = doc
                .iter()
                .find(|d| d.name == name)
                .unwrap_or_else(|| panic!("wire-format.md does not document `{name}`"));
            assert_eq!((d.size, d.align), (size, align), "{name}: size, alignment");
            assert!(
                d.service.starts_with("softarm/"),
                "{name}: service `{}`",
                d.service
            );
            let want: Vec<DocField> = fields
                .iter()
                .map(|(offset, field, ty)| DocField {
                    offset: *offset,
                    name: field.to_string(),
                    rust: ty.to_string(),
                    c: c_type(ty),
                    unit: String::new(),
                })
                .collect();
            let got: Vec<DocField> = d
                .fields
                .iter()
                .map(|f| {
                    assert!(!f.unit.is_empty(), "{name}.{}: no unit (use -)", f.name);
                    DocField {
                        unit: String::new(),
                        ..f.clone()
                    }
                })
                .collect();
            assert_eq!(got, want, "wire-format.md table of `{name}`");
        }
        for d in &doc {
            assert!(
                rust.iter().any(|(n, ..)| *n == d.name),
                "wire-format.md documents `{}`, which is no payload",
                d.name
            );
        }
        assert_eq!(doc.len(), rust.len());
    }

    #[test]
    fn c_types_are_spelled_like_c() {
        assert_eq!(c_type("u64"), "uint64_t");
        assert_eq!(c_type("[f64; 3]"), "double[3]");
        assert_eq!(c_type("[[u64; 4]; 7]"), "uint64_t[7][4]");
    }

    #[test]
    fn loss_counter_counts_gaps_and_survives_restarts() {
        let mut c = LossCounter::default();
        for s in [5, 6, 9, 10] {
            c.observe(s);
        }
        assert_eq!((c.lost(), c.received(), c.restarts()), (2, 4, 0));
        // Publisher restarted: sequence starts again at 0, no loss counted.
        assert_eq!(c.observe(0), 0);
        assert_eq!(c.observe(2), 1);
        assert_eq!((c.lost(), c.restarts(), c.last()), (3, 1, Some(2)));
    }

    /// A default payload is zero but for its sentinels: no frame and, on `applied`, no command
    /// (a zero there would name frame 0 and the first command).
    #[test]
    fn default_payloads_are_zero_but_for_the_sentinels() {
        let m = MarkerSample::default();
        assert_eq!((m.seq, m.flags, m.position_m), (0, 0, [0.0; 3]));
        assert!(!m.is_valid() && m.velocity().is_none());
        assert_eq!(m.frame_seq, NO_FRAME);
        assert_eq!(StateEstimate::default().frame_seq, NO_FRAME);
        let c = PressureCommand::default();
        assert_eq!(
            (c.frame_seq, c.setpoint_seq, c.t_capture_ns),
            (NO_FRAME, 0, 0)
        );
        let a = AppliedPressure::default();
        assert_eq!((a.command_seq, a.frame_seq), (u64::MAX, u64::MAX));
        assert_eq!(
            (a.seq, a.t_capture_ns, a.flags, a.clamp_count),
            (0, 0, 0, 0)
        );
        let l = LatencySummary::default();
        assert_eq!(l.stage_ns, [[0; 4]; 8]);
    }

    #[test]
    fn marker_constructor_sets_valid_without_velocity() {
        let m = MarkerSample::new(1, 2, 3, 4, [0.1, 0.2, 0.3]);
        assert!(m.is_valid());
        assert!(m.velocity().is_none());
        assert_eq!(m.position(), Vector3::new(0.1, 0.2, 0.3));
    }

    #[test]
    fn latency_stage_rows_round_trip() {
        let mut l = LatencySummary::default();
        for (i, s) in LatencyStage::ALL.into_iter().enumerate() {
            assert_eq!(s.index(), i);
            let p = Percentiles {
                p50_ns: i as u64,
                p99_ns: 10 + i as u64,
                p999_ns: 20 + i as u64,
                max_ns: 30 + i as u64,
            };
            l.set_stage(s, p);
            assert_eq!(l.stage(s), p);
        }
        assert_eq!(l.stage_ns[6], [6, 16, 26, 36]);
    }

    #[test]
    fn command_copies_hop_stamps_of_its_state() {
        let s = StateEstimate {
            frame_seq: 7,
            t_capture_ns: 1,
            t_camera_publish_ns: 2,
            t_estimator_receive_ns: 3,
            t_estimator_publish_ns: 4,
            ..StateEstimate::default()
        };
        let mut c = PressureCommand::default();
        c.trace_from(&s, 5);
        assert_eq!(
            [
                c.frame_seq,
                c.t_capture_ns,
                c.t_camera_publish_ns,
                c.t_estimator_receive_ns,
                c.t_estimator_publish_ns,
                c.t_smc_receive_ns
            ],
            [7, 1, 2, 3, 4, 5]
        );
    }
}
