//! The launcher's latency table: the last `LatencySummary` pressure-io published on
//! `softarm/latency` (it publishes a final one when it stops), printed at exit.

use softarm::msg::{LatencyStage, LatencySummary};
use softarm::services::{Bus, LatencyService, Receiver, RunConfig};

/// A subscriber of `softarm/latency` that keeps the newest summary.
pub struct LatencyMonitor {
    // Declared before the node: ports are dropped before it.
    rx: Receiver<LatencyService>,
    bus: Bus,
    last: Option<LatencySummary>,
}

impl LatencyMonitor {
    /// Opens the subscriber in the run `run` (its own node, `softarm-launch`).
    pub fn open(run: &RunConfig) -> anyhow::Result<Self> {
        let bus = Bus::new("softarm-launch", run)?;
        Ok(Self {
            rx: bus.open_receiver::<LatencyService>()?,
            bus,
            last: None,
        })
    }

    /// The launcher's node (for its other ports).
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Takes every summary received so far, keeping the newest (no waiting).
    pub fn poll(&mut self) -> anyhow::Result<()> {
        if let Some(s) = self.rx.latest()? {
            self.last = Some(s);
        }
        Ok(())
    }

    /// The newest summary, if pressure-io published one.
    pub fn last(&self) -> Option<&LatencySummary> {
        self.last.as_ref()
    }
}

/// The summary as a markdown table, microseconds; `clock` names the time base.
pub fn table(s: &LatencySummary, lockstep: bool) -> String {
    let us = |ns: u64| format!("{:.1}", ns as f64 * 1e-3);
    let mut out = format!(
        "latency of the critical path, us ({}; {} commands, each camera frame counted at its \
         first command; pressure-io's summary {}):\n",
        if lockstep {
            "simulated time: stamps are tick times, so hops are 0 or whole periods"
        } else {
            "CLOCK_MONOTONIC"
        },
        s.count,
        s.seq
    );
    out.push_str("| stage | p50 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|\n");
    let order = [
        LatencyStage::CameraToEstimator,
        LatencyStage::EstimatorCompute,
        LatencyStage::EstimatorToSmc,
        LatencyStage::SmcCompute,
        LatencyStage::SmcToPressureIo,
        LatencyStage::CriticalPath,
        LatencyStage::EndToEnd,
        LatencyStage::PeriodJitter,
    ];
    for stage in order {
        let p = s.stage(stage);
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            stage.label(),
            us(p.p50_ns),
            us(p.p99_ns),
            us(p.p999_ns),
            us(p.max_ns)
        ));
    }
    out.push_str(&format!(
        "missed deadlines: {} (ticks more than one control period late); frames without a \
         command: {} (lost, or rejected by the estimator's gate)\n",
        s.missed_deadlines, s.lost_frames
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use softarm::msg::Percentiles;

    #[test]
    fn table_lists_every_stage_in_microseconds() {
        let mut s = LatencySummary {
            count: 42,
            missed_deadlines: 3,
            lost_frames: 1,
            ..LatencySummary::default()
        };
        s.set_stage(
            LatencyStage::CriticalPath,
            Percentiles {
                p50_ns: 61_500,
                p99_ns: 180_000,
                p999_ns: 250_000,
                max_ns: 1_000_000,
            },
        );
        let t = table(&s, false);
        for stage in LatencyStage::ALL {
            assert!(t.contains(stage.label()), "{t}");
        }
        assert!(
            t.contains(
                "| camera publish -> written (critical path) | 61.5 | 180.0 | 250.0 | 1000.0 |"
            ),
            "{t}"
        );
        assert!(
            t.contains("42 commands") && t.contains("missed deadlines: 3"),
            "{t}"
        );
    }
}
