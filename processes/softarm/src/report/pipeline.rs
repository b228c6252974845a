//! What a recorder's log (a multiprocess pipeline run) holds beyond its ticks: the camera's
//! markers, the safe-state episodes of pressure-io, the samples lost per service and
//! pressure-io's latency summary.

use softarm::msg::{AppliedPressure, LatencySummary, MarkerSample, PressureCommand};
use softarm::pipeline::replay::Samples;
use softarm::record::{LogContents, PipelineHeader, Record, ServiceLoss};

/// Converts a pipeline time stamp to trajectory time (the ticks' `t_s`), s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunClock {
    /// Time stamp of time 0 of the run (0 in lockstep, where stamps are simulated time), ns.
    epoch_ns: u64,
    /// The pre-roll, s: trajectory time 0 is `epoch + preroll`.
    preroll_s: f64,
}

impl RunClock {
    /// The clock of a run with settings `h`.
    pub fn of(h: &PipelineHeader) -> Self {
        let preroll_s = if h.rate_hz > 0.0 && h.rate_hz.is_finite() {
            h.preroll_ticks as f64 / h.rate_hz
        } else {
            0.0
        };
        Self {
            epoch_ns: if h.clock == "lockstep" {
                0
            } else {
                h.run_start_ns
            },
            preroll_s,
        }
    }

    /// Trajectory time of the stamp `t_ns`, s (negative in the pre-roll).
    pub fn t_run_s(&self, t_ns: u64) -> f64 {
        (t_ns as i128 - self.epoch_ns as i128) as f64 * 1e-9 - self.preroll_s
    }
}

/// A run of consecutive applied samples in pressure-io's safe state.
#[derive(Debug, Clone, PartialEq)]
pub struct SafeEpisode {
    /// Trajectory time of the first safe sample, s.
    pub from_s: f64,
    /// Trajectory time of the first sample after it (or of the last sample, if the run ended
    /// in the safe state), s.
    pub to_s: f64,
    /// Samples written in the safe state.
    pub samples: usize,
    /// Whether the run ended in it.
    pub open: bool,
    /// What the samples of the episode were flagged with, besides the safe state.
    pub causes: Vec<&'static str>,
}

/// The flags of an applied sample that say why it is safe, with their names.
const CAUSES: [(u32, &str); 3] = [
    (AppliedPressure::FLAG_STALE_COMMAND, "stale command"),
    (AppliedPressure::FLAG_DEVICE_FAULT, "device not answering"),
    (AppliedPressure::FLAG_DEVICE_FALLBACK, "device fallback"),
];

/// The safe-state episodes of the applied samples `applied` (in the order received), with the
/// safe commands of the smc (`commands`) counted as a cause where they fall in one.
pub fn safe_episodes(
    applied: &[AppliedPressure],
    commands: &[PressureCommand],
    clock: RunClock,
) -> Vec<SafeEpisode> {
    let mut out: Vec<SafeEpisode> = Vec::new();
    let mut current: Option<(SafeEpisode, u32)> = None;
    for a in applied {
        let t = clock.t_run_s(a.t_written_ns.max(a.t_ns));
        let safe = a.flags & AppliedPressure::FLAG_SAFE_STATE != 0;
        match (&mut current, safe) {
            (Some((e, flags)), true) => {
                e.samples += 1;
                e.to_s = t;
                *flags |= a.flags;
            }
            (None, true) => {
                let e = SafeEpisode {
                    from_s: t,
                    to_s: t,
                    samples: 1,
                    open: true,
                    causes: Vec::new(),
                };
                current = Some((e, a.flags));
            }
            (Some(_), false) => {
                if let Some((mut e, flags)) = current.take() {
                    e.to_s = t;
                    e.open = false;
                    out.push(close(e, flags, commands, clock));
                }
            }
            (None, false) => {}
        }
    }
    if let Some((e, flags)) = current {
        out.push(close(e, flags, commands, clock));
    }
    out
}

fn close(
    mut e: SafeEpisode,
    flags: u32,
    commands: &[PressureCommand],
    clock: RunClock,
) -> SafeEpisode {
    e.causes = CAUSES
        .iter()
        .filter(|(bit, _)| flags & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    let safe_commands = commands.iter().any(|c| {
        let t = clock.t_run_s(c.t_ns);
        c.flags & PressureCommand::FLAG_SAFE != 0 && t >= e.from_s - 0.05 && t <= e.to_s
    });
    if safe_commands {
        e.causes
            .push("safe commands from the smc (no valid estimate)");
    }
    e
}

/// A camera marker as plotted: trajectory time of its capture, s, and its position, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker {
    /// Capture time, s.
    pub t_s: f64,
    /// Position, m.
    pub position_m: [f64; 3],
}

