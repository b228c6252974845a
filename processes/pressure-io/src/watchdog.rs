//! The command watchdog of pressure-io (real time): which commands are written and when the
//! safe pressures are (see `softarm::pipeline::watchdog`).
//!
//! A command is written if it is finite, fresh (stamped within the timeout of now, neither
//! older nor in the future) and not a safe command of the smc (`FLAG_SAFE`); otherwise, and
//! when no command came for the timeout (the WaitSet deadline), pressure-io writes its safe
//! pressures. Each outage is one watchdog event, logged once with its cause and counted.

use std::time::Duration;

use softarm::msg::PressureCommand;
use softarm::pipeline::watchdog::{self, Cause, Watchdog};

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
            dog: Watchdog::new("softarm/command", timeout),
        }
    }

    /// The deadline to attach to the command listener.
    pub fn timeout(&self) -> Duration {
        self.dog.timeout()
    }

    /// Judges command `c` received at `now_ns` (`CLOCK_MONOTONIC`).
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
