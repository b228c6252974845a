//! The start sequence from vented valves, run by the smc node before it closes the loop.
//!
//! The valve controller powers up vented: the arm hangs under its own weight (the tip of the
//! default arm at about z = 0.468 m), 9 cm short of the scenarios' start pose (z = 0.56 m),
//! which it reaches only under the start pose's feedforward pressures. A run that starts
//! vented (`--vented-start`, [`crate::config::StartParams`]) therefore begins with:
//!
//! 1. **Ramp.** From the first command, every chamber's command moves from vented (`p_min`)
//!    towards the feedforward of the setpoint (the start point's, held through the pre-roll)
//!    by at most `ramp_rate_pa_per_s * dt` per command, `dt` the time since the previous one.
//! 2. **Settle.** Once every chamber has reached the feedforward, the command holds it while
//!    the tip estimates of the camera are collected; the arm is settled when they span
//!    `settle_window_s` and the slope of a least-squares line through them (the tip speed,
//!    robust to the camera's noise) is at most `settle_speed_m_s`. Only estimates of new
//!    frames count (each frame once), and none that is stale or predicted.
//! 3. **Close the loop.** The smc runs its law from that tick on. The estimator has tracked
//!    the arm from the first frame (its tip filter initialises on it, at the measured pose, not
//!    at the assumed start pose), so the law starts from the measured state.
//!
//! If the loop has not closed `timeout_s` after the first command, the start fails: the smc
//! logs an error naming the tip's last speed and sends safe commands for the rest of the run,
//! so pressure-io writes its safe pressures. Commands of the ramp and of the hold are flagged
//! [`crate::msg::PressureCommand::FLAG_START`].

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::config::StartParams;
use crate::msg::CHAMBERS;

/// What the start sequence does at a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StartStep {
    /// Command these pressures (ramp or hold), flagged [`crate::msg::PressureCommand::FLAG_START`].
    Command([f64; CHAMBERS]),
    /// The arm has settled: close the loop (from this tick on).
    Closed,
    /// The start failed (timed out): send safe commands.
    Failed,
}

/// Where the sequence is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Ramp,
    Settle,
    Closed,
    Failed,
}

/// The start sequence (see the module docs).
#[derive(Debug, Clone)]
pub struct StartSequence {
    settings: StartParams,
    vented_pa: f64,
    phase: Phase,
    /// The first command's time, ns.
    t0_ns: Option<u64>,
    /// The last command and its time, ns.
    last: Option<([f64; CHAMBERS], u64)>,
    /// Tip samples (t s, position m) of new frames since the ramp ended.
    window: VecDeque<(f64, Vector3<f64>)>,
    last_frame_seq: Option<u64>,
    /// The latest measured speed, m/s (NaN before a full window).
    speed_m_s: f64,
    /// When the loop closed, ns.
    closed_at_ns: Option<u64>,
}

impl StartSequence {
    /// A sequence ramping from `vented_pa` (the valves' power-up pressure, `p_min`) with
    /// `settings` (validated by [`crate::config::Params`]).
    pub fn new(settings: StartParams, vented_pa: f64) -> Self {
        Self {
            settings,
            vented_pa,
            phase: Phase::Ramp,
            t0_ns: None,
            last: None,
            window: VecDeque::new(),
            last_frame_seq: None,
            speed_m_s: f64::NAN,
            closed_at_ns: None,
        }
    }

    /// Whether the loop is closed (the sequence is over).
    pub fn is_closed(&self) -> bool {
        self.phase == Phase::Closed
    }

    /// Whether the start failed.
    pub fn has_failed(&self) -> bool {
        self.phase == Phase::Failed
    }

    /// When the loop closed, ns (None before).
    pub fn closed_at_ns(&self) -> Option<u64> {
        self.closed_at_ns
    }

    /// The tip's speed over the last full window, m/s (NaN before one).
    pub fn speed_m_s(&self) -> f64 {
        self.speed_m_s
    }

