//! Pressure I/O as a node: pressure commands in, the pressures written to the valves out
//! (reported as `AppliedPressure`).
//!
//! It clamps every command to [p_min, p_max] itself (counting clamps) and writes it through
//! its [`Valves`] (the simulated rig's, or the valve controller on a serial port). The command
//! watch: a command is written if it is finite, fresh (stamped within the timeout of now,
//! neither older nor in the future) and not a safe command of the smc (`FLAG_SAFE`);
//! otherwise, and when no command came for the timeout (a missed deadline), the node writes
//! its safe pressures ([`SafePressure`]: hold the last written command, or a fixed pressure),
//! flagged `FLAG_SAFE_STATE`. Each outage is one watchdog event, logged once with its cause
//! and counted. A valve fault (no reply from the device) also sends it to its safe pressures.
//!
//! Holding with nothing written yet writes nothing (the valves keep what they have); in
//! lockstep, where every command has its answer, that answer is flagged
//! `FLAG_SAFE_STATE | FLAG_HELD`.
//!
//! Bumpless transitions (issue 14). Into the safe state and out of it the written pressures
//! move from the last written ones at the actuator's rate limit `r` (`[actuator]
//! rate_limit_pa_per_s`, the full rate: what the actuator itself can follow), never by more
//! than `r * dt` per write, `dt` the time since the previous write: towards the safe pressures
//! on every write of the outage (the command deadline's, the refused commands'), then, when
//! good commands return, towards each command until one is reached, after which commands are
//! written as they come. Such writes are flagged `FLAG_RAMP`. With `hold` the safe pressures
//! are the last written ones: entering the safe state moves nothing. With a fixed safe
//! pressure `p_s` it is reached `max |p_last - p_s| / r` after the outage began (at most
//! `(p_max - p_min) / r`, 120 ms for the arm's 0-1.2 MPa at 10 MPa/s) plus one write period
//! (the command deadline, 10 ms); a real-time pressure-io that stops finishes its ramp before
//! it exits. The first write of a process (a fixed safe pressure at start) has nothing to ramp
//! from and is written at once.

use std::time::Duration;

use super::watchdog::{self, Cause, Watchdog};
use crate::msg::{AppliedPressure, CHAMBERS, NO_FRAME, PressureCommand, service_names};

/// The command timeout of pressure-io by default: 10 ms (also the largest age of a command
/// written).
pub const DEFAULT_COMMAND_TIMEOUT: Duration = Duration::from_millis(10);

/// The ramp rate of the safe-state transitions of a node built with [`PressureIoNode::new`],
/// Pa/s: the actuator rate limit of `launch/arm.toml` (10 MPa/s). A pipeline's pressure-io
/// takes its run's `[actuator] rate_limit_pa_per_s` ([`PressureIoNode::with_rate_limit`]).
pub const DEFAULT_RATE_LIMIT_PA_PER_S: f64 = 1.0e7;

/// What one write to the valves reports back.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValveReport {
    /// The last measured pressures, Pa (zeros without a measurement).
    pub measured_pa: [f64; CHAMBERS],
    /// The device does not answer.
    pub device_fault: bool,
    /// The device reports that its own fallback is active.
    pub device_fallback: bool,
}

/// The actuators behind pressure-io.
pub trait Valves {
    /// Writes `pressures_pa` at `now_ns` (`safe`: the safe pressures, for a device that shows
    /// it); returns what the device reported.
    fn write(&mut self, pressures_pa: &[f64; CHAMBERS], safe: bool, now_ns: u64) -> ValveReport;

    /// Whether the device is in fault at `now_ns` (then only safe pressures are written).
    fn poll_fault(&mut self, now_ns: u64) -> bool;

    /// Logs the device's counters (at stop); nothing by default.
    fn log_summary(&self) {}
}

/// The simulated valves: publishing the applied pressures is the write (the rig simulation
/// applies them); no measurement, never a fault.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimValves;

impl Valves for SimValves {
    fn write(&mut self, _: &[f64; CHAMBERS], _: bool, _: u64) -> ValveReport {
        ValveReport::default()
    }

    fn poll_fault(&mut self, _: u64) -> bool {
        false
    }
}

