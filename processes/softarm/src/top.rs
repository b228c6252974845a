//! `softarm top`: a live view of a running pipeline (ratatui on crossterm), or one frame as
//! plain text (`--once`).
//!
//! What it shows, every refresh (`--interval`):
//! - each stage of the pipeline (the launcher's stages) with its node's pid, its state and its
//!   CPU % over the last refresh (from `/proc/<pid>/stat`, user + system time, in 1/100 s
//!   ticks, as Linux reports them): `running`; `safe` (pressure-io writing its safe pressures,
//!   or the smc sending its safe command); `stale` (the estimator predicting without a fresh
//!   frame, or a stage whose output service had no sample in the refresh); `down` (no live
//!   node: stopped, crashed, or being restarted by the launcher);
//! - each open service's rate (samples received by top per second of wall time in the last
//!   refresh) and lost samples (gaps in the sequence numbers top received since it started);
//! - the latency p50/p99 of each hop of the critical path, from pressure-io's latest
//!   `softarm/latency` summary;
//! - the tip error: the distance of the tip (the simulated rig's true tip, else the
//!   estimator's estimate) from the setpoint for the same time, now and its mean over every
//!   sample top saw;
//! - the six chamber pressures written by pressure-io (`softarm/applied`) as bars between the
//!   limits of `--config` (`arm.p_min_pa`, `arm.p_max_pa`), with the command's saturation and
//!   pressure-io's clamping;
//! - the safe state and its reason (from the flags of `softarm/applied` and
//!   `softarm/command`);
//! - the scenario's progress: time since the run's start (pre-roll included) of the newest
//!   stamp, against the pre-roll plus the duration, both read from a stage's command line and
//!   environment (`--scenario`, `--duration`, `SOFTARM_EPOCH_NS`).
//!
//! top reads the services with subscribers of its own, drained every 50 ms (it waits on its
//! node or on the terminal's input in between: no busy poll, and the pipeline's publishers
//! never wake it), so that their buffers (256 samples of `softarm/marker`) do not overflow
//! even in a lockstep run at several times real time; lost samples are then the pipeline's.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use ratatui::Terminal;
use ratatui::backend::{Backend, TestBackend};
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph};
use softarm::config::Params;
use softarm::msg::{
    AppliedPressure, CHAMBERS, LatencyStage, LatencySummary, PressureCommand, StateEstimate,
};
use softarm::pipeline::STAGES;
use softarm::services::{
    AppliedService, Bus, CommandService, GoalService, GoalStatusService, HeartbeatService,
    LatencyService, MarkerService, RigService, RunConfig, ServiceSpec, SetpointService,
    StateService, Subscription,
};
use softarm::topics::Topic;

use crate::topics::{LiveNode, PrefixArgs, exists, live_nodes, running_prefixes};

/// Arguments of `softarm top`.
#[derive(Debug, Args)]
pub struct TopArgs {
    #[command(flatten)]
    prefix: PrefixArgs,
    /// Print one frame as plain text (after one refresh interval of samples) and exit, instead
    /// of the live view.
    #[arg(long)]
    once: bool,
    /// Refresh interval of the view (and the time `--once` collects samples), s, 0.1 to 5.
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    interval: f64,
    /// Width of the `--once` frame, columns.
    #[arg(long, value_name = "N", default_value_t = 100)]
    width: u16,
}

/// A stage's row.
#[derive(Debug, Clone, PartialEq)]
pub struct StageRow {
    /// Stage (binary) name.
    pub name: String,
    /// Its node's pid, if it has a live node.
    pub pid: Option<i32>,
    /// `running`, `safe`, `stale` or `down`.
    pub state: &'static str,
    /// CPU use over the last refresh, % of one CPU.
    pub cpu_pct: Option<f64>,
}

/// A service's row.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceRow {
    /// The service.
    pub topic: Topic,
    /// Samples per second received in the last refresh.
    pub rate_hz: f64,
    /// Samples lost (sequence gaps) since top started.
    pub lost: u64,
    /// Samples received since top started.
    pub received: u64,
}