    /// Takes the tip of a usable, fresh estimate of camera frame `frame_seq`, valid at `t_s`
    /// (only during the settle phase; each frame once).
    pub fn on_tip(&mut self, frame_seq: u64, t_s: f64, tip_m: Vector3<f64>) {
        if self.phase != Phase::Settle || self.last_frame_seq == Some(frame_seq) {
            return;
        }
        if !(t_s.is_finite() && tip_m.iter().all(|x| x.is_finite())) {
            return;
        }
        self.last_frame_seq = Some(frame_seq);
        self.window.push_back((t_s, tip_m));
        while self
            .window
            .front()
            .is_some_and(|(t, _)| t_s - t > self.settings.settle_window_s)
        {
            self.window.pop_front();
        }
        // A full window: its span reaches the window (to a tenth of a frame's slack).
        let span = self.window.front().map_or(0.0, |(t, _)| t_s - t);
        if self.window.len() >= 3 && span >= 0.9 * self.settings.settle_window_s {
            self.speed_m_s = least_squares_speed(&self.window);
        }
    }

    /// The tick at `now_ns` with the setpoint's feedforward `target_pa`: what to do.
    pub fn step(&mut self, now_ns: u64, target_pa: &[f64; CHAMBERS]) -> StartStep {
        match self.phase {
            Phase::Closed => return StartStep::Closed,
            Phase::Failed => return StartStep::Failed,
            Phase::Ramp | Phase::Settle => {}
        }
        let t0 = *self.t0_ns.get_or_insert(now_ns);
        let elapsed_s = now_ns.saturating_sub(t0) as f64 * 1e-9;
        if self.phase == Phase::Settle && self.speed_m_s <= self.settings.settle_speed_m_s {
            self.phase = Phase::Closed;
            self.closed_at_ns = Some(now_ns);
            tracing::info!(
                after_s = elapsed_s,
                speed_mm_s = self.speed_m_s * 1e3,
                "start: the arm is settled at the start pose; closing the loop"
            );
            return StartStep::Closed;
        }
        if elapsed_s > self.settings.timeout_s {
            let during = if self.phase == Phase::Ramp {
                "the ramp had not reached the feedforward"
            } else {
                "the ramp had reached the feedforward"
            };
            self.phase = Phase::Failed;
            let speed = if self.speed_m_s.is_nan() {
                "not measured (no full window of fresh frames)".to_string()
            } else {
                format!("{:.1} mm/s", self.speed_m_s * 1e3)
            };
            tracing::error!(
                "start failed: the arm did not settle within {} s of the first command \
                 ({}; tip speed {speed}, limit {:.1} mm/s over {} s): safe pressures for the \
                 rest of the run",
                self.settings.timeout_s,
                during,
                self.settings.settle_speed_m_s * 1e3,
                self.settings.settle_window_s,
            );
            return StartStep::Failed;
        }
        let (from, t_last) = self.last.unwrap_or(([self.vented_pa; CHAMBERS], now_ns));
        let max_step =
            self.settings.ramp_rate_pa_per_s * now_ns.saturating_sub(t_last) as f64 * 1e-9;
        let mut out = *target_pa;
        let mut reached = true;
        for ((o, &want), &p) in out.iter_mut().zip(target_pa).zip(&from) {
            let d = want - p;
            if d.abs() > max_step {
                *o = p + max_step.copysign(d);
                reached = false;
            }
        }
        self.last = Some((out, now_ns));
        if self.phase == Phase::Ramp && reached {
            self.phase = Phase::Settle;
            tracing::info!(
                after_s = elapsed_s,
                "start: the ramp reached the start pose's feedforward; waiting for the arm to settle"
            );
        }
        StartStep::Command(out)
    }
}