/// The safe pressures of pressure-io.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SafePressure {
    /// Hold the last command written (nothing before the first).
    Hold,
    /// This pressure in every chamber, Pa (clamped to the limits).
    Fixed(f64),
}

impl std::str::FromStr for SafePressure {
    type Err = String;

    fn from_str(v: &str) -> std::result::Result<Self, String> {
        if v == "hold" {
            return Ok(SafePressure::Hold);
        }
        v.parse::<f64>()
            .ok()
            .filter(|p| p.is_finite())
            .map(SafePressure::Fixed)
            .ok_or_else(|| format!("must be `hold` or a pressure in Pa, got `{v}`"))
    }
}

/// The pressure-io node (see the module docs).
#[derive(Debug)]
pub struct PressureIoNode<V: Valves> {
    valves: V,
    p_min: f64,
    p_max: f64,
    safe_pressure: SafePressure,
    last_valid: Option<[f64; CHAMBERS]>,
    watch: CommandWatch,
    seq: u64,
    clamps: u64,
    safe: bool,
    /// The ramp rate of the transitions, Pa/s.
    rate_limit_pa_per_s: f64,
    /// The pressures last written and when, ns.
    last_written: Option<([f64; CHAMBERS], u64)>,
    /// The last write was on a ramp (its target not reached).
    ramping: bool,
}

impl<V: Valves> PressureIoNode<V> {
    /// A node writing to `valves` within `[p_min, p_max]`, going to `safe_pressure` after
    /// `command_timeout` without a good command.
    pub fn new(
        valves: V,
        p_min: f64,
        p_max: f64,
        safe_pressure: SafePressure,
        command_timeout: Duration,
    ) -> Self {
        Self {
            valves,
            p_min,
            p_max,
            safe_pressure,
            last_valid: None,
            watch: CommandWatch::new(command_timeout.max(Duration::from_millis(1))),
            seq: 0,
            clamps: 0,
            safe: false,
            rate_limit_pa_per_s: DEFAULT_RATE_LIMIT_PA_PER_S,
            last_written: None,
            ramping: false,
        }
    }

    /// This node with the transitions ramped at `rate_pa_per_s` (the actuator's rate limit).
    ///
    /// # Panics
    /// If the rate is not a positive finite number (the configuration validates it).
    pub fn with_rate_limit(mut self, rate_pa_per_s: f64) -> Self {
        assert!(
            rate_pa_per_s.is_finite() && rate_pa_per_s > 0.0,
            "the ramp rate must be positive and finite, got {rate_pa_per_s}"
        );
        self.rate_limit_pa_per_s = rate_pa_per_s;
        self
    }

    /// The ramp rate of the transitions, Pa/s.
    pub fn rate_limit(&self) -> f64 {
        self.rate_limit_pa_per_s
    }

    /// Whether the last write was on a ramp that has not reached its target (a stopping
    /// process writes the safe pressures until it has).
    pub fn ramping(&self) -> bool {
        self.ramping
    }

    /// `target` as far as the ramp reaches from the last written pressures by `now_ns`
    /// (`r * dt` per chamber), and whether that falls short of it.
    fn slew(&self, target: [f64; CHAMBERS], now_ns: u64) -> ([f64; CHAMBERS], bool) {
        let Some((last, t)) = self.last_written else {
            return (target, false);
        };
        let max_step = self.rate_limit_pa_per_s * now_ns.saturating_sub(t) as f64 * 1e-9;
        let mut out = target;
        let mut short = false;
        for ((o, &want), &from) in out.iter_mut().zip(&target).zip(&last) {
            let d = want - from;
            if d.abs() > max_step {
                *o = from + max_step.copysign(d);
                short = true;
            }
        }
        (out, short)
    }

    /// The command timeout (the deadline a real-time driver attaches to the command
    /// listener).
    pub fn timeout(&self) -> Duration {
        self.watch.timeout()
    }

    /// Start-up (and restart after a crash) in real time: in the safe state, a fixed safe
    /// pressure written at once (`hold` writes nothing: the valves hold what they have).
    pub fn start(&mut self, now_ns: u64) -> Option<AppliedPressure> {
        tracing::info!("starting in the safe state");
        self.safe = true;
        self.go_safe(now_ns)
    }

