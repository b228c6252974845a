//! `recorder`: subscribes to every service of the run and writes every sample to a run log
//! (`record.rs`: framed, checksummed bincode), counting sequence gaps per service.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::msg::Stamped;
use softarm::pipeline::{self, Clock, CommonArgs, RunSetup};
use softarm::record::{self, LogWriter, PipelineHeader, Record, ServiceLoss};
use softarm::services::{
    AppliedService, Bus, CommandService, Events, LatencyService, ListenerOf, MarkerService,
    RigService, ServiceSpec, SetpointService, StateService, Subscription,
};
use softarm::sim::Sensing;

/// The recorder: writes every sample of softarm/{marker, state, setpoint, command, applied,
/// rig, latency} to --log as it arrives (after a header naming the scenario and the clock), and
/// at the end the samples received and lost per service (sequence gaps), also printed on
/// stderr. Read the log with `softarm report-table LOG`.
///
/// Lockstep: woken by every sample; exits once the rig state and the applied pressure of the
/// last tick are recorded. Real time: until SIGINT/SIGTERM, reading every buffered sample
/// every 10 ms (the services buffer 1 s at 1 kHz) without being woken by each one, so the
/// control loop's publishers notify only their stage. Start it first: samples published
/// before it connects are not recorded. Started by the launcher, it outlives the launcher's
/// death long enough to record pressure-io's safe pressures (up to 0.5 s, until pressure-io
/// is gone). The log is created with mode 0600 and flushed every 100 ms, so a recorder
/// killed with SIGKILL leaves a log readable up to its last complete record; --append (the
/// launcher's restart) continues such a log after that record.
#[derive(Debug, Parser)]
#[command(name = "recorder", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The log file to write.
    #[arg(long, value_name = "FILE", default_value = "softarm-run.log")]
    log: PathBuf,
    /// Continue an existing log (after a crash) instead of starting a new one: drop its
    /// incomplete tail and append; a missing file is started new.
    #[arg(long)]
    append: bool,
    /// Keep one control tick in N of the 1 kHz streams (rig, setpoint, command, applied) and
    /// every camera-rate sample (markers, state estimates, latency): a full log grows about
    /// 0.9 MB/s, `--decimate 10` about a tenth of the 1 kHz part. `softarm report` and
    /// `export` read the kept ticks. 1 (the default) keeps everything.
    #[arg(long, value_name = "N", default_value = "1", value_parser = record::parse_decimate)]
    decimate: u64,
}

/// How often the log is flushed to the file (what a SIGKILL can lose at most).
const FLUSH_PERIOD: Duration = Duration::from_millis(100);

/// How long an orphaned recorder (the launcher died) waits at most, after its SIGTERM, for
/// pressure-io's last (safe) samples.
const ORPHAN_LINGER: Duration = Duration::from_millis(500);

/// How often a real-time recorder reads what the services buffered (their smallest buffer
/// holds 1024 samples of a 1 kHz stream, 256 of the 120 Hz markers: 1 s and more).
const DRAIN_PERIOD: Duration = Duration::from_millis(10);

type Writer = LogWriter<BufWriter<File>>;

/// Writes every buffered sample of `rx`; returns the tick of the newest (lockstep) or its
/// time stamp.
fn drain<S: ServiceSpec>(
    rx: &Subscription<S>,
    log: &mut Writer,
    keep: &record::Decimation,
    wrap: fn(S::Payload) -> Record,
) -> anyhow::Result<Option<u64>> {
    let mut newest = None;
    while let Some(s) = rx.try_receive()? {
        newest = Some(s.t_ns());
        let r = wrap(s);
        if keep.keeps(&r) {
            log.write(&r)
                .with_context(|| format!("writing a {} sample", S::NAME))?;
        }
    }
    Ok(newest)
}

fn loss<S: ServiceSpec>(rx: &Subscription<S>) -> ServiceLoss {
    let l = rx.loss();
    ServiceLoss {
        service: S::NAME.to_string(),
        received: l.received(),
        lost: l.lost(),
        restarts: l.restarts(),
    }
}

