//! `pressure-io`: the only process that talks to the actuators. Clamps every command of
//! `softarm/command` to [p_min, p_max] itself (counting clamps), writes it to its backend and
//! reports what it wrote on `softarm/applied`; goes to safe pressures when commands stop.

mod latency;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use softarm::msg::{AppliedPressure, CHAMBERS, PressureCommand};
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup};
use softarm::services::{AppliedService, CommandService, LatencyService, Sender};

use crate::latency::LatencyReport;

mod serial;
mod watchdog;
use watchdog::{CommandWatch, Verdict};

/// The actuator backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// Publish on softarm/applied for rig-sim (the simulated valves).
    Sim,
    /// The valve microcontroller on a serial port ([serial] of the rig file; protocol in
    /// README.md), real time only; publishes the measured pressures it reads back.
    Serial,
}

/// The pressure I/O: clamps each command of softarm/command to the arm's [p_min, p_max]
/// (launch/arm.toml), counts the clamped chambers, writes the pressures to the backend and
/// publishes them on softarm/applied.
///
/// Safe state (real time): it starts in it, and writes the safe pressures (--safe: hold the
/// last valid command, or a fixed pressure) flagged "safe state" when no command has arrived
/// for --command-timeout-ms, when a command is non-finite, stale (stamped more than the
/// timeout before or after now) or a safe command of the smc, and on SIGINT/SIGTERM before
/// exiting. Each outage is logged once with its cause and counted. Lockstep: one applied
/// sample per command (a NaN is clamped to p_min); exits after the last tick.
#[derive(Debug, Parser)]
#[command(name = "pressure-io", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Actuator backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// Safe pressures: `hold` (the last valid command) or a pressure in Pa for every chamber
    /// (clamped to the limits).
    #[arg(long, default_value = "hold", value_name = "hold|PA")]
    safe: String,
    /// Time without a good command after which the safe pressures are written (real time),
    /// ms; also the largest age of a command written.
    #[arg(long, default_value_t = 10, value_name = "MS")]
    command_timeout_ms: u64,
    /// Rig settings file, for --backend serial (default: launch/rig.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    rig_config: Option<PathBuf>,
    /// Period of the latency summary (published on softarm/latency and logged; once more at
    /// exit), s: wall time in real time, simulated time in lockstep.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    latency_every_s: f64,
}

/// The pressure limits, the backend and the counters.
struct Io {
    out: Sender<AppliedService>,
    p_min: f64,
    p_max: f64,
    safe_fixed: Option<f64>,
    last_valid: Option<[f64; CHAMBERS]>,
    seq: u64,
    clamps: u64,
    safe: bool,
    /// The serial backend (None: sim, publishing is the write).
    device: Option<serial::SerialBackend>,
}

impl Io {
    /// Clamps and writes one command; `now_ns` stamps the write.
    fn write(&mut self, c: &PressureCommand, now_ns: u64) -> pipeline::Result<()> {
        if let Some(d) = &mut self.device
            && d.poll_fault(now_ns)
        {
            return self.go_safe(now_ns);
        }
        let mut pressures = c.pressures_pa;
        let clamped = watchdog::clamp(&mut pressures, self.p_min, self.p_max);
        self.clamps += u64::from(clamped);
        self.last_valid = Some(pressures);
        self.safe = false;
        let mut flags = 0;
        if clamped > 0 {
            flags |= AppliedPressure::FLAG_CLAMPED;
        }
        self.publish(AppliedPressure {
            seq: self.seq,
            t_ns: now_ns,
            command_seq: c.seq,
            frame_seq: c.frame_seq,
            t_capture_ns: c.t_capture_ns,
            t_written_ns: now_ns,
            pressures_pa: pressures,
            flags,
            clamp_count: clamped,
            ..AppliedPressure::default()
        })
    }

    /// Writes the safe pressures (nothing if holding and no command ever arrived).
    fn go_safe(&mut self, now_ns: u64) -> pipeline::Result<()> {
        let pressures = match (self.safe_fixed, self.last_valid) {
            (Some(p), _) => [p.clamp(self.p_min, self.p_max); CHAMBERS],
            (None, Some(last)) => last,
            (None, None) => return Ok(()),
        };
        if !self.safe {
            tracing::info!(?pressures, "safe pressures written");
        }
        self.safe = true;
        self.publish(AppliedPressure {
            seq: self.seq,
            t_ns: now_ns,
            t_written_ns: now_ns,
            pressures_pa: pressures,
            flags: AppliedPressure::FLAG_SAFE_STATE,
            ..AppliedPressure::default()
        })
    }

    fn publish(&mut self, mut a: AppliedPressure) -> pipeline::Result<()> {
        if let Some(d) = &mut self.device {
            let safe = a.flags & AppliedPressure::FLAG_SAFE_STATE != 0;
            let r = d.write(&a.pressures_pa, safe, a.t_written_ns);
            a.measured_pa = r.measured_pa;
            if r.device_fault {
                a.flags |= AppliedPressure::FLAG_DEVICE_FAULT;
            }
            if r.device_fallback {
                a.flags |= AppliedPressure::FLAG_DEVICE_FALLBACK;
            }
        }
        self.out.send(a)?;
        self.seq += 1;
        Ok(())
    }
}