    /// Takes command `c` received at `now_ns`: the watch judges it; returns what was written
    /// (nothing if the safe pressures are due and there is nothing to hold) and whether the
    /// command itself was written (for the latency statistics).
    pub fn on_command(
        &mut self,
        c: &PressureCommand,
        now_ns: u64,
    ) -> (Option<AppliedPressure>, bool) {
        match self.watch.judge(c, now_ns) {
            Verdict::Write => self.write(c, now_ns),
            Verdict::Safe(_) => (self.go_safe(now_ns), false),
        }
    }

    /// Lockstep: [`PressureIoNode::on_command`] always answering, with a sample flagged
    /// `FLAG_SAFE_STATE | FLAG_HELD` when nothing was written (the rig steps on every tick's
    /// answer and keeps its pressures on this one).
    pub fn on_tick_command(&mut self, c: &PressureCommand, now_ns: u64) -> (AppliedPressure, bool) {
        let (a, written) = self.on_command(c, now_ns);
        let a = a.unwrap_or_else(|| {
            let held = AppliedPressure {
                seq: self.seq,
                t_ns: now_ns,
                t_written_ns: now_ns,
                command_seq: AppliedPressure::NO_COMMAND,
                frame_seq: NO_FRAME,
                flags: AppliedPressure::FLAG_SAFE_STATE | AppliedPressure::FLAG_HELD,
                ..AppliedPressure::default()
            };
            self.seq += 1;
            held
        });
        (a, written)
    }

    /// The command deadline passed at `now_ns` without a command: the safe pressures, if due.
    pub fn on_deadline(&mut self, now_ns: u64) -> Option<AppliedPressure> {
        if self.watch.on_deadline(now_ns) {
            self.go_safe(now_ns)
        } else {
            None
        }
    }

    /// Clamps and writes one command at `now_ns` (the safe pressures instead while the device
    /// is in fault).
    fn write(&mut self, c: &PressureCommand, now_ns: u64) -> (Option<AppliedPressure>, bool) {
        if self.valves.poll_fault(now_ns) {
            return (self.go_safe(now_ns), false);
        }
        let mut target = c.pressures_pa;
        let clamped = clamp(&mut target, self.p_min, self.p_max);
        self.clamps += u64::from(clamped);
        // Out of the safe state (and until a command is reached): ramped.
        let (pressures, short) = if self.safe || self.ramping {
            self.slew(target, now_ns)
        } else {
            (target, false)
        };
        if self.safe {
            tracing::info!("commands written again (ramped from the safe pressures)");
        }
        self.last_valid = Some(pressures);
        self.safe = false;
        self.ramping = short;
        let mut flags = 0;
        if clamped > 0 {
            flags |= AppliedPressure::FLAG_CLAMPED;
        }
        if short {
            flags |= AppliedPressure::FLAG_RAMP;
        }
        let a = self.publish(AppliedPressure {
            seq: self.seq,
            t_ns: now_ns,
            command_seq: c.seq,
            frame_seq: c.frame_seq,
            t_capture_ns: c.t_capture_ns,
            t_written_ns: now_ns,
            pressures_pa: pressures,
            flags,
            clamp_count: clamped,
            ..AppliedPressure::default()
        });
        (Some(a), true)
    }

    /// Writes the safe pressures at `now_ns`, ramped from the last written ones (nothing if
    /// holding and no command was written yet).
    pub fn go_safe(&mut self, now_ns: u64) -> Option<AppliedPressure> {
        let target = match (self.safe_pressure, self.last_valid) {
            (SafePressure::Fixed(p), _) => [p.clamp(self.p_min, self.p_max); CHAMBERS],
            (SafePressure::Hold, Some(last)) => last,
            (SafePressure::Hold, None) => return None,
        };
        if !self.safe {
            tracing::info!(pressures = ?target, "safe pressures written");
        }
        let (pressures, short) = self.slew(target, now_ns);
        self.safe = true;
        self.ramping = short;
        let mut flags = AppliedPressure::FLAG_SAFE_STATE;
        if short {
            flags |= AppliedPressure::FLAG_RAMP;
        }
        Some(self.publish(AppliedPressure {
            seq: self.seq,
            t_ns: now_ns,
            // The safe pressures apply no command and no frame.
            command_seq: AppliedPressure::NO_COMMAND,
            frame_seq: NO_FRAME,
            t_capture_ns: 0,
            t_written_ns: now_ns,
            pressures_pa: pressures,
            flags,
            ..AppliedPressure::default()
        }))
    }