/// The speed of the least-squares line through `(t, x)` samples: the norm of its slope, m/s.
fn least_squares_speed(samples: &VecDeque<(f64, Vector3<f64>)>) -> f64 {
    let n = samples.len() as f64;
    let t_mean = samples.iter().map(|(t, _)| t).sum::<f64>() / n;
    let x_mean = samples.iter().map(|(_, x)| x).sum::<Vector3<f64>>() / n;
    let mut stt = 0.0;
    let mut stx = Vector3::zeros();
    for (t, x) in samples {
        let dt = t - t_mean;
        stt += dt * dt;
        stx += dt * (x - x_mean);
    }
    if stt > 0.0 {
        (stx / stt).norm()
    } else {
        f64::NAN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn settings() -> StartParams {
        StartParams::default()
    }

    /// The ramp moves every chamber towards the feedforward by at most rate * dt per command
    /// (dt of 1 ms ticks, and of irregular real-time ticks), and reaches it.
    #[test]
    fn the_ramp_never_exceeds_its_rate_and_reaches_the_feedforward() {
        let mut s = StartSequence::new(settings(), 0.0);
        let target = [2.0e5, 1.5e5, 1.8e5, 2.0e5, 1.5e5, 1.0e5];
        let mut last = [0.0; CHAMBERS];
        let mut t_last = 0;
        let mut now = 0;
        let mut reached_at = None;
        for i in 0..1000u64 {
            now += if i % 3 == 0 { 2 * MS } else { MS / 2 };
            let StartStep::Command(p) = s.step(now, &target) else {
                panic!("the ramp ended early at {i}");
            };
            let dt = (now - t_last) as f64 * 1e-9;
            for (a, b) in p.iter().zip(&last) {
                assert!(
                    (a - b).abs() <= 5.0e5 * dt + 1e-6 || i == 0,
                    "{a} after {b}"
                );
            }
            if i == 0 {
                assert_eq!(
                    p, [0.0; CHAMBERS],
                    "the first command is the vented pressure"
                );
            }
            if p == target && reached_at.is_none() {
                reached_at = Some(now);
            }
            last = p;
            t_last = now;
        }
        // 200 kPa at 0.5 MPa/s: 0.4 s.
        let t = reached_at.expect("reached") as f64 * 1e-9;
        assert!((t - 0.402).abs() < 0.003, "{t}");
    }

    /// After the ramp, the loop closes once a full window of frames shows a tip at rest; the
    /// noise of the camera (0.5 mm) does not hide rest, and a tip moving at 2 cm/s is not at
    /// rest.
    #[test]
    fn the_loop_closes_when_the_tip_is_at_rest_and_not_while_it_moves() {
        use rand::{RngExt, SeedableRng};
        let target = [1.0e3; CHAMBERS];
        for (speed, closes) in [(0.0, true), (0.02, false)] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let mut s = StartSequence::new(settings(), 0.0);
            let mut closed = false;
            let mut frame = 0;
            for k in 0..2600u64 {
                let now = k * MS;
                let t = k as f64 * 1e-3;
                if k % 8 == 0 {
                    frame += 1;
                    let noise = Vector3::from_fn(|_, _| (rng.random::<f64>() - 0.5) * 1.7e-3);
                    s.on_tip(frame, t, Vector3::new(speed * t, 0.0, 0.56) + noise);
                }
                match s.step(now, &target) {
                    StartStep::Command(_) => {}
                    StartStep::Closed => {
                        closed = true;
                        break;
                    }
                    StartStep::Failed => break,
                }
            }
            assert_eq!(closed, closes, "speed {speed}: {}", s.speed_m_s());
            assert_eq!(s.has_failed(), !closes);
            if closes {
                // The ramp takes 2 ms; the window 0.5 s after it (to a tenth).
                let at = s.closed_at_ns().expect("closed") as f64 * 1e-9;
                assert!((0.45..0.55).contains(&at), "{at}");
            }
        }
    }

    /// No frame at all: the start fails at its timeout (2.5 s), and stays failed.
    #[test]
    fn no_frames_fail_the_start_at_its_timeout() {
        let mut s = StartSequence::new(settings(), 0.0);
        let target = [1.0e5; CHAMBERS];
        let mut failed_at = None;
        for k in 0..3000u64 {
            if s.step(k * MS, &target) == StartStep::Failed && failed_at.is_none() {
                failed_at = Some(k);
            }
        }
        assert_eq!(failed_at, Some(2501));
        assert_eq!(s.step(3001 * MS, &target), StartStep::Failed);
    }
}