/// What a recorder's log tells beyond its ticks.
#[derive(Debug, Clone)]
pub struct PipelineFacts {
    /// The run's settings.
    pub header: PipelineHeader,
    /// Valid markers, in the order received.
    pub markers: Vec<Marker>,
    /// Safe-state episodes of pressure-io.
    pub episodes: Vec<SafeEpisode>,
    /// Applied samples in all, and how many were clamped to a limit.
    pub applied: (usize, usize),
    /// Safe commands of the smc.
    pub safe_commands: usize,
    /// Per service, as the recorder counted (empty if it wrote no loss record: killed).
    pub losses: Vec<ServiceLoss>,
    /// pressure-io's last latency summary, if one was recorded.
    pub summary: Option<LatencySummary>,
}

impl PipelineFacts {
    /// The facts of `log`, if it is a recorder's log.
    pub fn of(log: &LogContents) -> Option<Self> {
        let header = log.pipeline()?.clone();
        let clock = RunClock::of(&header);
        let s = Samples::of(log);
        let markers = s
            .markers
            .iter()
            .filter(|m| m.is_valid() && m.position_m.iter().all(|v| v.is_finite()))
            .map(|m: &MarkerSample| Marker {
                t_s: clock.t_run_s(m.t_capture_ns),
                position_m: m.position_m,
            })
            .collect();
        let summary = log.records.iter().rev().find_map(|r| match r {
            Record::Latency(l) => Some(*l),
            _ => None,
        });
        Some(Self {
            markers,
            episodes: safe_episodes(&s.applied, &s.commands, clock),
            applied: (
                s.applied.len(),
                s.applied
                    .iter()
                    .filter(|a| a.flags & AppliedPressure::FLAG_CLAMPED != 0)
                    .count(),
            ),
            safe_commands: s
                .commands
                .iter()
                .filter(|c| c.flags & PressureCommand::FLAG_SAFE != 0)
                .count(),
            losses: s.losses,
            summary,
            header,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn applied(seq: u64, t_ms: u64, flags: u32) -> AppliedPressure {
        AppliedPressure {
            seq,
            t_ns: t_ms * 1_000_000,
            t_written_ns: t_ms * 1_000_000,
            flags,
            ..AppliedPressure::default()
        }
    }

    const CLOCK: RunClock = RunClock {
        epoch_ns: 0,
        preroll_s: 3.0,
    };

    /// Two episodes: one closed by a normal sample, one still open at the end; their times
    /// are trajectory times and their causes the flags seen inside them.
    #[test]
    fn safe_episodes_are_runs_of_safe_samples_with_their_causes() {
        let safe = AppliedPressure::FLAG_SAFE_STATE;
        let stale = AppliedPressure::FLAG_STALE_COMMAND;
        let samples = [
            applied(1, 4000, 0),
            applied(2, 4001, safe | stale),
            applied(3, 4002, safe),
            applied(4, 4003, 0),
            applied(5, 5000, safe | AppliedPressure::FLAG_DEVICE_FAULT),
            applied(6, 5001, safe),
        ];
        let cmd = PressureCommand {
            t_ns: 5_000_500_000,
            flags: PressureCommand::FLAG_SAFE,
            ..PressureCommand::default()
        };
        let e = safe_episodes(&samples, &[cmd], CLOCK);
        assert_eq!(e.len(), 2, "{e:?}");
        assert!((e[0].from_s - 1.001).abs() < 1e-9 && (e[0].to_s - 1.003).abs() < 1e-9);
        assert_eq!((e[0].samples, e[0].open), (2, false));
        assert_eq!(e[0].causes, vec!["stale command"]);
        assert!((e[1].from_s - 2.0).abs() < 1e-9 && (e[1].to_s - 2.001).abs() < 1e-9);
        assert_eq!((e[1].samples, e[1].open), (2, true));
        assert_eq!(
            e[1].causes,
            vec![
                "device not answering",
                "safe commands from the smc (no valid estimate)"
            ]
        );
        assert!(safe_episodes(&samples[..1], &[], CLOCK).is_empty());
    }

    #[test]
    fn real_time_stamps_count_from_the_run_start_and_the_preroll() {
        let h = PipelineHeader {
            clock: "realtime".into(),
            rate_hz: 1000.0,
            preroll_ticks: 3000,
            last_tick: 7000,
            duration_s: 4.0,
            run_start_ns: 10_000_000_000,
            prefix: "p".into(),
        };
        let c = RunClock::of(&h);
        assert!((c.t_run_s(14_500_000_000) - 1.5).abs() < 1e-12);
        assert!((c.t_run_s(0) + 13.0).abs() < 1e-12);
        let lockstep = RunClock::of(&PipelineHeader {
            clock: "lockstep".into(),
            ..h
        });
        assert!((lockstep.t_run_s(4_000_000_000) - 1.0).abs() < 1e-12);
    }
}