    fn publish(&mut self, mut a: AppliedPressure) -> AppliedPressure {
        let safe = a.flags & AppliedPressure::FLAG_SAFE_STATE != 0;
        let r = self.valves.write(&a.pressures_pa, safe, a.t_written_ns);
        self.last_written = Some((a.pressures_pa, a.t_written_ns));
        a.measured_pa = r.measured_pa;
        if r.device_fault {
            a.flags |= AppliedPressure::FLAG_DEVICE_FAULT;
        }
        if r.device_fallback {
            a.flags |= AppliedPressure::FLAG_DEVICE_FALLBACK;
        }
        self.seq += 1;
        a
    }

    /// The valves.
    pub fn valves(&self) -> &V {
        &self.valves
    }

    /// Logs the node's counters (at stop).
    pub fn log_summary(&self) {
        tracing::info!(
            written = self.seq,
            clamped_chambers = self.clamps,
            watchdog_events = self.watch.events(),
            "pressure-io stopped"
        );
        self.valves.log_summary();
    }
}

/// What to do with a received command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Clamp and write it.
    Write,
    /// Write the safe pressures instead, for this cause.
    Safe(Cause),
}

/// The watch of `softarm/command`.
#[derive(Debug, Clone)]
pub struct CommandWatch {
    dog: Watchdog,
}

impl CommandWatch {
    /// A watch that trips after `timeout` without a good command.
    pub fn new(timeout: Duration) -> Self {
        Self {
            dog: Watchdog::new(service_names::COMMAND, timeout),
        }
    }

    /// The deadline to attach to the command listener.
    pub fn timeout(&self) -> Duration {
        self.dog.timeout()
    }

    /// Judges command `c` received at `now_ns`.
    pub fn judge(&mut self, c: &PressureCommand, now_ns: u64) -> Verdict {
        let max_age = u64::try_from(self.dog.timeout().as_nanos()).unwrap_or(u64::MAX);
        let cause = if let Err(why) = watchdog::check_command(c) {
            Some(Cause::Invalid(why))
        } else if c.flags & PressureCommand::FLAG_SAFE != 0 {
            Some(Cause::Upstream)
        } else if !watchdog::is_fresh(c.t_ns, now_ns, max_age) {
            Some(Cause::Stale)
        } else {
            None
        };
        match cause {
            Some(cause) => {
                self.dog.trip(cause, now_ns);
                Verdict::Safe(cause)
            }
            None => {
                self.dog.feed(now_ns);
                Verdict::Write
            }
        }
    }

    /// The deadline passed without a command at `now_ns`: whether the safe pressures are due
    /// (armed and silent for longer than the timeout).
    pub fn on_deadline(&mut self, now_ns: u64) -> bool {
        self.dog.deadline_missed(now_ns)
    }

    /// Watchdog events so far.
    pub fn events(&self) -> u64 {
        self.dog.events()
    }
}

