//! Time of a run: its ticks ([`TickPlan`]) and how time stamps become seconds ([`Clock`]).
//!
//! Pure: no clock is read here; a lockstep stamp is a tick time `k * dt`, a real-time stamp is
//! `CLOCK_MONOTONIC` nanoseconds read by whoever drives the stages.

use crate::scenario::PREROLL_S;

/// The ticks of a run: the control period, the pre-roll and the last tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickPlan {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Control period `1 / rate_hz`, s.
    pub dt_s: f64,
    /// Control period rounded to ns (the step of lockstep time stamps).
    pub dt_ns: u64,
    /// Ticks of the pre-roll (`round(PREROLL_S / dt)`); tick `preroll` is trajectory time 0.
    pub preroll: u64,
    /// The last tick of a lockstep run (`preroll + round(duration / dt)`).
    pub last_tick: u64,
}

impl TickPlan {
    /// The plan of a run at `rate_hz` lasting `duration_s` after the pre-roll; the same tick
    /// counts as [`crate::sim::run`].
    pub fn new(rate_hz: f64, duration_s: f64) -> Self {
        let dt_s = 1.0 / rate_hz;
        let preroll = (PREROLL_S / dt_s).round() as u64;
        Self {
            rate_hz,
            dt_s,
            dt_ns: ((1e9 / rate_hz).round() as u64).max(1),
            preroll,
            last_tick: preroll + (duration_s / dt_s).round() as u64,
        }
    }

    /// Time of tick `k` since the pre-roll began, s: `k * dt`, computed as the simulation does.
    pub fn t_s(&self, k: u64) -> f64 {
        k as f64 * self.dt_s
    }

    /// Trajectory time of tick `k`, s (negative during the pre-roll), as the simulation does.
    pub fn t_run_s(&self, k: u64) -> f64 {
        (k as f64 - self.preroll as f64) * self.dt_s
    }

    /// Lockstep time stamp of tick `k`, ns.
    pub fn t_ns(&self, k: u64) -> u64 {
        k.saturating_mul(self.dt_ns)
    }

    /// The tick of a lockstep time stamp (the nearest tick).
    pub fn tick_of_ns(&self, t_ns: u64) -> u64 {
        (t_ns + self.dt_ns / 2) / self.dt_ns
    }

    /// The tick of a time in s since the pre-roll began (the nearest tick, 0 for negative).
    pub fn tick_of_s(&self, t_s: f64) -> u64 {
        (t_s * self.rate_hz).round().max(0.0) as u64
    }
}

/// The clock of a run: how time stamps are made and turned into seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// Simulated time on the ticks of the plan.
    Lockstep(TickPlan),
    /// `CLOCK_MONOTONIC`, seconds counted from `epoch_ns`.
    Realtime {
        /// `CLOCK_MONOTONIC` ns of time 0.
        epoch_ns: u64,
    },
}

impl Clock {
    /// Whether this is a lockstep clock.
    pub fn is_lockstep(&self) -> bool {
        matches!(self, Clock::Lockstep(_))
    }

    /// A time stamp in s: in lockstep the time of its tick (exactly `k * dt`), in real time
    /// the seconds since the epoch.
    pub fn secs(&self, t_ns: u64) -> f64 {
        match self {
            Clock::Lockstep(plan) => plan.t_s(plan.tick_of_ns(t_ns)),
            Clock::Realtime { epoch_ns } => (t_ns as i128 - *epoch_ns as i128) as f64 * 1e-9,
        }
    }

    /// The time stamp of a time in s (the inverse of [`Clock::secs`]; in lockstep `t_s` must
    /// be a tick time).
    pub fn ns(&self, t_s: f64) -> u64 {
        match self {
            Clock::Lockstep(plan) => plan.t_ns(plan.tick_of_s(t_s)),
            Clock::Realtime { epoch_ns } => {
                (*epoch_ns as f64 + (t_s * 1e9).round()).max(0.0) as u64
            }
        }
    }
}
