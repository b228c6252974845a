//! Input watchdogs of the pipeline's consumers (in real time and in simulated time alike) and the checks of the samples
//! a stage takes from shared memory before it computes with them.
//!
//! A [`Watchdog`] watches one input stream with a deadline: the process waits on the stream
//! with [`Watchdog::timeout`] as its deadline (an alarm after the last sample on the critical
//! path, `pipeline::alarm`; a WaitSet's `attach_deadline` elsewhere), feeds the watchdog
//! every good sample ([`Watchdog::feed`]) and checks it at every wake-up ([`Watchdog::check`]:
//! samples that arrive but are not good do not feed it, so a stream of bad samples trips it as
//! silence does). A trip is one *event*: logged once at WARN with its cause, counted, and ended
//! by the next good sample (logged once at INFO). The process decides what its safe state is:
//!
//! | process | input | on a trip |
//! |---|---|---|
//! | estimator | `softarm/marker` (frames passing [`crate::estimate::guard`]) | publishes its last estimate flagged stale, not extrapolated |
//! | smc | `softarm/state` (fresh, finite estimates) | publishes safe commands (`FLAG_SAFE`) |
//! | pressure-io | `softarm/command` (fresh, finite, not `FLAG_SAFE`) | writes its safe pressures (`FLAG_SAFE_STATE`) |
//!
//! A watchdog is armed by the first good sample: a stage waiting for its upstream to start is
//! not in a fault.

use std::fmt;
use std::time::Duration;

use crate::msg::{PressureCommand, Setpoint, StateEstimate};

/// Why a watchdog tripped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cause {
    /// No good sample for longer than the timeout.
    Silent {
        /// Time since the last good sample, ns.
        since_ns: u64,
    },
    /// Samples arrive but are stale (flagged by the upstream, or stamped too long ago or in
    /// the future).
    Stale,
    /// A sample failed its check (non-finite or out of range); the reason.
    Invalid(&'static str),
    /// The upstream itself reports it is in a safe state.
    Upstream,
}

impl fmt::Display for Cause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cause::Silent { since_ns } => {
                write!(f, "no input for {:.1} ms", *since_ns as f64 * 1e-6)
            }
            Cause::Stale => write!(f, "stale input"),
            Cause::Invalid(why) => write!(f, "invalid input: {why}"),
            Cause::Upstream => write!(f, "the upstream is in its safe state"),
        }
    }
}

/// The deadline watch of one input stream.
#[derive(Debug, Clone)]
pub struct Watchdog {
    input: &'static str,
    timeout_ns: u64,
    last_good_ns: Option<u64>,
    tripped: Option<(Cause, u64)>,
    events: u64,
}

impl Watchdog {
    /// A watchdog of the stream `input` (a service name, for the log) that trips when no good
    /// sample came for `timeout`.
    pub fn new(input: &'static str, timeout: Duration) -> Self {
        Self {
            input,
            timeout_ns: u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX).max(1),
            last_good_ns: None,
            tripped: None,
            events: 0,
        }
    }

    /// The timeout (for the WaitSet deadline).
    pub fn timeout(&self) -> Duration {
        Duration::from_nanos(self.timeout_ns)
    }

    /// A good sample arrived at `now_ns`: arms the watchdog and ends a trip (logged once).
    /// Returns true if this ended a trip.
    pub fn feed(&mut self, now_ns: u64) -> bool {
        self.last_good_ns = Some(now_ns);
        match self.tripped.take() {
            Some((cause, since)) => {
                tracing::info!(
                    input = self.input,
                    %cause,
                    lasted_ms = now_ns.saturating_sub(since) as f64 * 1e-6,
                    "watchdog: input recovered"
                );
                true
            }
            None => false,
        }
    }

    /// Checks the deadline at `now_ns`; trips on silence if armed. Returns whether tripped.
    pub fn check(&mut self, now_ns: u64) -> bool {
        if let Some(last) = self.last_good_ns {
            let since_ns = now_ns.saturating_sub(last);
            if since_ns > self.timeout_ns {
                self.trip(Cause::Silent { since_ns }, now_ns);
            }
        }
        self.is_tripped()
    }

    /// The WaitSet reports that the deadline passed without a sample at `now_ns`: trips on
    /// silence if armed (the WaitSet measured the silence; the stamps of the last good sample
    /// may lag its notification by a few microseconds). Returns whether tripped.
    pub fn deadline_missed(&mut self, now_ns: u64) -> bool {
        if let Some(last) = self.last_good_ns {
            let since_ns = now_ns.saturating_sub(last);
            self.trip(Cause::Silent { since_ns }, now_ns);
        }
        self.is_tripped()
    }

    /// Trips for `cause` at `now_ns`. A new event is logged once at WARN and counted (returns
    /// true); a trip while tripped is the same event (returns false).
    pub fn trip(&mut self, cause: Cause, now_ns: u64) -> bool {
        if self.tripped.is_some() {
            return false;
        }
        self.events += 1;
        self.tripped = Some((cause, now_ns));
        tracing::warn!(
            input = self.input,
            %cause,
            events = self.events,
            "watchdog: safe state"
        );
        true
    }

    /// Whether the watchdog is tripped (the process is in its safe state).
    pub fn is_tripped(&self) -> bool {
        self.tripped.is_some()
    }

    /// The cause of the current trip.
    pub fn cause(&self) -> Option<Cause> {
        self.tripped.map(|(c, _)| c)
    }

    /// Whether a good sample has arrived yet.
    pub fn is_armed(&self) -> bool {
        self.last_good_ns.is_some()
    }

    /// Events (trips) so far.
    pub fn events(&self) -> u64 {
        self.events
    }
}