/// Clamps `pressures` to `[p_min, p_max]` in place (a NaN goes to `p_min`); returns how many
/// chambers changed.
pub fn clamp(pressures: &mut [f64], p_min: f64, p_max: f64) -> u32 {
    let mut clamped = 0;
    for p in pressures {
        // NaN fails both comparisons of `clamp`: it is sent to p_min explicitly.
        let v = if p.is_nan() {
            p_min
        } else {
            p.clamp(p_min, p_max)
        };
        if v.to_bits() != p.to_bits() {
            clamped += 1;
        }
        *p = v;
    }
    clamped
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn command(t_ns: u64, p: f64) -> PressureCommand {
        PressureCommand {
            t_ns,
            pressures_pa: [p; 6],
            ..PressureCommand::default()
        }
    }

    #[test]
    fn fresh_finite_commands_are_written() {
        let mut w = CommandWatch::new(Duration::from_millis(10));
        for k in 0..100 {
            assert_eq!(
                w.judge(&command(k * MS, 2e5), k * MS + 300_000),
                Verdict::Write
            );
        }
        assert_eq!(w.events(), 0);
    }

    #[test]
    fn non_finite_stale_future_and_safe_commands_give_the_safe_state() {
        let mut w = CommandWatch::new(Duration::from_millis(10));
        let now = 1_000 * MS;
        let cases = [
            (
                command(now, f64::NAN),
                Cause::Invalid("non-finite pressure command"),
            ),
            (
                command(now, f64::INFINITY),
                Cause::Invalid("non-finite pressure command"),
            ),
            (command(now - 11 * MS, 2e5), Cause::Stale),
            (command(now + 11 * MS, 2e5), Cause::Stale),
            (command(0, 2e5), Cause::Stale),
            (
                PressureCommand {
                    flags: PressureCommand::FLAG_SAFE,
                    ..command(now, 2e5)
                },
                Cause::Upstream,
            ),
        ];
        for (c, cause) in cases {
            assert_eq!(w.judge(&c, now), Verdict::Safe(cause));
            // Recover, so that each case is its own event.
            assert_eq!(w.judge(&command(now, 2e5), now), Verdict::Write);
        }
        assert_eq!(w.events(), 6);
    }

    #[test]
    fn silence_trips_once_after_the_timeout() {
        let mut w = CommandWatch::new(Duration::from_millis(10));
        assert!(
            !w.on_deadline(50 * MS),
            "not armed before the first command"
        );
        w.judge(&command(100 * MS, 2e5), 100 * MS);
        assert!(w.on_deadline(110 * MS));
        assert!(w.on_deadline(111 * MS));
        assert!(w.on_deadline(130 * MS));
        assert_eq!(w.events(), 1);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100_000))]
        /// Pressure limits are never exceeded: whatever the bits of a command, what is
        /// written lies in [p_min, p_max], and the count says how many chambers changed.
        #[test]
        fn written_pressures_never_exceed_the_limits(bits in any::<[u64; 6]>()) {
            let (p_min, p_max) = (0.0, 1.2e6);
            let mut p = bits.map(f64::from_bits);
            let before = p;
            let n = clamp(&mut p, p_min, p_max);
            prop_assert!(p.iter().all(|x| (p_min..=p_max).contains(x)), "{p:?}");
            let changed = before.iter().zip(&p).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            prop_assert_eq!(n as usize, changed);
        }

        /// Random bit patterns as commands: never a panic, and a command is written only if
        /// every chamber is finite and its stamp fresh.
        #[test]
        fn random_commands_are_written_only_if_finite_and_fresh(
            bits in any::<[u64; 6]>(), t_ns in any::<u64>(), flags in any::<u32>(), now in any::<u64>()
        ) {
            let mut w = CommandWatch::new(Duration::from_millis(10));
            let c = PressureCommand {
                t_ns,
                flags,
                pressures_pa: bits.map(f64::from_bits),
                ..PressureCommand::default()
            };
            if w.judge(&c, now) == Verdict::Write {
                prop_assert!(c.pressures_pa.iter().all(|p| p.is_finite()));
                prop_assert!(now.abs_diff(t_ns) <= 10 * MS);
                prop_assert_eq!(flags & PressureCommand::FLAG_SAFE, 0);
            }
        }
    }
}