/// The scenario's progress.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Scenario name.
    pub scenario: String,
    /// `lockstep` or `realtime`.
    pub clock: String,
    /// Time since the run's start (pre-roll included) of the newest stamp, s.
    pub elapsed_s: f64,
    /// Pre-roll plus duration, s.
    pub total_s: f64,
}

/// Everything one frame shows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Snapshot {
    /// The run's prefix.
    pub prefix: String,
    /// The stages.
    pub stages: Vec<StageRow>,
    /// The open services.
    pub services: Vec<ServiceRow>,
    /// pressure-io's latest latency summary.
    pub latency: Option<LatencySummary>,
    /// Tip error of the newest sample, m.
    pub tip_error_m: Option<f64>,
    /// Mean tip error over every sample seen, m.
    pub tip_error_mean_m: Option<f64>,
    /// Where the tip comes from: `rig (truth)` or `estimate`.
    pub tip_source: &'static str,
    /// The pressures written, Pa.
    pub pressures_pa: Option<[f64; CHAMBERS]>,
    /// Limits of the pressures, Pa.
    pub limits_pa: (f64, f64),
    /// The newest command saturated.
    pub saturated: bool,
    /// pressure-io clamped the newest command.
    pub clamped: bool,
    /// The safe state's reason, if safe.
    pub safe_reason: Option<String>,
    /// The scenario's progress.
    pub progress: Option<Progress>,
}

/// A subscriber of one service with its counts.
struct Tap<S: ServiceSpec> {
    sub: Subscription<S>,
    last: Option<S::Payload>,
    in_refresh: u64,
    rate_hz: f64,
}

impl<S: ServiceSpec> Tap<S> {
    fn open(bus: &Bus, cfg: &RunConfig, t: Topic) -> anyhow::Result<Option<Self>> {
        if !exists(cfg, t)? {
            return Ok(None);
        }
        Ok(Some(Self {
            sub: bus.open_subscription::<S>()?,
            last: None,
            in_refresh: 0,
            rate_hz: 0.0,
        }))
    }

    /// Takes every buffered sample, calling `each` on it.
    fn drain(&mut self, mut each: impl FnMut(&S::Payload)) -> anyhow::Result<()> {
        while let Some(p) = self.sub.try_receive()? {
            each(&p);
            self.last = Some(p);
            self.in_refresh += 1;
        }
        Ok(())
    }

    fn end_refresh(&mut self, dt_s: f64) {
        self.rate_hz = if dt_s > 0.0 {
            self.in_refresh as f64 / dt_s
        } else {
            0.0
        };
        self.in_refresh = 0;
    }

    fn row(&self, topic: Topic) -> ServiceRow {
        let loss = self.sub.loss();
        ServiceRow {
            topic,
            rate_hz: self.rate_hz,
            lost: loss.lost(),
            received: loss.received(),
        }
    }
}

/// The live monitor of one run.
struct Monitor {
    // Ports before the node: dropped first.
    marker: Option<Tap<MarkerService>>,
    state: Option<Tap<StateService>>,
    setpoint: Option<Tap<SetpointService>>,
    command: Option<Tap<CommandService>>,
    applied: Option<Tap<AppliedService>>,
    rig: Option<Tap<RigService>>,
    latency: Option<Tap<LatencyService>>,
    heartbeat: Option<Tap<HeartbeatService>>,
    goal: Option<Tap<GoalService>>,
    goal_status: Option<Tap<GoalStatusService>>,
    bus: Bus,
    cfg: RunConfig,
    limits_pa: (f64, f64),
    /// Desired tip positions by setpoint time (setpoints are published ahead of their time).
    desired: VecDeque<(u64, [f64; 3])>,
    error_sum: f64,
    error_n: u64,
    error_now: Option<f64>,
    cpu: BTreeMap<i32, u64>,
    last_refresh: Instant,
    progress_plan: Option<(String, String, f64, u64)>,
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Total user + system time of a process, in clock ticks, from `/proc/<pid>/stat`.
fn cpu_ticks(pid: i32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of the file are utime and stime: 12 and 13 after the name.
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// How often the subscribers are drained between two frames: at most 200 samples of a 1 kHz
/// service at 4 times real time (a lockstep run), within the smallest buffer (256).
const DRAIN: Duration = Duration::from_millis(50);

/// Linux's USER_HZ (the unit of `/proc/<pid>/stat` times): 100 on every Linux ABI.
const USER_HZ: f64 = 100.0;

/// A stage's `--flag value` from its command line.
fn flag_of(args: &[String], flag: &str) -> Option<String> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1).cloned())
}