/// Consecutive lost camera frames the frame watchdog rides through ([`Timeouts::for_rates`]).
pub const LOST_FRAMES_TOLERATED: u32 = 3;

/// Margin for a late frame in the frame timeout, in frame periods ([`Timeouts::for_rates`]).
pub const FRAME_LATENESS_PERIODS: f64 = 0.5;

/// The smc's state timeout beyond the frame timeout, in control periods
/// ([`Timeouts::for_rates`]).
pub const STATE_MARGIN_TICKS: u32 = 2;

/// pressure-io's command timeout, in control periods ([`Timeouts::for_rates`]).
pub const COMMAND_TIMEOUT_TICKS: u32 = 10;

/// The shortest frame timeout, in control periods: a frame is seen at a control tick at the
/// earliest (in lockstep exactly there).
pub const MIN_FRAME_TIMEOUT_TICKS: u32 = 3;

/// The watchdog timeouts of the critical path, derived from the configured camera rate
/// (`[camera] rate_hz`) and the control rate (`rate_hz` of the controller settings). The
/// in-process simulation ([`crate::sim::run`]) and the processes
/// (`softarm::pipeline::RunSetup::timeouts`) take them from [`Timeouts::for_rates`] alike, so
/// the two stay sample for sample the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    /// The estimator's frame timeout: no good frame for this long and its estimate is stale.
    pub frame: Duration,
    /// The smc's state timeout: no usable estimate for this long and it sends safe commands.
    pub state: Duration,
    /// pressure-io's command timeout (also the largest age of a command written).
    pub command: Duration,
}

