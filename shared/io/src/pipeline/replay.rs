//! From a recorder's log back to the ticks of a run ([`TickRecord`], the records of the
//! in-process simulation), and the latency of the critical path from the per-hop stamps.
//!
//! Lockstep: every sample is keyed by its tick (`RigState.t_ns`, `Setpoint.t_setpoint_ns`,
//! `PressureCommand.t_tick_ns`, `StateEstimate.t_ns`), and tick `k >= preroll` becomes the
//! record of trajectory time `(k - preroll) dt`, as [`crate::sim::run`] records it. Real time:
//! one record per command, with the latest rig state before its tick and the setpoint it used.

use std::collections::{BTreeMap, HashMap, HashSet};

use super::{Clock, PipelineError, Result, TickPlan, convert};
use crate::msg::{
    AppliedPressure, MarkerSample, Percentiles, PressureCommand, RigState, Setpoint, StateEstimate,
};
use crate::record::{LogContents, PipelineHeader, Record, ServiceLoss};
use crate::sim::{PREROLL_S, TickRecord};

/// The samples of a recorder's log, by service.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// `softarm/rig`.
    pub rig: Vec<RigState>,
    /// `softarm/setpoint`.
    pub setpoints: Vec<Setpoint>,
    /// `softarm/state`.
    pub states: Vec<StateEstimate>,
    /// `softarm/command`.
    pub commands: Vec<PressureCommand>,
    /// `softarm/applied`.
    pub applied: Vec<AppliedPressure>,
    /// `softarm/marker`.
    pub markers: Vec<MarkerSample>,
    /// The recorder's loss report, if it wrote one.
    pub losses: Vec<ServiceLoss>,
}

impl Samples {
    /// Sorts the records of `log` by service.
    pub fn of(log: &LogContents) -> Self {
        let mut s = Samples::default();
        for r in &log.records {
            match r {
                Record::Rig(x) => s.rig.push(*x),
                Record::Setpoint(x) => s.setpoints.push(*x),
                Record::State(x) => s.states.push(*x),
                Record::Command(x) => s.commands.push(*x),
                Record::Applied(x) => s.applied.push(*x),
                Record::Marker(x) => s.markers.push(*x),
                Record::Losses(l) => s.losses.clone_from(l),
                _ => {}
            }
        }
        s
    }
}

/// The ticks of a run rebuilt from a recorder's log, and how many were incomplete.
#[derive(Debug, Clone)]
pub struct Rebuilt {
    /// One record per complete tick (lockstep) or command (real time).
    pub ticks: Vec<TickRecord>,
    /// The flags of the samples behind each of `ticks` (same length, same order).
    pub flags: Vec<TickFlags>,
    /// Lockstep ticks of the scored part for which a sample was missing (of a decimated log:
    /// of the ticks it kept).
    pub incomplete: u64,
}

/// The flag words of the samples behind one rebuilt tick (each 0 where the sample is absent).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickFlags {
    /// [`PressureCommand::flags`] of the tick's command (saturated, safe command).
    pub command: u32,
    /// [`AppliedPressure::flags`] of the write of that command, or else of the first write
    /// after it (safe state, clamped, stale command, device fault, device fallback).
    pub applied: u32,
    /// [`StateEstimate::flags`] of the estimate the command used (stale, rejected, f_xg).
    pub state: u32,
    /// [`Setpoint::flags`] of its setpoint (bound active, unreachable).
    pub setpoint: u32,
}

/// The applied pressures sorted by write time, to find the write of a command.
struct Writes<'a> {
    by_time: Vec<&'a AppliedPressure>,
    by_command: HashMap<u64, &'a AppliedPressure>,
}

impl<'a> Writes<'a> {
    fn new(applied: &'a [AppliedPressure]) -> Self {
        let mut by_time: Vec<&AppliedPressure> = applied.iter().collect();
        by_time.sort_by_key(|a| a.t_written_ns);
        let mut by_command = HashMap::new();
        for a in &by_time {
            by_command.entry(a.command_seq).or_insert(*a);
        }
        Self {
            by_time,
            by_command,
        }
    }

