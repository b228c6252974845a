//! Latency statistics of the critical path, kept by pressure-io: per-hop, per-stage compute and
//! end-to-end latency of every camera frame, the control period's jitter and the missed
//! deadlines, in HDR histograms, summarised as the [`LatencySummary`] of `softarm/latency`.
//!
//! Every command carries the stamps of its hops (`PressureCommand`); [`LatencyStats::record`]
//! turns them, with the time the command was written, into one sample per stage. The hop and
//! compute stages and the end-to-end figures count each camera frame once, at its first command
//! (the smc ticks on its timer between frames, reusing the frame: those later commands say
//! nothing about the frame's path). The statistics are cumulative from the start.

use hdrhistogram::Histogram;
use softarm::msg::{LatencyStage, LatencySummary, Percentiles, PressureCommand};
use softarm::pipeline::driver::CommandObserver;
use softarm::services::{LatencyService, Sender};

/// Largest latency a histogram holds, ns (10 s); larger values are recorded as this.
pub const MAX_TRACKED_NS: u64 = 10_000_000_000;

/// Significant decimal digits of the histograms (0.1 % resolution).
const SIGNIFICANT_DIGITS: u8 = 3;

/// Errors of the latency statistics.
#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    /// A histogram could not be created (a defect of the bounds).
    #[error("cannot create a latency histogram: {0}")]
    Histogram(#[from] hdrhistogram::CreationError),
}

/// The critical path's latency histograms and counters.
pub struct LatencyStats {
    stages: Vec<Histogram<u64>>,
    dt_ns: u64,
    count: u64,
    missed_deadlines: u64,
    lost_frames: u64,
    last_frame: Option<u64>,
    last_timer_tick_ns: Option<u64>,
    seq: u64,
}

impl LatencyStats {
    /// Empty statistics for a control period of `dt_ns`.
    pub fn new(dt_ns: u64) -> Result<Self, LatencyError> {
        let stages = (0..LatencyStage::COUNT)
            .map(|_| Histogram::new_with_bounds(1, MAX_TRACKED_NS, SIGNIFICANT_DIGITS))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            stages,
            dt_ns: dt_ns.max(1),
            count: 0,
            missed_deadlines: 0,
            lost_frames: 0,
            last_frame: None,
            last_timer_tick_ns: None,
            seq: 0,
        })
    }

    fn add(&mut self, stage: LatencyStage, ns: u64) {
        self.stages[stage.index()].saturating_record(ns);
    }

    /// Records the command `c`, written to the backend at `written_ns`.
    pub fn record(&mut self, c: &PressureCommand, written_ns: u64) {
        self.count += 1;
        if c.flags & PressureCommand::FLAG_TIMER_TICK != 0 {
            if let Some(prev) = self.last_timer_tick_ns.filter(|&p| c.t_tick_ns > p) {
                let interval = c.t_tick_ns - prev;
                self.add(LatencyStage::PeriodJitter, interval.abs_diff(self.dt_ns));
                if interval > 2 * self.dt_ns {
                    self.missed_deadlines += 1;
                }
            }
            self.last_timer_tick_ns = Some(c.t_tick_ns);
        } else if c.t_camera_publish_ns != 0
            && c.t_tick_ns.saturating_sub(c.t_estimator_publish_ns) > self.dt_ns
        {
            // A tick on a new estimate that came more than one period after the estimate.
            self.missed_deadlines += 1;
        }
        // No frame behind the command yet (the estimator's start pose).
        if c.t_camera_publish_ns == 0 {
            return;
        }
        match self.last_frame {
            Some(last) if c.frame_seq == last => return,
            Some(last) if c.frame_seq > last => self.lost_frames += c.frame_seq - last - 1,
            // First frame, or the camera restarted (its frames count from 0 again).
            _ => {}
        }
        self.last_frame = Some(c.frame_seq);
        let hops = [
            (
                LatencyStage::CameraToEstimator,
                c.t_camera_publish_ns,
                c.t_estimator_receive_ns,
            ),
            (
                LatencyStage::EstimatorCompute,
                c.t_estimator_receive_ns,
                c.t_estimator_publish_ns,
            ),
            (
                LatencyStage::EstimatorToSmc,
                c.t_estimator_publish_ns,
                c.t_smc_receive_ns,
            ),
            (
                LatencyStage::SmcCompute,
                c.t_smc_receive_ns,
                c.t_smc_publish_ns,
            ),
            (
                LatencyStage::SmcToPressureIo,
                c.t_smc_publish_ns,
                written_ns,
            ),
            (LatencyStage::EndToEnd, c.t_capture_ns, written_ns),
            (
                LatencyStage::CriticalPath,
                c.t_camera_publish_ns,
                written_ns,
            ),
        ];
        for (stage, from, to) in hops {
            self.add(stage, to.saturating_sub(from));
        }
    }

    /// The percentiles of one stage so far (zeros if it has no sample).
    pub fn percentiles(&self, stage: LatencyStage) -> Percentiles {
        let h = &self.stages[stage.index()];
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }

    /// Samples of one stage so far.
    #[cfg(test)]
    pub fn samples(&self, stage: LatencyStage) -> u64 {
        self.stages[stage.index()].len()
    }

    /// The summary to publish at `t_ns` (numbered from 0 by call).
    pub fn summary(&mut self, t_ns: u64) -> LatencySummary {
        let mut s = LatencySummary {
            seq: self.seq,
            t_ns,
            count: self.count,
            missed_deadlines: self.missed_deadlines,
            lost_frames: self.lost_frames,
            ..LatencySummary::default()
        };
        for stage in LatencyStage::ALL {
            s.set_stage(stage, self.percentiles(stage));
        }
        self.seq += 1;
        s
    }

    /// Logs the summary `s` as one INFO event (microseconds).
    pub fn log(s: &LatencySummary) {
        let us = |ns: u64| ns as f64 * 1e-3;
        let path = s.stage(LatencyStage::CriticalPath);
        let e2e = s.stage(LatencyStage::EndToEnd);
        let jitter = s.stage(LatencyStage::PeriodJitter);
        tracing::info!(
            commands = s.count,
            path_p50_us = us(path.p50_ns),
            path_p99_us = us(path.p99_ns),
            path_p999_us = us(path.p999_ns),
            path_max_us = us(path.max_ns),
            e2e_p50_us = us(e2e.p50_ns),
            e2e_p99_us = us(e2e.p99_ns),
            jitter_p99_us = us(jitter.p99_ns),
            missed_deadlines = s.missed_deadlines,
            lost_frames = s.lost_frames,
            "latency (camera publish -> written)"
        );
    }
}