impl Timeouts {
    /// The timeouts for a camera at `camera_rate_hz` (frame period `T_f = 1 / camera_rate_hz`)
    /// and a control loop at `control_rate_hz` (period `T_c`):
    ///
    /// - frame: `(LOST_FRAMES_TOLERATED + 1 + FRAME_LATENESS_PERIODS) T_f` = 4.5 `T_f`, at
    ///   least `MIN_FRAME_TIMEOUT_TICKS T_c`. Three frames lost in a row leave a gap of
    ///   4 `T_f` between good frames, which passes, with half a period to spare for a late
    ///   frame; a fourth lost frame, or a camera silent for longer, trips. A frame lost now and
    ///   then (the sweep's 2 %: four in a row about once in 6 10^6 frames) is no outage, a
    ///   camera that stopped is one after 4.5 periods: 75 ms at 60 Hz, 37.5 ms at 120 Hz,
    ///   18.75 ms at 240 Hz.
    /// - state: frame + `STATE_MARGIN_TICKS T_c`. In real time the estimator publishes on
    ///   frames only (and its stale estimates at its own deadline), so the smc must wait longer
    ///   than the estimator: a silent camera then reaches the smc as the estimator's stale
    ///   estimate, and the smc's own deadline catches a dead estimator.
    /// - command: `COMMAND_TIMEOUT_TICKS T_c` (10 ms at 1 kHz): the smc commands at every
    ///   control tick whatever the camera does.
    ///
    /// Each is rounded to whole microseconds (the same value on every machine). Rates must be
    /// finite and > 0 (the configuration's validation guarantees it).
    ///
    /// ```
    /// # use std::time::Duration;
    /// # use softarm_core::node::watchdog::Timeouts;
    /// let t = Timeouts::for_rates(120.0, 1000.0);
    /// assert_eq!(t.frame, Duration::from_micros(37_500));
    /// assert_eq!(t.state, Duration::from_micros(39_500));
    /// assert_eq!(t.command, Duration::from_millis(10));
    /// ```
    pub fn for_rates(camera_rate_hz: f64, control_rate_hz: f64) -> Self {
        assert!(
            camera_rate_hz.is_finite() && camera_rate_hz > 0.0,
            "camera rate must be finite and > 0, got {camera_rate_hz}"
        );
        assert!(
            control_rate_hz.is_finite() && control_rate_hz > 0.0,
            "control rate must be finite and > 0, got {control_rate_hz}"
        );
        let micros = |s: f64| Duration::from_micros((s * 1e6).round().max(1.0) as u64);
        let tick_s = 1.0 / control_rate_hz;
        let frame_s = ((f64::from(LOST_FRAMES_TOLERATED) + 1.0 + FRAME_LATENESS_PERIODS)
            / camera_rate_hz)
            .max(f64::from(MIN_FRAME_TIMEOUT_TICKS) * tick_s);
        Self {
            frame: micros(frame_s),
            state: micros(frame_s + f64::from(STATE_MARGIN_TICKS) * tick_s),
            command: micros(f64::from(COMMAND_TIMEOUT_TICKS) * tick_s),
        }
    }

    /// The timeouts of a run: the configured camera rate of `params` (the controller's side,
    /// `[camera] rate_hz`) and the control rate of `control`.
    pub fn of(params: &crate::config::Params, control: &crate::control::ControlConfig) -> Self {
        Self::for_rates(params.camera.rate_hz, control.rate_hz)
    }
}

/// Whether a sample stamped `t_ns` is fresh at `now_ns`: not older than `max_age_ns` and not
/// more than `max_age_ns` in the future (a clock from another run, or corruption).
pub fn is_fresh(t_ns: u64, now_ns: u64, max_age_ns: u64) -> bool {
    now_ns.saturating_sub(t_ns) <= max_age_ns && t_ns.saturating_sub(now_ns) <= max_age_ns
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Largest plausible tip coordinate, m: far beyond any arm of this project (the arm is
/// ~0.5 m), and small enough that the controller's arithmetic on it stays finite.
pub const MAX_TIP_COORD_M: f64 = 100.0;
/// Largest plausible tip speed, m/s.
pub const MAX_TIP_SPEED_M_S: f64 = 1.0e3;

/// Checks a state estimate before the smc computes with it: the tip position and velocity
/// must be finite and plausible.
pub fn check_state(s: &StateEstimate) -> Result<(), &'static str> {
    if !all_finite(&s.tip_position_m) || !all_finite(&s.tip_velocity_m_s) {
        return Err("non-finite tip state");
    }
    if s.tip_position_m.iter().any(|x| x.abs() > MAX_TIP_COORD_M)
        || s.tip_velocity_m_s
            .iter()
            .any(|x| x.abs() > MAX_TIP_SPEED_M_S)
    {
        return Err("tip state out of range");
    }
    Ok(())
}

/// Checks a setpoint before the smc uses it: every number it computes with must be finite and
/// the desired tip plausible (a bad setpoint is dropped and counted; the smc keeps the
/// previous one).
pub fn check_setpoint(sp: &Setpoint) -> Result<(), &'static str> {
    let finite = all_finite(&sp.x_d_m)
        && all_finite(&sp.xd_d_m_s)
        && all_finite(&sp.xdd_d_m_s2)
        && all_finite(&sp.q_ff)
        && all_finite(&sp.p_ff_pa);
    if !finite {
        return Err("non-finite setpoint");
    }
    if sp.x_d_m.iter().any(|x| x.abs() > MAX_TIP_COORD_M)
        || sp.xd_d_m_s.iter().any(|x| x.abs() > MAX_TIP_SPEED_M_S)
    {
        return Err("setpoint out of range");
    }
    Ok(())
}