#[cfg(test)]
mod node_tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn node(safe: SafePressure) -> PressureIoNode<SimValves> {
        PressureIoNode::new(SimValves, 0.0, 1.2e6, safe, DEFAULT_COMMAND_TIMEOUT)
    }

    fn command(seq: u64, t_ns: u64, p: f64, flags: u32) -> PressureCommand {
        PressureCommand {
            seq,
            t_ns,
            t_tick_ns: t_ns,
            pressures_pa: [p; CHAMBERS],
            flags,
            ..PressureCommand::default()
        }
    }

    /// A safe command of the smc after good ones: the last written pressures are held, flagged
    /// safe; a clamped command is written within the limits; holding before any write
    /// writes nothing (flagged held in lockstep).
    #[test]
    fn safe_commands_hold_the_last_written_pressures() {
        let mut n = node(SafePressure::Hold);
        let (a, written) = n.on_tick_command(&command(0, 0, 2e5, PressureCommand::FLAG_SAFE), 0);
        assert!(!written && !a.was_written());
        assert_ne!(a.flags & AppliedPressure::FLAG_SAFE_STATE, 0);
        let (a, written) = n.on_tick_command(&command(1, MS, 3e6, 0), MS);
        assert!(written && a.was_written());
        assert_eq!(a.pressures_pa, [1.2e6; CHAMBERS]);
        assert_eq!(a.clamp_count, 6);
        let (a, _) = n.on_tick_command(&command(2, 2 * MS, 2e5, 0), 2 * MS);
        assert_eq!(a.pressures_pa, [2e5; CHAMBERS]);
        let (a, written) =
            n.on_tick_command(&command(3, 3 * MS, 9e5, PressureCommand::FLAG_SAFE), 3 * MS);
        assert!(!written);
        assert_eq!(a.pressures_pa, [2e5; CHAMBERS], "held");
        assert_ne!(a.flags & AppliedPressure::FLAG_SAFE_STATE, 0);
        assert_eq!(a.seq, 3, "one sample per command");
        // Silence after the last good command: the deadline writes the safe pressures.
        assert!(n.on_deadline(20 * MS).is_some());
    }

    /// A client tells a safe-state sample from the one applying the smc's first command (seq
    /// 0, frame 0) by its `command_seq` and `frame_seq`: the sentinels, never 0.
    #[test]
    fn safe_state_samples_carry_the_no_command_and_no_frame_sentinels() {
        let mut n = node(SafePressure::Fixed(1e5));
        let start = n.start(0).expect("a fixed safe pressure is written");
        let mut first = command(0, MS, 2e5, 0);
        first.frame_seq = 0;
        let (a, written) = n.on_tick_command(&first, MS);
        assert!(written);
        assert_eq!((a.command_seq, a.frame_seq), (0, 0), "the first command");
        let (safe, _) =
            n.on_tick_command(&command(1, 2 * MS, 2e5, PressureCommand::FLAG_SAFE), 2 * MS);
        let silent = n
            .on_deadline(40 * MS)
            .expect("the safe pressures after silence");
        let mut held = node(SafePressure::Hold);
        let (nothing, _) = held.on_tick_command(&command(0, 0, 2e5, PressureCommand::FLAG_SAFE), 0);
        for s in [start, safe, silent, nothing] {
            assert_ne!(s.flags & AppliedPressure::FLAG_SAFE_STATE, 0);
            assert_eq!(s.command_seq, u64::MAX, "{s:?}");
            assert_eq!(s.frame_seq, u64::MAX, "{s:?}");
            assert_eq!(s.t_capture_ns, 0, "{s:?}");
        }
    }

    #[test]
    fn a_fixed_safe_pressure_is_written_at_start() {
        let mut n = node(SafePressure::Fixed(2e6));
        let a = n.start(0).expect("written");
        assert_eq!(a.pressures_pa, [1.2e6; CHAMBERS], "clamped to the limits");
        assert!(node(SafePressure::Hold).start(0).is_none());
        assert_eq!("hold".parse::<SafePressure>(), Ok(SafePressure::Hold));
        assert_eq!("1e5".parse::<SafePressure>(), Ok(SafePressure::Fixed(1e5)));
        assert!("nan".parse::<SafePressure>().is_err());
    }
}

#[cfg(test)]
mod bumpless_tests {
    use super::*;

    const MS: u64 = 1_000_000;
    /// The arm's actuator rate limit (launch/arm.toml), Pa/s.
    const RATE: f64 = 1.0e7;

    fn command(seq: u64, t_ns: u64, p: [f64; CHAMBERS]) -> PressureCommand {
        PressureCommand {
            seq,
            t_ns,
            t_tick_ns: t_ns,
            pressures_pa: p,
            ..PressureCommand::default()
        }
    }

    /// Records every write and checks the rate law between consecutive ones: no chamber moves
    /// by more than `RATE * dt` (plus rounding) unless `free` (a good command in normal
    /// operation, which the node writes as it comes).
    #[derive(Default)]
    struct Writes {
        last: Option<([f64; CHAMBERS], u64)>,
        worst_rate: f64,
    }

