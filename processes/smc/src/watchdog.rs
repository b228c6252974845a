//! The state watchdog of the smc (real time; see `softarm::pipeline::watchdog`): which
//! estimates the controller may use, and the safe command it sends when they stop.
//!
//! An estimate is used if it is finite and plausible (`check_state`) and, once the smc has had
//! a fresh estimate, not flagged stale by the estimator (before the first frame the estimator
//! publishes the start pose flagged stale, and the smc holds the arm with it). The watchdog
//! trips on a stale or invalid estimate and when none came for the timeout (the WaitSet
//! deadline); while tripped, the smc publishes a safe command (`FLAG_SAFE`, the setpoint's
//! feedforward pressures for information) at every control tick instead of its law, and
//! pressure-io goes to its safe pressures. The next fresh estimate ends the trip. Setpoints
//! that fail `check_setpoint` are dropped and counted.

use std::time::Duration;

use softarm::msg::{CHAMBERS, PressureCommand, Setpoint, StateEstimate};
use softarm::pipeline::watchdog::{self, Cause, Watchdog};

/// The watch of `softarm/state` and the setpoint check.
#[derive(Debug, Clone)]
pub struct StateWatch {
    dog: Watchdog,
    fresh_seen: bool,
    bad_setpoints: u64,
}

impl StateWatch {
    /// A watch that trips after `timeout` without a usable estimate.
    pub fn new(timeout: Duration) -> Self {
        Self {
            dog: Watchdog::new("softarm/state", timeout),
            fresh_seen: false,
            bad_setpoints: 0,
        }
    }

    /// The deadline to attach to the state listener.
    pub fn timeout(&self) -> Duration {
        self.dog.timeout()
    }

    /// Judges estimate `s` received at `now_ns`: whether the controller may use it.
    pub fn judge(&mut self, s: &StateEstimate, now_ns: u64) -> bool {
        if let Err(why) = watchdog::check_state(s) {
            self.dog.trip(Cause::Invalid(why), now_ns);
            return false;
        }
        if s.is_stale() {
            if self.fresh_seen {
                self.dog.trip(Cause::Stale, now_ns);
                return false;
            }
            // The start pose before the first frame: usable, but it arms nothing.
            return true;
        }
        self.fresh_seen = true;
        self.dog.feed(now_ns);
        true
    }

    /// The state deadline passed at `now_ns`; returns whether the smc is in its safe state.
    pub fn on_deadline(&mut self, now_ns: u64) -> bool {
        self.dog.deadline_missed(now_ns)
    }

    /// Whether the smc must send safe commands.
    pub fn is_tripped(&self) -> bool {
        self.dog.is_tripped()
    }

    /// Whether setpoint `sp` may be used (a bad one is counted).
    pub fn setpoint_ok(&mut self, sp: &Setpoint) -> bool {
        match watchdog::check_setpoint(sp) {
            Ok(()) => true,
            Err(why) => {
                self.bad_setpoints += 1;
                if self.bad_setpoints == 1 {
                    tracing::warn!(why, "setpoint dropped (further ones are counted)");
                }
                false
            }
        }
    }

    /// Watchdog events so far.
    pub fn events(&self) -> u64 {
        self.dog.events()
    }

    /// Setpoints dropped so far.
    pub fn bad_setpoints(&self) -> u64 {
        self.bad_setpoints
    }
}

/// The safe command number `seq` at `now_ns`: flagged `FLAG_SAFE`, carrying the setpoint's
/// feedforward pressures (for information: pressure-io writes its own safe pressures).
pub fn safe_command(seq: u64, now_ns: u64, sp: Option<&Setpoint>) -> PressureCommand {
    PressureCommand {
        seq,
        t_ns: now_ns,
        t_tick_ns: now_ns,
        t_smc_publish_ns: now_ns,
        setpoint_seq: sp.map_or(0, |s| s.seq),
        pressures_pa: sp.map_or([0.0; CHAMBERS], |s| s.p_ff_pa),
        flags: PressureCommand::FLAG_SAFE,
        ..PressureCommand::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn state(flags: u32) -> StateEstimate {
        StateEstimate {
            tip_position_m: [0.0, 0.0, 0.5],
            flags,
            ..StateEstimate::default()
        }
    }

    #[test]
    fn the_stale_start_pose_is_used_until_the_first_fresh_estimate() {
        let mut w = StateWatch::new(Duration::from_millis(15));
        assert!(w.judge(&state(StateEstimate::FLAG_STALE), 0));
        assert!(
            !w.on_deadline(100 * MS),
            "no event before the first fresh estimate"
        );
        assert!(w.judge(&state(0), 100 * MS));
        assert!(!w.judge(&state(StateEstimate::FLAG_STALE), 105 * MS));
        assert!(w.is_tripped());
        assert!(w.judge(&state(0), 110 * MS));
        assert!(!w.is_tripped());
        assert_eq!(w.events(), 1);
    }

    #[test]
    fn silence_and_invalid_estimates_trip_the_safe_state() {
        let mut w = StateWatch::new(Duration::from_millis(15));
        assert!(w.judge(&state(0), 0));
        assert!(w.on_deadline(15 * MS));
        assert!(w.on_deadline(16 * MS));
        assert!(w.judge(&state(0), 20 * MS));
        let mut s = state(0);
        s.tip_position_m[2] = f64::NAN;
        assert!(!w.judge(&s, 21 * MS));
        assert_eq!(w.events(), 2);
        let c = safe_command(7, 22 * MS, None);
        assert_eq!(
            c.flags & PressureCommand::FLAG_SAFE,
            PressureCommand::FLAG_SAFE
        );
        assert!(c.pressures_pa.iter().all(|p| p.is_finite()));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100_000))]
        /// Random bit patterns as estimates and setpoints: never a panic; what the smc uses
        /// is finite.
        #[test]
        fn random_estimates_and_setpoints_are_used_only_if_finite(
            p in any::<[u64; 3]>(), v in any::<[u64; 3]>(), flags in any::<u32>(),
            x in any::<[u64; 3]>(), pff in any::<[u64; 6]>(), now in any::<u64>()
        ) {
            let mut w = StateWatch::new(Duration::from_millis(15));
            let s = StateEstimate {
                tip_position_m: p.map(f64::from_bits),
                tip_velocity_m_s: v.map(f64::from_bits),
                flags,
                ..StateEstimate::default()
            };
            if w.judge(&s, now) {
                prop_assert!(s.tip_position_m.iter().chain(&s.tip_velocity_m_s).all(|x| x.is_finite()));
            }
            let sp = Setpoint {
                x_d_m: x.map(f64::from_bits),
                p_ff_pa: pff.map(f64::from_bits),
                ..Setpoint::default()
            };
            if w.setpoint_ok(&sp) {
                prop_assert!(sp.x_d_m.iter().chain(&sp.p_ff_pa).all(|x| x.is_finite()));
            }
        }
    }
}