fn main() -> ExitCode {
    pipeline::main_with("pressure-io", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let safe_fixed = match cli.safe.as_str() {
        "hold" => None,
        v => Some(
            v.parse::<f64>()
                .ok()
                .filter(|p| p.is_finite())
                .with_context(|| format!("--safe must be `hold` or a pressure in Pa, got `{v}`"))?,
        ),
    };
    if !(cli.latency_every_s.is_finite() && cli.latency_every_s > 0.0) {
        bail!(
            "--latency-every-s must be a positive number of seconds, got {}",
            cli.latency_every_s
        );
    }
    let setup = RunSetup::load("pressure-io", &cli.common).context("loading the run's settings")?;
    let device = match cli.backend {
        Backend::Sim => None,
        Backend::Serial => {
            if setup.clock.is_lockstep() {
                bail!(
                    "--backend serial runs in real time only (a real device has no simulated clock)"
                );
            }
            let rig = softarm::rig::config::RigSettings::load_or_default(cli.rig_config.as_deref())
                .context("loading the rig settings")?;
            Some(serial::SerialBackend::open(&rig.serial)?)
        }
    };
    let bus = setup.bus()?;
    let commands = bus.open_receiver::<CommandService>()?;
    let mut latency = LatencyReport::new(setup.plan.dt_ns, bus.open_sender::<LatencyService>()?)?;
    let every = Duration::from_secs_f64(cli.latency_every_s);
    let mut io = Io {
        out: bus.open_sender::<AppliedService>()?,
        p_min: setup.params.arm.p_min_pa,
        p_max: setup.params.arm.p_max_pa,
        safe_fixed,
        last_valid: None,
        seq: 0,
        clamps: 0,
        safe: false,
        device,
    };
    let mut watch = CommandWatch::new(Duration::from_millis(cli.command_timeout_ms.max(1)));
    pipeline::ready(setup.name);
    let result = match setup.clock {
        Clock::Lockstep(plan) => {
            let every_ticks = ((every.as_secs_f64() * plan.rate_hz).round() as u64).max(1);
            pipeline::wait_for(&commands, &|| "the next command".into(), |c| {
                let _span = softarm::tick_span!("pressure-io", frame_seq = c.frame_seq).entered();
                io.write(&c, c.t_tick_ns)?;
                latency.stats.record(&c, c.t_tick_ns);
                let k = plan.tick_of_ns(c.t_tick_ns);
                if k % every_ticks == every_ticks - 1 {
                    latency.publish(c.t_tick_ns)?;
                }
                Ok(k >= plan.last_tick)
            })
            .map(|_| ())
        }
        Clock::Realtime { .. } => realtime(&commands, &mut io, &mut latency, &mut watch, every),
    };
    // Stopped by a signal, an error or the end of a real-time run: leave the actuators safe.
    // (A completed lockstep run ends on its last command.)
    if !setup.clock.is_lockstep() || pipeline::stop_requested() || result.is_err() {
        io.go_safe(setup.stamp(setup.plan.last_tick))?;
    }
    // The final summary, for the launcher's table.
    if let Err(e) = latency.publish(setup.stamp(setup.plan.last_tick)) {
        tracing::warn!(error = %e, "cannot publish the final latency summary");
    }
    tracing::info!(
        written = io.seq,
        clamped_chambers = io.clamps,
        watchdog_events = watch.events(),
        "pressure-io stopped"
    );
    if let Some(d) = &io.device {
        let s = d.stats();
        tracing::info!(
            sent = s.sent,
            lost = s.lost,
            replies = s.replies,
            skipped_bytes = s.skipped_bytes,
            bad_frames = s.bad_frames,
            faults = s.faults,
            device_bad_frames = s.device_bad_frames,
            "serial link"
        );
    }
    result?;
    Ok(())
}

fn realtime(
    commands: &softarm::services::Receiver<CommandService>,
    io: &mut Io,
    latency: &mut LatencyReport,
    watch: &mut CommandWatch,
    latency_every: Duration,
) -> pipeline::Result<()> {
    let waitset = pipeline::waitset()?;
    let guard = waitset
        .attach_deadline(commands.listener(), watch.timeout())
        .map_err(pipeline::attach_error("softarm/command"))?;
    // Start (and restart after a crash) in the safe state: a fixed safe pressure is written
    // at once; `hold` writes nothing until a command arrives (the valves hold what they have).
    tracing::info!("starting in the safe state");
    io.safe = true;
    io.go_safe(pipeline::monotonic_ns())?;
    let summary_timer = waitset
        .attach_interval(latency_every)
        .map_err(pipeline::attach_error("the latency summary timer"))?;
    pipeline::run_waitset(&waitset, |id| {
        if id.has_event_from(&guard) {
            commands.drain_notifications()?;
            while let Some(c) = commands.try_receive()? {
                let _span = softarm::tick_span!("pressure-io", frame_seq = c.frame_seq).entered();
                let now = pipeline::monotonic_ns();
                match watch.judge(&c, now) {
                    Verdict::Write => {
                        io.write(&c, now)?;
                        latency.stats.record(&c, now);
                    }
                    Verdict::Safe(_) => io.go_safe(now)?,
                }
            }
        } else if id.has_missed_deadline(&guard) && watch.on_deadline(pipeline::monotonic_ns()) {
            io.go_safe(pipeline::monotonic_ns())?;
        }
        if id.has_event_from(&summary_timer) {
            latency.publish(pipeline::monotonic_ns())?;
        }
        Ok(true)
    })
}