    /// The flags of the first write of `c`, or else of the first write at or after its
    /// publication (0 if none).
    fn flags_of(&self, c: &PressureCommand) -> u32 {
        if let Some(a) = self.by_command.get(&c.seq) {
            return a.flags;
        }
        let i = self.by_time.partition_point(|a| a.t_written_ns < c.t_ns);
        self.by_time.get(i).map_or(0, |a| a.flags)
    }
}

fn plan_of(h: &PipelineHeader) -> Result<TickPlan> {
    let plan = TickPlan::new(h.rate_hz, h.duration_s);
    if plan.preroll != h.preroll_ticks || plan.last_tick != h.last_tick {
        return Err(PipelineError::Invalid(format!(
            "log's tick plan (pre-roll {}, last {}) disagrees with its rate and duration",
            h.preroll_ticks, h.last_tick
        )));
    }
    Ok(plan)
}

/// Rebuilds the ticks of a recorder's log.
pub fn rebuild(log: &LogContents) -> Result<Rebuilt> {
    let h = log
        .pipeline()
        .ok_or_else(|| PipelineError::Invalid("not a recorder's log: no pipeline record".into()))?;
    let s = Samples::of(log);
    if h.clock == "lockstep" {
        rebuild_lockstep(h, &s, u64::from(log.decimation()))
    } else {
        Ok(rebuild_realtime(h, &s))
    }
}

/// The ticks of a lockstep log; of a decimated one (every `every`th tick kept), only the kept
/// ticks count.
fn rebuild_lockstep(h: &PipelineHeader, s: &Samples, every: u64) -> Result<Rebuilt> {
    let plan = plan_of(h)?;
    let clock = Clock::Lockstep(plan);
    let by_tick = |t: u64| plan.tick_of_ns(t);
    let rig: HashMap<u64, &RigState> = s.rig.iter().map(|r| (by_tick(r.t_ns), r)).collect();
    let sp: HashMap<u64, &Setpoint> = s
        .setpoints
        .iter()
        .map(|x| (by_tick(x.t_setpoint_ns), x))
        .collect();
    let cmd: HashMap<u64, &PressureCommand> = s
        .commands
        .iter()
        .map(|c| (by_tick(c.t_tick_ns), c))
        .collect();
    let state: HashMap<u64, &StateEstimate> =
        s.states.iter().map(|x| (by_tick(x.t_ns), x)).collect();
    let writes = Writes::new(&s.applied);
    let mut ticks = Vec::new();
    let mut flags = Vec::new();
    let mut incomplete = 0;
    for k in (plan.preroll..=plan.last_tick).filter(|k| k.is_multiple_of(every.max(1))) {
        match (rig.get(&k), sp.get(&k), cmd.get(&k)) {
            (Some(r), Some(p), Some(c)) => {
                let estimate = state.get(&k).map_or([0.0; 3], |e| {
                    let tip = convert::tip_state(e, &clock).at(plan.t_s(k));
                    [tip.x, tip.y, tip.z]
                });
                ticks.push(TickRecord::from_samples(plan.t_run_s(k), r, p, c, estimate));
                flags.push(TickFlags {
                    command: c.flags,
                    applied: writes.flags_of(c),
                    state: state.get(&k).map_or(0, |e| e.flags),
                    setpoint: p.flags,
                });
            }
            _ => incomplete += 1,
        }
    }
    Ok(Rebuilt {
        ticks,
        flags,
        incomplete,
    })
}