fn main() -> ExitCode {
    pipeline::main_with("recorder", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if record::is_stdout(&cli.log) {
        anyhow::bail!(
            "--log -: the recorder's standard output carries its READY line; give a file (read it with `softarm export LOG --csv -`)"
        );
    }
    let setup = RunSetup::load("recorder", &cli.common).context("loading the run's settings")?;
    let header = record::scenario_header(
        &format!("softarm recorder {}", env!("CARGO_PKG_VERSION")),
        &setup.scenario,
        Sensing::Camera,
        setup.preset.as_str(),
        setup.seed,
        softarm::msg::PLANT_COORDS / 3,
    );
    if cli.append && cli.log.exists() {
        let (file, records) = record::append_log_file(&cli.log)
            .with_context(|| format!("reopening {} to append", cli.log.display()))?;
        tracing::warn!(records, log = %cli.log.display(), "continuing the log after a restart");
        run_log(
            &setup,
            &cli,
            LogWriter::resume(BufWriter::new(file), records),
        )
    } else {
        let file = record::create_log_file(&cli.log)
            .with_context(|| format!("creating {}", cli.log.display()))?;
        let mut log = LogWriter::new(BufWriter::new(file), header)?;
        log.write(&Record::Pipeline(PipelineHeader {
            clock: setup.mode.name().to_string(),
            rate_hz: setup.plan.rate_hz,
            preroll_ticks: setup.plan.preroll,
            last_tick: setup.plan.last_tick,
            duration_s: setup.scenario.duration_s,
            run_start_ns: if setup.clock.is_lockstep() {
                0
            } else {
                setup.run_start_ns
            },
            prefix: setup.run.prefix().to_string(),
        }))?;
        if cli.decimate > 1 {
            log.write(&Record::Decimation(u32::try_from(cli.decimate)?))?;
        }
        run_log(&setup, &cli, log)
    }
}

/// A listener of `S` for the WaitSet, if `S`'s events are sockets in this run.
fn socket_listener<S: ServiceSpec>(bus: &Bus) -> anyhow::Result<Option<ListenerOf>> {
    Ok(match bus.events_of::<S>() {
        Events::Socket => Some(bus.open_listener::<S>()?),
        Events::Semaphore => None,
    })
}

/// Records until the end of the run into `log`.
fn run_log(setup: &RunSetup, cli: &Cli, mut log: Writer) -> anyhow::Result<()> {
    let keep = record::Decimation {
        every: cli.decimate,
        epoch_ns: if setup.clock.is_lockstep() {
            0
        } else {
            setup.run_start_ns
        },
        dt_ns: setup.plan.dt_ns,
    };
    let bus = setup.bus()?;
    let marker = bus.open_subscription::<MarkerService>()?;
    let state = bus.open_subscription::<StateService>()?;
    let setpoint = bus.open_subscription::<SetpointService>()?;
    let command = bus.open_subscription::<CommandService>()?;
    let applied = bus.open_subscription::<AppliedService>()?;
    let rig = bus.open_subscription::<RigService>()?;
    let latency = bus.open_subscription::<LatencyService>()?;
    let waitset = pipeline::waitset()?;
    // Lockstep: woken by every sample on socket events (the run ends on the last tick's
    // samples, as fast as the stages go); the critical path's services on semaphore events
    // (which a WaitSet cannot wait on) are read when the others wake it, every tick. Real
    // time: no listeners, so no publisher wakes the recorder; it reads on its drain timer.
    let listeners = if setup.clock.is_lockstep() {
        [
            socket_listener::<MarkerService>(&bus)?,
            socket_listener::<StateService>(&bus)?,
            socket_listener::<SetpointService>(&bus)?,
            socket_listener::<CommandService>(&bus)?,
            socket_listener::<AppliedService>(&bus)?,
            socket_listener::<RigService>(&bus)?,
            socket_listener::<LatencyService>(&bus)?,
        ]
        .into_iter()
        .flatten()
        .collect()
    } else {
        Vec::new()
    };
    let mut guards = Vec::new();
    for listener in &listeners {
        guards.push(
            waitset
                .attach_notification(listener)
                .map_err(pipeline::attach_error("a listener"))?,
        );
    }
    let _drain = if setup.clock.is_lockstep() {
        None
    } else {
        Some(
            waitset
                .attach_interval(DRAIN_PERIOD)
                .map_err(pipeline::attach_error("the drain timer"))?,
        )
    };
    let flush = waitset
        .attach_interval(FLUSH_PERIOD)
        .map_err(pipeline::attach_error("the flush timer"))?;
    pipeline::ready(setup.name);
    let last = match setup.clock {
        Clock::Lockstep(plan) => Some((plan, plan.t_ns(plan.last_tick))),
        Clock::Realtime { .. } => None,
    };
    let (mut rig_done, mut applied_done) = (false, false);
    let mut drain_all = |log: &mut Writer| -> anyhow::Result<bool> {
        for l in &listeners {
            l.try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("consuming notifications: {e:?}"))?;
        }
        drain(&marker, log, &keep, Record::Marker)?;
        drain(&state, log, &keep, Record::State)?;
        drain(&setpoint, log, &keep, Record::Setpoint)?;
        drain(&command, log, &keep, Record::Command)?;
        let a = drain(&applied, log, &keep, Record::Applied)?;
        let r = drain(&rig, log, &keep, Record::Rig)?;
        drain(&latency, log, &keep, Record::Latency)?;
        if let Some((_, t_last)) = last {
            applied_done |= a.is_some_and(|t| t >= t_last);
            rig_done |= r.is_some_and(|t| t >= t_last);
        }
        Ok(rig_done && applied_done)
    };
    let mut failure = None;
    pipeline::run_waitset(&waitset, |id| match drain_all(&mut log) {
        Ok(true) => Ok(false),
        Ok(false) => {
            if id.has_event_from(&flush)
                && let Err(e) = log.flush()
            {
                failure = Some(anyhow::Error::from(e));
                return Ok(false);
            }
            Ok(true)
        }
        Err(e) => {
            failure = Some(e);
            Ok(false)
        }
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    // The launcher gone (its death sent every stage SIGTERM at once): keep recording until
    // pressure-io has written its safe pressures and gone, as the launcher's stop order
    // would have it.
    //
    // Not `supervision::orphaned()`: the parent-death signal comes when the launcher's thread
    // that started this process exits, and while the rest of a SIGKILLed launcher is being torn
    // down this process is still its child (`getppid` unchanged; measured: the check said "not
    // orphaned" and the safe write was lost). In the launcher's ordered stop pressure-io is
    // gone before the recorder's turn, so the wait ends at once there.
    if !setup.clock.is_lockstep() && pipeline::supervision::launcher_pid().is_some() {
        let end = std::time::Instant::now() + ORPHAN_LINGER;
        while std::time::Instant::now() < end
            && bus
                .port_counts::<AppliedService>()
                .is_ok_and(|(publishers, _)| publishers > 0)
        {
            drain_all(&mut log)?;
            std::thread::sleep(DRAIN_PERIOD);
        }
    }
    // Whatever is still buffered (the stages' last samples).
    drain_all(&mut log)?;
    let losses = vec![
        loss(&marker),
        loss(&state),
        loss(&setpoint),
        loss(&command),
        loss(&applied),
        loss(&rig),
        loss(&latency),
    ];
    for l in &losses {
        eprintln!(
            "recorder: {}: received {}, lost {}, publisher restarts {}",
            l.service, l.received, l.lost, l.restarts
        );
    }
    log.write(&Record::Losses(losses))?;
    log.flush()?;
    tracing::info!(records = log.records(), log = %cli.log.display(), "recorder stopped");
    Ok(())
}