/// The statistics and their publisher on `softarm/latency`.
pub struct LatencyReport {
    /// The statistics.
    pub stats: LatencyStats,
    out: Sender<LatencyService>,
}

impl LatencyReport {
    /// Statistics for a control period of `dt_ns`, published on `out`.
    pub fn new(dt_ns: u64, out: Sender<LatencyService>) -> Result<Self, LatencyError> {
        Ok(Self {
            stats: LatencyStats::new(dt_ns)?,
            out,
        })
    }

    /// Publishes and logs the summary so far, stamped `t_ns`.
    pub fn publish(&mut self, t_ns: u64) -> softarm::services::Result<()> {
        let s = self.stats.summary(t_ns);
        LatencyStats::log(&s);
        self.out.send(s)?;
        Ok(())
    }
}

impl CommandObserver for LatencyReport {
    fn written(&mut self, c: &PressureCommand, now_ns: u64) {
        self.stats.record(c, now_ns);
    }

    fn summary(&mut self, now_ns: u64) -> softarm::pipeline::Result<()> {
        Ok(self.publish(now_ns)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: u64 = 1_000_000;

    /// Equal within the histograms' resolution (3 significant digits).
    fn near(got: u64, want: u64) -> bool {
        got.abs_diff(want) <= want / 1000 + 1
    }

    /// A command of frame `frame` whose hops took 10, 2, 20, 5 us after a camera publish at
    /// `t0`, captured 8 ms before.
    fn command(frame: u64, t0: u64) -> PressureCommand {
        PressureCommand {
            frame_seq: frame,
            t_capture_ns: t0 - 8_000_000,
            t_camera_publish_ns: t0,
            t_estimator_receive_ns: t0 + 10_000,
            t_estimator_publish_ns: t0 + 12_000,
            t_smc_receive_ns: t0 + 32_000,
            t_smc_publish_ns: t0 + 37_000,
            t_tick_ns: t0 + 32_000,
            ..PressureCommand::default()
        }
    }

    #[test]
    fn hops_of_known_stamps_give_known_percentiles() {
        let mut s = LatencyStats::new(DT).expect("stats");
        for k in 1..=100u64 {
            let t0 = k * 10_000_000;
            // The write 3 us after the smc's publish, except one slow write of 1 ms.
            let written = t0 + 37_000 + if k == 50 { 1_000_000 } else { 3_000 };
            s.record(&command(k, t0), written);
        }
        let p = s.percentiles(LatencyStage::CameraToEstimator);
        assert!(near(p.p50_ns, 10_000) && near(p.max_ns, 10_000), "{p:?}");
        let hop = s.percentiles(LatencyStage::SmcToPressureIo);
        // 1 of 100 is slow: p50 and p99 are the fast value, the max is the slow one.
        assert!(
            near(hop.p50_ns, 3_000) && near(hop.p99_ns, 3_000),
            "{hop:?}"
        );
        assert!(near(hop.max_ns, 1_000_000), "{hop:?}");
        let path = s.percentiles(LatencyStage::CriticalPath);
        assert!(near(path.p50_ns, 40_000), "{path:?}");
        let e2e = s.percentiles(LatencyStage::EndToEnd);
        assert!(near(e2e.p50_ns, 8_040_000), "{e2e:?}");
        let sum = s.summary(5);
        assert_eq!(
            (sum.count, sum.lost_frames, sum.missed_deadlines),
            (100, 0, 0)
        );
        assert_eq!(sum.stage(LatencyStage::CameraToEstimator), p);
        assert_eq!(s.summary(6).seq, 1);
    }

    #[test]
    fn a_frame_counts_once_and_gaps_count_as_lost_frames() {
        let mut s = LatencyStats::new(DT).expect("stats");
        let t0 = 100_000_000;
        s.record(&command(1, t0), t0 + 40_000);
        // Timer ticks reusing frame 1 add no path sample.
        for i in 1..=5 {
            let mut c = command(1, t0);
            c.flags = PressureCommand::FLAG_TIMER_TICK;
            c.t_tick_ns = t0 + i * DT;
            s.record(&c, c.t_tick_ns + 5_000);
        }
        assert_eq!(s.samples(LatencyStage::CriticalPath), 1);
        // Frames 2 and 3 never arrived.
        s.record(&command(4, t0 + 30_000_000), t0 + 30_040_000);
        let sum = s.summary(0);
        assert_eq!((sum.count, sum.lost_frames), (7, 2));
        assert_eq!(s.samples(LatencyStage::CriticalPath), 2);
        // A restarted camera (frames from 0 again) is no loss.
        s.record(&command(0, t0 + 40_000_000), t0 + 40_040_000);
        assert_eq!(s.summary(0).lost_frames, 2);
    }

    #[test]
    fn timer_ticks_give_the_jitter_and_late_ticks_are_missed_deadlines() {
        let mut s = LatencyStats::new(DT).expect("stats");
        let mut t = 0;
        // Intervals: 1.0, 1.2, 0.9, 2.5 (late by more than a period) ms.
        for interval in [0, 1_000_000, 1_200_000, 900_000, 2_500_000] {
            t += interval;
            let c = PressureCommand {
                t_tick_ns: 1_000_000_000 + t,
                flags: PressureCommand::FLAG_TIMER_TICK,
                ..PressureCommand::default()
            };
            s.record(&c, c.t_tick_ns);
        }
        let j = s.percentiles(LatencyStage::PeriodJitter);
        assert_eq!(s.samples(LatencyStage::PeriodJitter), 4);
        assert!(near(j.max_ns, 1_500_000), "{j:?}");
        // |1.2 - 1|, |0.9 - 1|: 0.2 and 0.1 ms among 0, 0.1, 0.2, 1.5.
        assert!(near(j.p50_ns, 100_000), "{j:?}");
        assert_eq!(s.summary(0).missed_deadlines, 1);
        // A tick on an estimate published 1.5 periods before it is late too.
        let mut late = command(9, 5_000_000_000);
        late.t_tick_ns = late.t_estimator_publish_ns + 1_500_000;
        s.record(&late, late.t_tick_ns + 1_000);
        assert_eq!(s.summary(0).missed_deadlines, 2);
    }

    #[test]
    fn commands_before_the_first_frame_and_empty_stages_give_zeros() {
        let mut s = LatencyStats::new(DT).expect("stats");
        s.record(&PressureCommand::default(), 1_000);
        let sum = s.summary(0);
        assert_eq!(sum.count, 1);
        assert_eq!(sum.stage_ns, [[0; 4]; LatencyStage::COUNT]);
    }
}