/// Checks a pressure command before pressure-io writes it: every chamber finite (a command
/// with a NaN or an infinity is refused whole: the controller that made it is broken).
pub fn check_command(c: &PressureCommand) -> Result<(), &'static str> {
    if all_finite(&c.pressures_pa) {
        Ok(())
    } else {
        Err("non-finite pressure command")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    /// Not armed before the first good sample: a stage waiting for its upstream is no fault.
    #[test]
    fn silence_before_the_first_sample_is_no_event() {
        let mut w = Watchdog::new("softarm/x", Duration::from_millis(10));
        assert!(!w.check(1_000 * MS));
        assert_eq!(w.events(), 0);
        assert!(!w.is_armed());
    }

    /// One event per outage, however often it is checked; recovery ends it; a new outage is a
    /// new event.
    #[test]
    fn each_outage_is_one_event() {
        let mut w = Watchdog::new("softarm/x", Duration::from_millis(10));
        w.feed(0);
        assert!(!w.check(10 * MS), "exactly at the deadline is not late");
        for t in 11..200 {
            assert!(w.check(t * MS));
        }
        assert_eq!(w.events(), 1);
        assert_eq!(w.cause(), Some(Cause::Silent { since_ns: 11 * MS }));
        assert!(w.feed(200 * MS));
        assert!(!w.is_tripped());
        assert!(!w.check(205 * MS));
        assert!(w.check(300 * MS));
        assert_eq!(w.events(), 2);
        // A missed WaitSet deadline trips even if the stamps say just under the timeout.
        assert!(w.feed(301 * MS));
        assert!(w.deadline_missed(310 * MS));
        assert_eq!(w.events(), 3);
        assert!(w.feed(320 * MS));
        // A further cause during a trip is the same event.
        assert!(w.deadline_missed(321 * MS));
        assert!(!w.trip(Cause::Stale, 322 * MS));
        assert_eq!(w.events(), 4);
    }

    #[test]
    fn freshness_refuses_old_and_future_stamps() {
        assert!(is_fresh(100 * MS, 105 * MS, 10 * MS));
        assert!(!is_fresh(100 * MS, 111 * MS, 10 * MS));
        assert!(!is_fresh(200 * MS, 105 * MS, 10 * MS));
        assert!(is_fresh(0, 0, 0));
        assert!(!is_fresh(u64::MAX, 0, 10 * MS));
    }

    #[test]
    fn non_finite_samples_are_refused() {
        let mut s = StateEstimate::default();
        assert!(check_state(&s).is_ok());
        s.tip_velocity_m_s[1] = f64::NAN;
        assert_eq!(check_state(&s), Err("non-finite tip state"));
        s.tip_velocity_m_s[1] = 0.0;
        s.tip_position_m[0] = 1e6;
        assert_eq!(check_state(&s), Err("tip state out of range"));
        let mut sp = Setpoint::default();
        assert!(check_setpoint(&sp).is_ok());
        sp.p_ff_pa[5] = f64::INFINITY;
        assert_eq!(check_setpoint(&sp), Err("non-finite setpoint"));
        let mut c = PressureCommand::default();
        assert!(check_command(&c).is_ok());
        c.pressures_pa[2] = f64::NEG_INFINITY;
        assert!(check_command(&c).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2_000))]
        /// Whatever the feed/check/trip sequence, the event count equals the number of
        /// transitions into the tripped state.
        #[test]
        fn events_count_transitions(ops in proptest::collection::vec((0u8..3, 0u64..50), 1..200)) {
            let mut w = Watchdog::new("softarm/x", Duration::from_millis(10));
            let (mut t, mut transitions, mut was) = (0u64, 0u64, false);
            for (op, dt) in ops {
                t += dt * MS;
                match op {
                    0 => { w.feed(t); }
                    1 => { w.check(t); }
                    _ => { w.trip(Cause::Stale, t); }
                }
                if w.is_tripped() && !was { transitions += 1; }
                was = w.is_tripped();
            }
            prop_assert_eq!(w.events(), transitions);
        }
    }
}
