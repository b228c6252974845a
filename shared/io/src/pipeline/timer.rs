//! A periodic timer with microsecond resolution that a WaitSet can wait on: a Linux `timerfd`
//! (CLOCK_MONOTONIC, absolute periods) attached like a listener.
//!
//! iceoryx2 0.10's own `WaitSet::attach_interval` waits with `epoll_wait`, whose timeout is in
//! whole milliseconds (`iceoryx2-bb-linux-0.10.0/src/epoll.rs` rounds every timeout up to the
//! next millisecond), so a 1 kHz interval ticks up to a millisecond late: the smc's control
//! period showed a 100 us median jitter and 1.1 ms at p99 that way. A timerfd fires on the
//! kernel's high-resolution timer at `start + k * period`, whatever the wake-up latency of the
//! tick before, and the WaitSet wakes on its file descriptor at once.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use std::time::Duration;
//! let timer = softarm::pipeline::timer::PeriodicTimer::new(Duration::from_millis(1))?;
//! let waitset = softarm::pipeline::waitset()?;
//! let tick = waitset.attach_notification(&timer).map_err(|e| format!("{e:?}"))?;
//! softarm::pipeline::run_waitset(&waitset, |id| {
//!     if id.has_event_from(&tick) {
//!         let _expired = timer.acknowledge()?; // or the WaitSet wakes again at once
//!     }
//!     Ok(true)
//! })?;
//! # Ok(()) }
//! ```

use std::os::fd::{AsFd as _, AsRawFd as _};
use std::time::Duration;

use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;
use nix::sys::time::TimeSpec;
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};

use super::{PipelineError, Result};

/// A periodic CLOCK_MONOTONIC timer, attachable to a WaitSet (`attach_notification`).
#[derive(Debug)]
pub struct PeriodicTimer {
    timer: TimerFd,
    /// The timer's descriptor as iceoryx2 sees it (not owning: `timer` closes it).
    fd: FileDescriptor,
    period: Duration,
}

impl PeriodicTimer {
    /// A timer that fires every `period`, first one period from now.
    pub fn new(period: Duration) -> Result<Self> {
        if period.is_zero() {
            return Err(PipelineError::Invalid(
                "a periodic timer needs a period above zero".into(),
            ));
        }
        let failed = |what: &str, e: nix::Error| {
            PipelineError::Invalid(format!("cannot {what} the periodic timer: {}", e.desc()))
        };
        let timer = TimerFd::new(
            ClockId::CLOCK_MONOTONIC,
            TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC,
        )
        .map_err(|e| failed("create", e))?;
        timer
            .set(
                Expiration::Interval(TimeSpec::from_duration(period)),
                TimerSetTimeFlags::empty(),
            )
            .map_err(|e| failed("start", e))?;
        let fd = FileDescriptor::non_owning_new(timer.as_fd().as_raw_fd()).ok_or_else(|| {
            PipelineError::Invalid("the periodic timer has no valid descriptor".into())
        })?;
        Ok(Self { timer, fd, period })
    }

    /// The period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Consumes the expiry that woke the WaitSet (call it on every wake-up by this timer, or
    /// the WaitSet wakes again at once); returns whether the timer had expired.
    pub fn acknowledge(&self) -> Result<bool> {
        match self.timer.wait() {
            Ok(()) => Ok(true),
            Err(nix::Error::EAGAIN) => Ok(false),
            Err(e) => Err(PipelineError::Invalid(format!(
                "cannot read the periodic timer: {}",
                e.desc()
            ))),
        }
    }
}

impl FileDescriptorBased for PeriodicTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for PeriodicTimer {}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// The WaitSet wakes on the timer, the wake-up is acknowledged (no spinning: every callback
    /// finds an expiry), and 20 ticks of 2 ms take at least 40 ms.
    #[test]
    fn a_waitset_wakes_on_every_period() {
        let t0 = Instant::now();
        let timer = PeriodicTimer::new(Duration::from_millis(2)).expect("timer");
        let waitset = crate::pipeline::waitset().expect("waitset");
        let tick = waitset.attach_notification(&timer).expect("attach");
        let (mut ticks, mut empty) = (0, 0);
        crate::pipeline::run_waitset(&waitset, |id| {
            if id.has_event_from(&tick) {
                if timer.acknowledge()? {
                    ticks += 1;
                } else {
                    empty += 1;
                }
            }
            Ok(ticks < 20)
        })
        .expect("run");
        assert_eq!(ticks, 20);
        assert_eq!(empty, 0, "woken without an expiry");
        assert!(
            t0.elapsed() >= Duration::from_millis(40),
            "{:?}",
            t0.elapsed()
        );
    }

    #[test]
    fn a_zero_period_is_refused() {
        let e = PeriodicTimer::new(Duration::ZERO).expect_err("zero");
        assert!(e.to_string().contains("above zero"), "{e}");
    }
}
