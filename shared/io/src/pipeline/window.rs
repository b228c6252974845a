//! The wait window of the critical path (`--wait window`): when a stage's next input is
//! expected, and how long around it the stage polls instead of sleeping.
//!
//! Every hop of the critical path that sleeps in the kernel pays a wake-up: the futex wake, the
//! context switch and, on a host whose idle CPU halts (a VM: no cpuidle driver), the halted CPU's
//! return; 25-50 us per hop on the 2-vCPU development VM (README, "Latency"). A receiver that is
//! already running when the sample comes pays none of it. The samples of the critical path come
//! at the camera's frame rate, so each stage knows roughly when its next one is due: a frame
//! period after the last frame it took (the estimator's markers, the smc's estimates and
//! pressure-io's first command of each frame all follow the camera). In a short window around
//! that time, [`SpinWindow::before`] to [`SpinWindow::after`], [`super::alarm::Input`] polls
//! its listener without blocking and yields the CPU between polls (a process pinned on the same
//! core, the camera about to publish, runs in the yield; alone on its core the stage keeps the
//! core awake instead of letting it halt), and blocks again when the window closes. Outside the
//! windows nothing polls: the stage sleeps in the kernel until the window's start (its alarm),
//! a sample or its deadline, as with `--wait block`.
//!
//! This module is the arithmetic ([`Arrivals`]) and the flags' types ([`WaitMode`],
//! [`SpinWindow`], [`WaitPolicy`]); the waiting itself is [`super::alarm::Input::wait_until`].

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// How a stage of the critical path (estimator, smc, pressure-io) waits for its input
/// (`--wait`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum WaitMode {
    /// One blocking wait in the kernel until a sample's notification or the stage's deadline
    /// (its alarm): never polls.
    #[default]
    Block,
    /// Polls its listener, yielding the CPU between polls, in a window around each frame's
    /// expected arrival (`--wait-window-us`), and blocks as `block` does outside it.
    Window,
}

impl WaitMode {
    /// The name used on the command line (`--wait`) and in reports.
    pub const fn name(self) -> &'static str {
        match self {
            WaitMode::Block => "block",
            WaitMode::Window => "window",
        }
    }
}

/// The window of `--wait window` around a frame's expected arrival: from `before` ahead of it
/// to `after` past it (`--wait-window-us BEFORE:AFTER`, microseconds).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpinWindow {
    /// How long before the expected arrival the stage starts polling.
    pub before: Duration,
    /// How long after the expected arrival it keeps polling.
    pub after: Duration,
}

impl SpinWindow {
    /// The default window: 200 us before, 200 us after.
    pub const DEFAULT: SpinWindow = SpinWindow {
        before: Duration::from_micros(200),
        after: Duration::from_micros(200),
    };

    /// The largest `before` or `after`, us.
    pub const MAX_US: u64 = 5_000;

    /// The window's whole length.
    pub fn length(&self) -> Duration {
        self.before + self.after
    }
}

impl Default for SpinWindow {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl fmt::Display for SpinWindow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.before.as_micros(), self.after.as_micros())
    }
}

impl FromStr for SpinWindow {
    type Err = String;

    /// `BEFORE:AFTER` or one value for both, whole microseconds, each at most
    /// [`SpinWindow::MAX_US`].
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let us = |v: &str| -> Result<Duration, String> {
            let n: u64 = v
                .trim()
                .parse()
                .map_err(|_| format!("`{v}` is not a whole number of microseconds"))?;
            if n > Self::MAX_US {
                return Err(format!(
                    "{n} us is more than the {} us a window side may be",
                    Self::MAX_US
                ));
            }
            Ok(Duration::from_micros(n))
        };
        let (before, after) = match s.split_once(':') {
            Some((b, a)) => (us(b)?, us(a)?),
            None => {
                let v = us(s)?;
                (v, v)
            }
        };
        Ok(Self { before, after })
    }
}