    impl Writes {
        fn take(&mut self, a: &AppliedPressure, free: bool) {
            if let Some((p, t)) = self.last {
                let dt = (a.t_written_ns - t) as f64 * 1e-9;
                for (x, y) in a.pressures_pa.iter().zip(&p) {
                    let step = (x - y).abs();
                    if !free {
                        assert!(
                            step <= RATE * dt * (1.0 + 1e-12) + 1e-6,
                            "step {step} Pa in {dt} s at {} ns (flags {:#x})",
                            a.t_written_ns,
                            a.flags
                        );
                        if dt > 0.0 {
                            self.worst_rate = self.worst_rate.max(step / dt);
                        }
                    }
                }
            }
            self.last = Some((a.pressures_pa, a.t_written_ns));
        }
    }

    /// Issue 14, "bumpless": a 1 kHz command stream at 0.6 MPa, an outage (the command
    /// deadline every 10 ms, as the real-time driver fires it; refused stale and safe commands
    /// at 1 kHz in between), then good commands at 1.0 MPa again. Every write of the outage and
    /// the recovery moves at most `rate_limit * dt` from the one before; the fixed safe
    /// pressure (0.1 MPa) is reached within (0.6 - 0.1) MPa / 10 MPa/s = 50 ms plus one
    /// deadline period; the commands are reached within (1.0 - 0.1) / 10 = 90 ms plus one
    /// command period, and are then written as they come.
    #[test]
    fn safe_state_transitions_are_rate_limited_and_reach_their_targets() {
        let mut n = PressureIoNode::new(
            SimValves,
            0.0,
            1.2e6,
            SafePressure::Fixed(1e5),
            DEFAULT_COMMAND_TIMEOUT,
        )
        .with_rate_limit(RATE);
        let mut w = Writes::default();
        let mut seq = 0;
        // Normal operation: a step of the commands is written as it comes.
        for k in 0..100 {
            let p = if k < 50 { 2e5 } else { 6e5 };
            let (a, written) = n.on_command(&command(seq, k * MS, [p; CHAMBERS]), k * MS);
            seq += 1;
            let a = a.expect("written");
            assert!(written && a.flags == 0, "{:#x}", a.flags);
            w.take(&a, true);
        }
        assert_eq!(w.last.map(|l| l.0), Some([6e5; CHAMBERS]));
        // The outage begins after the command of 99 ms: deadlines every 10 ms from 109 ms,
        // with a stale and a safe command of the smc between them.
        let outage_start = 99 * MS;
        let mut safe_reached = None;
        for j in 0..30u64 {
            let t = 109 * MS + j * 10 * MS;
            let a = n
                .on_deadline(t)
                .expect("the deadline writes the safe pressures");
            assert_ne!(a.flags & AppliedPressure::FLAG_SAFE_STATE, 0);
            w.take(&a, false);
            if a.pressures_pa == [1e5; CHAMBERS] && safe_reached.is_none() {
                assert_eq!(a.flags & AppliedPressure::FLAG_RAMP, 0);
                safe_reached = Some(t);
            } else if safe_reached.is_none() {
                assert_ne!(a.flags & AppliedPressure::FLAG_RAMP, 0, "a ramp is flagged");
            }
            let stale = command(seq, t + MS - 50 * MS, [9e5; CHAMBERS]);
            let (a, written) = n.on_command(&stale, t + MS);
            seq += 1;
            assert!(!written);
            w.take(&a.expect("safe write"), false);
            let safe = PressureCommand {
                flags: PressureCommand::FLAG_SAFE,
                ..command(seq, t + 2 * MS, [9e5; CHAMBERS])
            };
            let (a, written) = n.on_command(&safe, t + 2 * MS);
            seq += 1;
            assert!(!written);
            w.take(&a.expect("safe write"), false);
        }
        let reached = safe_reached.expect("the safe pressures are reached");
        assert!(
            reached - outage_start <= 50 * MS + DEFAULT_COMMAND_TIMEOUT.as_nanos() as u64,
            "safe after {} ms",
            (reached - outage_start) / MS
        );
        // Recovery: good commands at 1 kHz, 1.0 MPa, ramped up from the safe pressures.
        let back = 409 * MS;
        let mut caught_up = None;
        for k in 0..200u64 {
            let t = back + k * MS;
            let (a, written) = n.on_command(&command(seq, t, [1e6; CHAMBERS]), t);
            seq += 1;
            let a = a.expect("written");
            assert!(written);
            assert_eq!(a.flags & AppliedPressure::FLAG_SAFE_STATE, 0);
            let free = caught_up.is_some();
            w.take(&a, free);
            if a.pressures_pa == [1e6; CHAMBERS] {
                assert_eq!(a.flags & AppliedPressure::FLAG_RAMP, 0);
                caught_up.get_or_insert(t);
            } else {
                assert!(
                    caught_up.is_none(),
                    "once reached, commands are written as they come"
                );
                assert_ne!(a.flags & AppliedPressure::FLAG_RAMP, 0);
            }
        }
        let caught_up = caught_up.expect("the commands are reached");
        assert!(
            caught_up - back <= 91 * MS,
            "commands reached after {} ms",
            (caught_up - back) / MS
        );
        // The ramps run at the rate limit, not slower.
        assert!(w.worst_rate > 0.99 * RATE, "{}", w.worst_rate);
        // After the ramp, a step of the commands is written at once again.
        let t = back + 200 * MS;
        let (a, _) = n.on_command(&command(seq, t, [3e5; CHAMBERS]), t);
        assert_eq!(a.expect("written").pressures_pa, [3e5; CHAMBERS]);
    }