/// The scenario, clock, total run time (s) and epoch (ns) of a run, from the command line and
/// environment of its stage `pid`.
fn plan_of(pid: i32) -> Option<(String, String, f64, u64)> {
    let split = |bytes: Vec<u8>| -> Vec<String> {
        bytes
            .split(|b| *b == 0)
            .map(|s| String::from_utf8_lossy(s).into_owned())
            .collect()
    };
    let args = split(std::fs::read(format!("/proc/{pid}/cmdline")).ok()?);
    let env = split(std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default());
    let scenario = flag_of(&args, "--scenario").unwrap_or_else(|| "reach".into());
    let clock = flag_of(&args, "--clock").unwrap_or_else(|| "realtime".into());
    let duration = match flag_of(&args, "--duration").and_then(|d| d.parse::<f64>().ok()) {
        Some(d) => d,
        None => {
            let sc = if scenario.ends_with(".toml") {
                softarm::scenario::Scenario::load(std::path::Path::new(&scenario)).ok()?
            } else {
                softarm::scenario::Scenario::load_named(&scenario).ok()?
            };
            sc.duration_s
        }
    };
    let epoch = if clock == "lockstep" {
        0
    } else {
        env.iter()
            .find_map(|e| e.strip_prefix(&format!("{}=", softarm::pipeline::EPOCH_ENV)))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    Some((scenario, clock, softarm::sim::PREROLL_S + duration, epoch))
}

impl Monitor {
    fn open(cfg: RunConfig, params: &Params) -> anyhow::Result<Self> {
        let bus = Bus::new("softarm-top", &cfg)?;
        Ok(Self {
            marker: Tap::open(&bus, &cfg, Topic::Marker)?,
            state: Tap::open(&bus, &cfg, Topic::State)?,
            setpoint: Tap::open(&bus, &cfg, Topic::Setpoint)?,
            command: Tap::open(&bus, &cfg, Topic::Command)?,
            applied: Tap::open(&bus, &cfg, Topic::Applied)?,
            rig: Tap::open(&bus, &cfg, Topic::Rig)?,
            latency: Tap::open(&bus, &cfg, Topic::Latency)?,
            heartbeat: Tap::open(&bus, &cfg, Topic::Heartbeat)?,
            goal: Tap::open(&bus, &cfg, Topic::Goal)?,
            goal_status: Tap::open(&bus, &cfg, Topic::GoalStatus)?,
            bus,
            cfg,
            limits_pa: (params.arm.p_min_pa, params.arm.p_max_pa),
            desired: VecDeque::new(),
            error_sum: 0.0,
            error_n: 0,
            error_now: None,
            cpu: BTreeMap::new(),
            last_refresh: Instant::now(),
            progress_plan: None,
        })
    }

    /// Records the tip error of a tip at `t_ns`, against the setpoint of that time.
    fn score(&mut self, t_ns: u64, tip: [f64; 3]) {
        while self.desired.len() > 1 && self.desired[1].0 <= t_ns {
            self.desired.pop_front();
        }
        if let Some(&(t, x_d)) = self.desired.front()
            && t <= t_ns
        {
            let e = distance(tip, x_d);
            self.error_now = Some(e);
            self.error_sum += e;
            self.error_n += 1;
        }
    }

    /// Takes every sample that came since the last refresh and makes the frame's snapshot.
    /// Takes every sample that came since the last drain (every [`DRAIN`], so that no
    /// subscriber's buffer overflows, also in a lockstep run several times faster than real
    /// time).
    fn drain(&mut self) -> anyhow::Result<()> {
        if let Some(t) = &mut self.setpoint {
            let mut got = Vec::new();
            t.drain(|s| got.push((s.t_setpoint_ns, s.x_d_m)))?;
            self.desired.extend(got);
            // Bound the queue: setpoints lead by at most 1024.
            while self.desired.len() > 4096 {
                self.desired.pop_front();
            }
        }
        let mut tips: Vec<(u64, [f64; 3])> = Vec::new();
        if let Some(t) = &mut self.rig {
            t.drain(|r| tips.push((r.t_ns, r.tip_position_m)))?;
            if let Some(t) = &mut self.state {
                t.drain(|_| {})?;
            }
        } else if let Some(t) = &mut self.state {
            t.drain(|s| tips.push((s.t_state_ns, s.tip_position_m)))?;
        }
        for (t, tip) in tips {
            self.score(t, tip);
        }
        for t in [&mut self.marker].into_iter().flatten() {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.command {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.applied {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.latency {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.heartbeat {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.goal {
            t.drain(|_| {})?;
        }
        if let Some(t) = &mut self.goal_status {
            t.drain(|_| {})?;
        }

        Ok(())
    }

    /// Drains, and makes the frame's snapshot (rates over the time since the last snapshot).
    fn refresh(&mut self) -> anyhow::Result<Snapshot> {
        self.drain()?;
        let tip_source = if self.rig.is_some() {
            "rig (truth)"
        } else {
            "estimate"
        };
        let dt_s = self.last_refresh.elapsed().as_secs_f64();
        self.last_refresh = Instant::now();
        let mut services = Vec::new();
        macro_rules! each_tap {
            ($($field:ident: $topic:expr),*) => {
                $(if let Some(t) = &mut self.$field {
                    t.end_refresh(dt_s);
                    services.push(t.row($topic));
                })*
            };
        }
        each_tap!(marker: Topic::Marker, state: Topic::State, setpoint: Topic::Setpoint,
            command: Topic::Command, applied: Topic::Applied, rig: Topic::Rig,
            latency: Topic::Latency, heartbeat: Topic::Heartbeat, goal: Topic::Goal,
            goal_status: Topic::GoalStatus);

        let nodes: Vec<LiveNode> = live_nodes(&self.cfg)?.into_values().collect();
        let rate = |topic: Topic| {
            services
                .iter()
                .find(|s| s.topic == topic)
                .map(|s| s.rate_hz)
        };
        let last_applied = self.applied.as_ref().and_then(|t| t.last);
        let last_command = self.command.as_ref().and_then(|t| t.last);
        let last_state = self.state.as_ref().and_then(|t| t.last);
        let mut stages = Vec::new();
        for name in STAGES {
            let node = nodes.iter().find(|n| n.name == name);
            let pid = node.and_then(|n| n.pid);
            let output = match name {
                "camera-sim" => Some(Topic::Marker),
                "estimator" => Some(Topic::State),
                "feedforward" => Some(Topic::Setpoint),
                "smc" => Some(Topic::Command),
                "pressure-io" => Some(Topic::Applied),
                "rig-sim" => Some(Topic::Rig),
                _ => None,
            };
            let safe = (name == "pressure-io"
                && last_applied.is_some_and(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0))
                || (name == "smc"
                    && last_command.is_some_and(|c| c.flags & PressureCommand::FLAG_SAFE != 0));
            let stale = (name == "estimator"
                && last_state.is_some_and(|s| s.flags & StateEstimate::FLAG_STALE != 0))
                || output.and_then(rate).is_some_and(|r| r == 0.0);
            let state = if node.is_none() {
                "down"
            } else if safe {
                "safe"
            } else if stale {
                "stale"
            } else {
                "running"
            };
            let cpu_pct = pid.and_then(|p| {
                let now = cpu_ticks(p)?;
                let before = self.cpu.insert(p, now)?;
                (dt_s > 0.0).then(|| (now.saturating_sub(before)) as f64 / USER_HZ / dt_s * 100.0)
            });
            stages.push(StageRow {
                name: name.to_string(),
                pid,
                state,
                cpu_pct,
            });
        }
        if self.progress_plan.is_none() {
            self.progress_plan = stages.iter().filter_map(|s| s.pid).find_map(plan_of);
        }
        let newest_ns = [
            self.rig.as_ref().and_then(|t| t.last.map(|r| r.t_ns)),
            last_command.map(|c| c.t_ns),
        ]
        .into_iter()
        .flatten()
        .max();
        let progress = self
            .progress_plan
            .as_ref()
            .and_then(|(sc, clock, total, epoch)| {
                newest_ns.map(|t| Progress {
                    scenario: sc.clone(),
                    clock: clock.clone(),
                    elapsed_s: t.saturating_sub(*epoch) as f64 * 1e-9,
                    total_s: *total,
                })
            });
        Ok(Snapshot {
            prefix: self.cfg.prefix().to_string(),
            stages,
            services,
            latency: self.latency.as_ref().and_then(|t| t.last),
            tip_error_m: self.error_now,
            tip_error_mean_m: (self.error_n > 0).then(|| self.error_sum / self.error_n as f64),
            tip_source,
            pressures_pa: last_applied
                .filter(AppliedPressure::was_written)
                .map(|a| a.pressures_pa),
            limits_pa: self.limits_pa,
            saturated: last_command.is_some_and(|c| c.flags & PressureCommand::FLAG_SATURATED != 0),
            clamped: last_applied.is_some_and(|a| a.flags & AppliedPressure::FLAG_CLAMPED != 0),
            safe_reason: safe_reason(last_applied.as_ref(), last_command.as_ref()),
            progress,
        })
    }
}

/// Why the arm is in its safe state (from pressure-io's and the smc's flags), if it is.
pub fn safe_reason(a: Option<&AppliedPressure>, c: Option<&PressureCommand>) -> Option<String> {
    let mut why = Vec::new();
    let safe = a.is_some_and(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0);
    if let Some(a) = a {
        for (bit, text) in [
            (AppliedPressure::FLAG_STALE_COMMAND, "command too old"),
            (
                AppliedPressure::FLAG_DEVICE_FAULT,
                "valve controller not answering",
            ),
            (
                AppliedPressure::FLAG_DEVICE_FALLBACK,
                "valve controller in its own fallback",
            ),
            (
                AppliedPressure::FLAG_HELD,
                "holding the valves (no command yet)",
            ),
            (AppliedPressure::FLAG_RAMP, "ramping"),
        ] {
            if a.flags & bit != 0 {
                why.push(text);
            }
        }
    }
    let command_safe = c.is_some_and(|c| c.flags & PressureCommand::FLAG_SAFE != 0);
    if command_safe {
        why.push("smc sends its safe command (no valid estimate or setpoint)");
    }
    if !safe && !command_safe {
        return None;
    }
    let head = if safe {
        "pressure-io safe state"
    } else {
        "smc safe command"
    };
    Some(if why.is_empty() {
        head.to_string()
    } else {
        format!("{head}: {}", why.join("; "))
    })
}

/// A bar of `width` cells for `v` between `lo` and `hi`.
pub fn bar(v: f64, lo: f64, hi: f64, width: usize) -> String {
    let frac = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let full = (frac * width as f64).round() as usize;
    format!("{}{}", "#".repeat(full), ".".repeat(width - full))
}

/// The frame's lines.
pub fn lines(s: &Snapshot) -> Vec<Line<'static>> {
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let mut out: Vec<Line> = Vec::new();
    out.push(Line::from(Span::styled(
        format!("softarm top: prefix {}", s.prefix),
        bold,
    )));
    match &s.progress {
        Some(p) => out.push(Line::from(format!(
            "scenario {} ({}): {:.1} s of {:.1} s ({:.0} %, pre-roll included)",
            p.scenario,
            p.clock,
            p.elapsed_s,
            p.total_s,
            (p.elapsed_s / p.total_s * 100.0).clamp(0.0, 100.0)
        ))),
        None => out.push(Line::from(
            "scenario: unknown (no stage's command line or no sample yet)",
        )),
    }
    let safe_style = if s.safe_reason.is_some() {
        Style::default().fg(Color::Red).add_modifier(Modifier::BOLD)
    } else {
        Style::default().fg(Color::Green)
    };
    out.push(Line::from(Span::styled(
        format!("safe state: {}", s.safe_reason.as_deref().unwrap_or("no")),
        safe_style,
    )));
    out.push(Line::from(""));
    out.push(Line::from(Span::styled(
        format!("{:<14} {:>8} {:<8} {:>6}", "stage", "pid", "state", "CPU %"),
        bold,
    )));
    for st in &s.stages {
        let color = match st.state {
            "running" => Color::Green,
            "down" => Color::Red,
            _ => Color::Yellow,
        };
        out.push(Line::from(vec![
            Span::raw(format!(
                "{:<14} {:>8} ",
                st.name,
                st.pid.map_or("-".to_string(), |p| p.to_string())
            )),
            Span::styled(format!("{:<8}", st.state), Style::default().fg(color)),
            Span::raw(format!(
                " {:>6}",
                st.cpu_pct.map_or("-".to_string(), |c| format!("{c:.1}"))
            )),
        ]));
    }
    out.push(Line::from(""));
    out.push(Line::from(Span::styled(
        format!(
            "{:<20} {:>10} {:>10} {:>8}",
            "service", "rate Hz", "received", "lost"
        ),
        bold,
    )));
    for r in &s.services {
        out.push(Line::from(format!(
            "{:<20} {:>10.1} {:>10} {:>8}",
            r.topic.name(),
            r.rate_hz,
            r.received,
            r.lost
        )));
    }
    out.push(Line::from(""));
    match &s.latency {
        Some(l) => {
            out.push(Line::from(Span::styled(
                format!(
                    "{:<44} {:>9} {:>9}  (summary {}, {} commands)",
                    "latency", "p50 us", "p99 us", l.seq, l.count
                ),
                bold,
            )));
            for stage in LatencyStage::ALL {
                let p = l.stage(stage);
                out.push(Line::from(format!(
                    "{:<44} {:>9.1} {:>9.1}",
                    stage.label(),
                    p.p50_ns as f64 * 1e-3,
                    p.p99_ns as f64 * 1e-3
                )));
            }
        }
        None => out.push(Line::from(format!(
            "latency: no summary on {} yet",
            LatencyService::NAME
        ))),
    }
    out.push(Line::from(""));
    let mm = |e: Option<f64>| e.map_or("-".to_string(), |e| format!("{:.2} mm", e * 1e3));
    out.push(Line::from(format!(
        "tip error ({}): now {}, mean {}",
        s.tip_source,
        mm(s.tip_error_m),
        mm(s.tip_error_mean_m)
    )));
    let (lo, hi) = s.limits_pa;
    out.push(Line::from(Span::styled(
        format!(
            "pressures, MPa (limits {:.2} .. {:.2}){}{}",
            lo * 1e-6,
            hi * 1e-6,
            if s.saturated {
                ", command SATURATED"
            } else {
                ""
            },
            if s.clamped {
                ", CLAMPED by pressure-io"
            } else {
                ""
            }
        ),
        bold,
    )));
    match s.pressures_pa {
        Some(p) => {
            for (i, v) in p.iter().enumerate() {
                let at_limit = *v <= lo || *v >= hi;
                let style = if at_limit {
                    Style::default().fg(Color::Red)
                } else {
                    Style::default()
                };
                out.push(Line::from(vec![
                    Span::raw(format!("p{} {:>5.3} |", i + 1, v * 1e-6)),
                    Span::styled(bar(*v, lo, hi, 40), style),
                    Span::raw(format!("|{}", if at_limit { " at limit" } else { "" })),
                ]));
            }
        }
        None => out.push(Line::from("no pressures written yet")),
    }
    out
}

/// Draws the frame of `s` on `terminal`.
pub fn draw<B: Backend>(terminal: &mut Terminal<B>, s: &Snapshot) -> anyhow::Result<()>
where
    B::Error: Send + Sync + 'static,
{
    let text = lines(s);
    terminal.draw(|f| {
        let area = f.area();
        let block = Block::default()
            .borders(Borders::ALL)
            .title(" softarm top (q to quit) ");
        f.render_widget(Paragraph::new(text).block(block), area);
    })?;
    Ok(())
}

/// The frame of `s` as plain text, `width` columns wide, without trailing spaces.
pub fn plain(s: &Snapshot, width: u16) -> anyhow::Result<String> {
    let height = u16::try_from(lines(s).len() + 2).unwrap_or(u16::MAX);
    let mut terminal = Terminal::new(TestBackend::new(width, height))?;
    draw(&mut terminal, s)?;
    Ok(buffer_text(
        terminal.backend().buffer(),
        Rect::new(0, 0, width, height),
    ))
}

/// The text of a buffer's area, a line per row, trailing spaces trimmed.
pub fn buffer_text(buf: &ratatui::buffer::Buffer, area: Rect) -> String {
    let mut out = String::new();
    for y in area.top()..area.bottom() {
        let mut line = String::new();
        for x in area.left()..area.right() {
            line.push_str(buf[(x, y)].symbol());
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// `softarm top`.
pub fn run(params: &Params, args: &TopArgs) -> anyhow::Result<()> {
    if !(args.interval.is_finite() && (0.1..=5.0).contains(&args.interval)) {
        bail!("--interval must be 0.1 to 5 s, not {}", args.interval);
    }
    if args.prefix.prefix.is_none() && std::env::var_os(softarm::services::PREFIX_ENV).is_none() {
        let running = running_prefixes();
        if running.len() != 1 {
            if running.is_empty() {
                bail!("no softarm pipeline is running on this machine");
            }
            println!("running pipelines (choose one with --prefix):");
            for p in running {
                println!("  {p}");
            }
            return Ok(());
        }
    }
    let cfg = crate::topics::find_run(&args.prefix)?;
    let mut m = Monitor::open(cfg, params)?;
    let interval = Duration::from_secs_f64(args.interval);
    if args.once {
        // Two refreshes: the first starts the CPU counters and the rates' window.
        m.refresh()?;
        let until = Instant::now() + interval;
        while Instant::now() < until {
            let left = until.saturating_duration_since(Instant::now());
            if m.bus.node().wait(left.min(DRAIN)).is_err() {
                return Ok(());
            }
            m.drain()?;
        }
        let s = m.refresh()?;
        print!("{}", plain(&s, args.width)?);
        return Ok(());
    }
    let mut terminal = ratatui::try_init().context("starting the terminal UI")?;
    let result = live(&mut m, &mut terminal, interval);
    ratatui::try_restore().context("restoring the terminal")?;
    result
}

fn live(
    m: &mut Monitor,
    terminal: &mut ratatui::DefaultTerminal,
    interval: Duration,
) -> anyhow::Result<()> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    loop {
        let s = m.refresh()?;
        draw(terminal, &s)?;
        let until = Instant::now() + interval;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            // Waits on the terminal's input, draining the subscribers every DRAIN.
            let ready = event::poll(left.min(DRAIN))?;
            m.drain()?;
            if ready
                && let Event::Key(k) = event::read()?
                && (matches!(k.code, KeyCode::Char('q') | KeyCode::Esc)
                    || (k.code == KeyCode::Char('c')
                        && k.modifiers.contains(KeyModifiers::CONTROL)))
            {
                return Ok(());
            }
        }
        if m.bus.node().wait(Duration::ZERO).is_err() {
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot() -> Snapshot {
        let mut latency = LatencySummary {
            seq: 4,
            count: 5000,
            ..LatencySummary::default()
        };
        latency.stage_ns[LatencyStage::CriticalPath.index()] = [45_400, 63_200, 90_000, 100_000];
        Snapshot {
            prefix: "run_1_".into(),
            stages: vec![
                StageRow {
                    name: "smc".into(),
                    pid: Some(4242),
                    state: "running",
                    cpu_pct: Some(12.5),
                },
                StageRow {
                    name: "camera-sim".into(),
                    pid: None,
                    state: "down",
                    cpu_pct: None,
                },
            ],
            services: vec![ServiceRow {
                topic: Topic::Command,
                rate_hz: 1000.0,
                lost: 3,
                received: 5000,
            }],
            latency: Some(latency),
            tip_error_m: Some(0.0021),
            tip_error_mean_m: Some(0.0015),
            tip_source: "rig (truth)",
            pressures_pa: Some([0.0, 3.0e5, 6.0e5, 1.2e6, 0.9e5, 1.0e5]),
            limits_pa: (0.0, 1.2e6),
            saturated: true,
            clamped: false,
            safe_reason: None,
            progress: Some(Progress {
                scenario: "reach".into(),
                clock: "lockstep".into(),
                elapsed_s: 6.5,
                total_s: 13.0,
            }),
        }
    }

    #[test]
    fn frame_shows_every_part_on_a_test_backend() {
        let s = snapshot();
        let mut terminal = Terminal::new(TestBackend::new(100, 40)).expect("terminal");
        draw(&mut terminal, &s).expect("draw");
        let text = buffer_text(terminal.backend().buffer(), Rect::new(0, 0, 100, 40));
        for part in [
            "softarm top: prefix run_1_",
            "scenario reach (lockstep): 6.5 s of 13.0 s (50 %",
            "safe state: no",
            "smc                4242 running    12.5",
            "camera-sim            - down          -",
            "softarm/command          1000.0       5000        3",
            "camera publish -> written (critical path)         45.4      63.2",
            "tip error (rig (truth)): now 2.10 mm, mean 1.50 mm",
            "pressures, MPa (limits 0.00 .. 1.20), command SATURATED",
            "p3 0.600 |####################....................|",
            "p4 1.200 |########################################| at limit",
        ] {
            assert!(text.contains(part), "`{part}` missing in:\n{text}");
        }
        // The frame's border and title.
        assert!(text.starts_with("┌ softarm top (q to quit) "), "{text}");
    }

    #[test]
    fn plain_frame_has_one_row_per_line_and_the_border() {
        let s = snapshot();
        let text = plain(&s, 100).expect("plain");
        assert_eq!(text.lines().count(), lines(&s).len() + 2);
        assert!(text.lines().all(|l| l.chars().count() <= 100));
        assert!(text.contains("│softarm top: prefix run_1_"), "{text}");
    }

    #[test]
    fn safe_reason_names_the_flags() {
        let a = AppliedPressure {
            flags: AppliedPressure::FLAG_SAFE_STATE | AppliedPressure::FLAG_STALE_COMMAND,
            ..AppliedPressure::default()
        };
        assert_eq!(
            safe_reason(Some(&a), None).as_deref(),
            Some("pressure-io safe state: command too old")
        );
        assert_eq!(safe_reason(Some(&AppliedPressure::default()), None), None);
        let c = PressureCommand {
            flags: PressureCommand::FLAG_SAFE,
            ..PressureCommand::default()
        };
        assert!(
            safe_reason(None, Some(&c))
                .is_some_and(|r| r.starts_with("smc safe command: smc sends its safe command"))
        );
    }

    #[test]
    fn bars_fill_between_the_limits() {
        assert_eq!(bar(0.5, 0.0, 1.0, 4), "##..");
        assert_eq!(bar(-1.0, 0.0, 1.0, 4), "....");
        assert_eq!(bar(2.0, 0.0, 1.0, 4), "####");
    }

    #[test]
    fn cpu_ticks_of_this_process() {
        let pid = i32::try_from(std::process::id()).expect("pid");
        assert!(cpu_ticks(pid).is_some());
        assert_eq!(cpu_ticks(-1), None);
    }

    #[test]
    fn flags_are_read_from_a_command_line() {
        let a: Vec<String> = ["smc", "--scenario", "contact", "--duration", "2"]
            .map(String::from)
            .to_vec();
        assert_eq!(flag_of(&a, "--scenario").as_deref(), Some("contact"));
        assert_eq!(flag_of(&a, "--clock"), None);
    }
}