/// How a stage waits: `--wait` and `--wait-window-us` together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitPolicy {
    /// `--wait block`.
    #[default]
    Block,
    /// `--wait window`, with its window.
    Window(SpinWindow),
}

impl WaitPolicy {
    /// The policy of the flags.
    pub fn of(mode: WaitMode, window: SpinWindow) -> Self {
        match mode {
            WaitMode::Block => WaitPolicy::Block,
            WaitMode::Window => WaitPolicy::Window(window),
        }
    }

    /// Refuses a window that could turn into a busy poll: the window must leave at least half
    /// of the frame period `period` asleep.
    pub fn check(&self, period: Duration) -> Result<(), String> {
        match self {
            WaitPolicy::Window(w) if w.length() * 2 > period => Err(format!(
                "--wait-window-us {w}: the window ({} us) must be at most half the camera's \
                 frame period ({} us)",
                w.length().as_micros(),
                period.as_micros()
            )),
            _ => Ok(()),
        }
    }
}

/// How many frame periods past the last frame a stage still expects one: after that (a camera
/// that stopped, a stage upstream that died) it opens no window until a frame comes again, so
/// an idle pipeline polls nothing.
pub const EXPECTED_FRAMES: u64 = 3;

/// When the next frame is due at one stage: a frame period (the configured camera rate,
/// corrected by the intervals between the frames that arrived) after the last frame that
/// arrived there, or one, two, [`EXPECTED_FRAMES`] periods after it if frames were lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrivals {
    nominal_ns: u64,
    period_ns: u64,
    last: Option<(u64, u64)>,
}

impl Arrivals {
    /// No frame seen yet; frames every `period` (the configured camera rate).
    pub fn new(period: Duration) -> Self {
        let p = u64::try_from(period.as_nanos()).unwrap_or(u64::MAX).max(1);
        Self {
            nominal_ns: p,
            period_ns: p,
            last: None,
        }
    }

    /// The frame period in use, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The sample of frame `frame_seq` arrived at `t_ns`. A repeated frame (a timer tick's
    /// command, a stale estimate) changes nothing; a new one becomes the reference, and its
    /// interval from the last one (when it is 1 to [`EXPECTED_FRAMES`] periods, within a
    /// quarter period) moves the period by 1/16 of its error, within 10 % of the nominal one.
    pub fn saw(&mut self, frame_seq: u64, t_ns: u64) {
        if let Some((seq, last)) = self.last {
            if seq == frame_seq {
                return;
            }
            let interval = t_ns.saturating_sub(last);
            let p = self.period_ns;
            let n = (interval + p / 2) / p;
            if (1..=EXPECTED_FRAMES).contains(&n) && interval.abs_diff(n * p) < p / 4 {
                let each = (interval / n) as i64;
                let moved = p as i64 + (each - p as i64) / 16;
                let lo = (self.nominal_ns - self.nominal_ns / 10) as i64;
                let hi = (self.nominal_ns + self.nominal_ns / 10) as i64;
                self.period_ns = moved.clamp(lo, hi) as u64;
            }
        }
        self.last = Some((frame_seq, t_ns));
    }

