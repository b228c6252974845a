//! The process's clock: `CLOCK_MONOTONIC` in nanoseconds, the time stamps of a real-time run.
//!
//! A leaf module (it uses no other module of this crate), so that the driver ([`crate::pipeline`])
//! and the span trace ([`crate::telemetry`]) both read the same clock without depending on each
//! other. The core crate reads no clock: its nodes are handed the time.

use iceoryx2_bb_posix::clock::{ClockType, Time};

/// `CLOCK_MONOTONIC` now, ns (0 if the clock cannot be read, which POSIX rules out).
pub fn monotonic_ns() -> u64 {
    match Time::now_with_clock(ClockType::Monotonic) {
        Ok(t) => t.seconds() * 1_000_000_000 + u64::from(t.nanoseconds()),
        Err(_) => 0,
    }
}