    /// With `hold` the outage moves nothing (the safe pressures are the last written ones),
    /// and the recovery to a command far from them is ramped; an outage in the middle of the
    /// recovery ramp holds where the ramp was.
    #[test]
    fn hold_moves_nothing_and_the_recovery_is_ramped() {
        let mut n = PressureIoNode::new(
            SimValves,
            0.0,
            1.2e6,
            SafePressure::Hold,
            DEFAULT_COMMAND_TIMEOUT,
        )
        .with_rate_limit(RATE);
        let mut w = Writes::default();
        let (a, _) = n.on_command(&command(0, 0, [8e5; CHAMBERS]), 0);
        w.take(&a.expect("written"), true);
        for t in [11 * MS, 21 * MS, 31 * MS] {
            let a = n.on_deadline(t).expect("held");
            assert_eq!(a.pressures_pa, [8e5; CHAMBERS]);
            assert_eq!(a.flags, AppliedPressure::FLAG_SAFE_STATE);
            w.take(&a, false);
        }
        // Back, to 0.2 MPa: five commands a millisecond apart, ramped 10 kPa each (the first
        // 1 ms after the last hold), then an outage again.
        for k in 0..5u64 {
            let t = 32 * MS + k * MS;
            let (a, _) = n.on_command(&command(1 + k, t, [2e5; CHAMBERS]), t);
            w.take(&a.expect("written"), false);
        }
        let ramped = w.last.expect("writes").0;
        assert!(
            ramped.iter().all(|p| (*p - 7.5e5).abs() < 1.0),
            "{ramped:?}"
        );
        let a = n.on_deadline(50 * MS).expect("held");
        assert_eq!(a.pressures_pa, ramped, "holds where the ramp was");
        w.take(&a, false);
    }

    /// A stopping process finishes the ramp: `go_safe` again and again reaches the fixed
    /// safe pressure, at the rate limit, and then reports no ramp.
    #[test]
    fn repeated_go_safe_finishes_the_ramp() {
        let mut n = PressureIoNode::new(
            SimValves,
            0.0,
            1.2e6,
            SafePressure::Fixed(0.0),
            DEFAULT_COMMAND_TIMEOUT,
        )
        .with_rate_limit(RATE);
        let mut w = Writes::default();
        let (a, _) = n.on_command(&command(0, 0, [1.2e6; CHAMBERS]), 0);
        w.take(&a.expect("written"), true);
        let mut t = 0;
        while {
            t += MS;
            let a = n.go_safe(t).expect("fixed");
            w.take(&a, false);
            n.ramping()
        } {}
        assert_eq!(w.last.map(|l| l.0), Some([0.0; CHAMBERS]));
        assert_eq!(t, 120 * MS, "1.2 MPa at 10 MPa/s");
    }
}