    /// The window (`start`, `end`; ns) around the first expected arrival whose window has not
    /// closed at `now_ns`, if a frame is expected (`start` may be past: the window is open).
    pub fn window(&self, w: &SpinWindow, now_ns: u64) -> Option<(u64, u64)> {
        let (_, last) = self.last?;
        let p = self.period_ns;
        let before = u64::try_from(w.before.as_nanos()).unwrap_or(u64::MAX);
        let after = u64::try_from(w.after.as_nanos()).unwrap_or(u64::MAX);
        // The first k >= 1 with last + k p + after > now.
        let k = match now_ns.checked_sub(last.saturating_add(after)) {
            Some(late) => late / p + 1,
            None => 1,
        };
        if k > EXPECTED_FRAMES {
            return None;
        }
        let expected = last.saturating_add(k * p);
        Some((
            expected.saturating_sub(before),
            expected.saturating_add(after),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 8_333_333;

    #[test]
    fn windows_follow_the_last_frame_and_stop_after_three_periods() {
        let w = SpinWindow::DEFAULT;
        let mut a = Arrivals::new(Duration::from_nanos(P));
        assert_eq!(a.window(&w, 1_000), None, "no frame yet: no window");
        a.saw(1, 10_000_000);
        let first = (10_000_000 + P - 200_000, 10_000_000 + P + 200_000);
        assert_eq!(a.window(&w, 10_000_000), Some(first));
        // Open until its end, then the next period's.
        assert_eq!(a.window(&w, first.1 - 1), Some(first));
        assert_eq!(
            a.window(&w, first.1),
            Some((first.0 + P, first.1 + P)),
            "a lost frame: the next period's window"
        );
        assert_eq!(
            a.window(&w, first.1 + 2 * P - 1).map(|x| x.1),
            Some(first.1 + 2 * P)
        );
        assert_eq!(
            a.window(&w, first.1 + 2 * P),
            None,
            "three periods: no more"
        );
        // A repeated frame is no new reference; a new one is.
        a.saw(1, 12_000_000);
        assert_eq!(a.window(&w, 10_000_000), Some(first));
        a.saw(2, 10_000_000 + P + 30_000);
        assert_eq!(
            a.window(&w, 10_000_000 + P + 30_000).map(|x| x.0),
            Some(10_000_000 + 2 * P + 30_000 - 200_000 + (a.period_ns() - P))
        );
    }

    #[test]
    fn the_period_follows_the_arrivals_within_ten_percent() {
        let mut a = Arrivals::new(Duration::from_nanos(P));
        // A camera 2 % slow: the period converges to its interval.
        let real = P + P / 50;
        for k in 0..200 {
            a.saw(k, 1_000_000 + k * real);
        }
        assert!(a.period_ns().abs_diff(real) < 1_000, "{}", a.period_ns());
        // A lost frame's double interval counts as two periods; outliers count not at all.
        let mut b = Arrivals::new(Duration::from_nanos(P));
        b.saw(0, 0);
        b.saw(2, 2 * P);
        assert_eq!(b.period_ns(), P);
        b.saw(3, 2 * P + P / 2);
        assert_eq!(b.period_ns(), P, "half a period is no frame interval");
        // Never more than 10 % off the configured rate.
        let mut c = Arrivals::new(Duration::from_nanos(P));
        let fast = P - P / 5;
        for k in 0..500 {
            c.saw(k, k * fast);
        }
        assert!(c.period_ns() >= P - P / 10, "{}", c.period_ns());
    }

    #[test]
    fn the_window_flag_parses_and_prints_back() {
        let w: SpinWindow = "150:80".parse().expect("window");
        assert_eq!(
            (w.before, w.after),
            (Duration::from_micros(150), Duration::from_micros(80))
        );
        assert_eq!(w.to_string(), "150:80");
        assert_eq!(
            "120".parse::<SpinWindow>(),
            Ok(SpinWindow {
                before: Duration::from_micros(120),
                after: Duration::from_micros(120),
            })
        );
        assert_eq!(SpinWindow::DEFAULT.to_string(), "200:200");
        for bad in ["", "a:1", "1:", "-5", "5001", "1:2:3"] {
            assert!(bad.parse::<SpinWindow>().is_err(), "{bad}");
        }
        let period = Duration::from_nanos(P);
        assert!(WaitPolicy::Window(w).check(period).is_ok());
        assert!(WaitPolicy::Block.check(Duration::from_micros(1)).is_ok());
        let wide: SpinWindow = "2500:2000".parse().expect("window");
        let e = WaitPolicy::Window(wide)
            .check(period)
            .expect_err("too wide");
        assert!(e.contains("at most half"), "{e}");
    }
}