fn rebuild_realtime(h: &PipelineHeader, s: &Samples) -> Rebuilt {
    let clock = Clock::Realtime {
        epoch_ns: h.run_start_ns,
    };
    let mut rig = s.rig.clone();
    rig.sort_by_key(|r| r.t_ns);
    let mut states = s.states.clone();
    states.sort_by_key(|r| r.t_ns);
    let sp: HashMap<u64, &Setpoint> = s.setpoints.iter().map(|x| (x.seq, x)).collect();
    let writes = Writes::new(&s.applied);
    let mut ticks = Vec::new();
    let mut flags = Vec::new();
    for c in &s.commands {
        let t_run = clock.secs(c.t_tick_ns) - PREROLL_S;
        if t_run < 0.0 || t_run > h.duration_s {
            continue;
        }
        let r = rig.partition_point(|r| r.t_ns <= c.t_tick_ns);
        let (Some(r), Some(p)) = (r.checked_sub(1).map(|i| &rig[i]), sp.get(&c.setpoint_seq))
        else {
            continue;
        };
        let e = states.partition_point(|x| x.t_ns <= c.t_ns).checked_sub(1);
        let estimate = e.map_or([0.0; 3], |i| {
            let tip = convert::tip_state(&states[i], &clock).at(clock.secs(c.t_tick_ns));
            [tip.x, tip.y, tip.z]
        });
        ticks.push(TickRecord::from_samples(t_run, r, p, c, estimate));
        flags.push(TickFlags {
            command: c.flags,
            applied: writes.flags_of(c),
            state: e.map_or(0, |i| states[i].flags),
            setpoint: p.flags,
        });
    }
    Rebuilt {
        ticks,
        flags,
        incomplete: 0,
    }
}

/// Latency of the critical path, from the stamps of the applied pressures and their commands.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LatencyReport {
    /// Frames whose first written command was measured.
    pub frames: usize,
    /// Frame capture to pressures written (includes the camera's own transport delay).
    pub capture_to_written: Percentiles,
    /// Camera publish to pressures written: the pipeline's share (estimator, smc, pressure-io).
    pub camera_to_written: Percentiles,
}

/// Percentiles (nearest rank) of `v`, ns.
pub fn percentiles(v: &mut [u64]) -> Percentiles {
    if v.is_empty() {
        return Percentiles::default();
    }
    v.sort_unstable();
    let rank = |p: f64| {
        let i = ((p / 100.0) * v.len() as f64).ceil() as usize;
        v[i.clamp(1, v.len()) - 1]
    };
    Percentiles {
        p50_ns: rank(50.0),
        p99_ns: rank(99.0),
        p999_ns: rank(99.9),
        max_ns: v[v.len() - 1],
    }
}

/// The latency of each frame's first written command: capture to write and camera publish to
/// write. In a lockstep run the stamps are simulated time.
pub fn latency(log: &LogContents) -> LatencyReport {
    let s = Samples::of(log);
    let commands: BTreeMap<u64, &PressureCommand> = s.commands.iter().map(|c| (c.seq, c)).collect();
    let mut seen = HashSet::new();
    let mut capture = Vec::new();
    let mut camera = Vec::new();
    for a in &s.applied {
        if a.t_capture_ns == 0 || a.flags & AppliedPressure::FLAG_SAFE_STATE != 0 {
            continue;
        }
        if !seen.insert(a.frame_seq) {
            continue;
        }
        capture.push(a.t_written_ns.saturating_sub(a.t_capture_ns));
        if let Some(c) = commands.get(&a.command_seq) {
            camera.push(a.t_written_ns.saturating_sub(c.t_camera_publish_ns));
        }
    }
    LatencyReport {
        frames: capture.len(),
        capture_to_written: percentiles(&mut capture),
        camera_to_written: percentiles(&mut camera),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let mut v: Vec<u64> = (1..=100).rev().collect();
        let p = percentiles(&mut v);
        assert_eq!(
            (p.p50_ns, p.p99_ns, p.p999_ns, p.max_ns),
            (50, 99, 100, 100)
        );
        assert_eq!(percentiles(&mut []), Percentiles::default());
    }
}
