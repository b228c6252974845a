//! `softarm-launch`: starts the pipeline's processes in dependency order, waits for each
//! `READY` line, supervises them, restarts crashed ones (real time), stops them (the recorder
//! last), removes the run's shared-memory files and prints the run's error table and latency summary. The script
//! `launch/softarm-launch` builds and runs it; `launch/README.md` is its manual.

mod latency;
mod signals;
mod trace;

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use softarm::msg::LauncherHeartbeat;
use softarm::pipeline::affinity::{self, CpuList, CpuPlan};
use softarm::pipeline::supervision::LAUNCHER_PID_ENV;
use softarm::pipeline::{self, EPOCH_ENV};
use softarm::services::{
    HeartbeatService, LatencyService, PREFIX_ENV, RunConfig, ServiceSpec, cleanup_prefix,
    files_of_prefix,
};
use softarm::sim::PREROLL_S;

mod profile;
use profile::Profile;
mod restart;
use restart::MAX_RESTARTS;
use signals::Heartbeat;

/// Starts the softarm pipeline (recorder, rig-sim, pressure-io, feedforward, smc, estimator,
/// camera, in this order, each once the previous printed READY, printing each pid), supervises
/// it (real time: a stage that exits early is restarted, up to 3 times, the recorder
/// appending to its log), stops it at the end of the run or at once on SIGINT (Ctrl-C),
/// SIGTERM or SIGHUP (the control chain first, then pressure-io after it went to safe
/// pressures, rig-sim, and the recorder last), removes the run's shared-memory files and
/// prints the scenario's error table and the latency summary from the recorder's log. Exits
/// non-zero if any stage failed and was not recovered by a restart; an interrupted run exits
/// 128 + the signal's number (130 SIGINT, 143 SIGTERM, 129 SIGHUP). If the launcher itself
/// dies (even by SIGKILL), every stage gets SIGTERM from the kernel and stops, pressure-io
/// writing its safe pressures first, and the last stage removes the run's shared-memory
/// files; in real time pressure-io also stops when the launcher's heartbeat is missing for
/// 100 ms (a launcher that is stopped or hung).
///
/// Logging: the launcher and every stage log to standard error as RUST_LOG selects (tracing's
/// env-filter syntax, default `info`; the stages inherit it), coloured only when standard error
/// is a terminal and NO_COLOR is unset.
#[derive(Debug, Parser)]
#[command(name = "softarm-launch", version, about, long_about)]
struct Cli {
    /// What runs simulated.
    #[arg(long, value_enum, default_value = "sim")]
    profile: Profile,
    /// The camera process: `sim` (camera-sim), `udp` (camera-udp), `replay` (camera-replay,
    /// with --replay FILE), `v4l` (camera-v4l), or the path of an executable that takes the
    /// common flags, publishes softarm/marker and prints `READY <anything>`. Default: `sim`
    /// with --profile sim, the rig file's `[launch]` camera with --profile rig.
    #[arg(long, value_name = "NAME|PATH")]
    camera: Option<String>,
    #[command(flatten)]
    rig: profile::RigArgs,
    /// Scenario name or file.
    #[arg(long, default_value = "reach")]
    scenario: String,
    /// Duration after the 3 s pre-roll, s, > 0 (default: the scenario's).
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = softarm::scenario::parse_duration_s)]
    duration: Option<f64>,
    /// Simulated time (deterministic, as fast as the processes compute) instead of real time.
    #[arg(long)]
    lockstep: bool,
    /// Write a Chrome/Perfetto JSON trace of the run: every stage's per-tick spans on one
    /// timeline (a track per process, CLOCK_MONOTONIC), with a flow arrow per camera frame.
    /// Open it in ui.perfetto.dev.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
    /// iceoryx2 prefix of the run (default: a unique one).
    #[arg(long, value_name = "P")]
    prefix: Option<String>,
    /// The recorder's log (default: `softarm-<prefix>.log` in the current directory).
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Seed of the camera (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Gain preset of the controller settings, handed to every process: "default" or "paper"
    /// (the presets the controller switches to by itself are not accepted).
    #[arg(long, default_value = "default", value_name = "default|paper")]
    preset: String,
    /// Parameter file handed to every process.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Controller settings file handed to every process.
    #[arg(long, value_name = "FILE")]
    control: Option<PathBuf>,
    /// The plant's own parameter file (the keys of --config), handed to every process (rig-sim
    /// runs its plant on it; the controller keeps --config).
    #[arg(long, value_name = "FILE")]
    plant_config: Option<PathBuf>,
    /// The camera's frame rate, Hz, 1..=1000, overriding `[camera] rate_hz` (a mocap at
    /// 60-240 Hz); handed on: the camera runs at it and the watchdogs are derived from it.
    #[arg(long, value_name = "HZ", value_parser = pipeline::parse_camera_rate)]
    camera_rate: Option<f64>,
    /// How the critical path's events are delivered (camera -> estimator -> smc ->
    /// pressure-io): process-shared semaphores, the faster (`softarm bench`), or iceoryx2's
    /// Unix datagram sockets; handed to every stage (all must use the same).
    #[arg(
        long,
        value_enum,
        default_value = "semaphore",
        value_name = "semaphore|socket"
    )]
    events: softarm::services::Events,
    /// The plant model ("pcc" or "cosserat"), overriding `[plant] model`; handed on.
    #[arg(long, value_enum, value_name = "MODEL")]
    plant: Option<softarm::config::PlantModel>,
    /// Directory of the process binaries (default: the launcher's own directory).
    #[arg(long, value_name = "DIR")]
    bin_dir: Option<PathBuf>,
    /// How long each stage may take to print READY, s.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    ready_timeout: f64,
    /// Where the stages run: `auto` puts the critical path (camera, estimator, smc,
    /// pressure-io) of a real-time run on the last CPU and rig-sim, feedforward and the
    /// recorder on the others (one core for the whole frame -> command chain cuts its latency
    /// on a small host: see launch/README.md), and leaves a lockstep run (or a 1-CPU host) to
    /// the scheduler; `off` leaves every stage to the scheduler; CRITICAL:REST gives the two
    /// CPU lists (e.g. `3:0-2`, kernel list syntax), in real time and lockstep.
    #[arg(long, default_value = "auto", value_name = "auto|off|CRITICAL:REST")]
    cpus: CpuPlan,
    /// Real-time scheduling of a real-time run: camera, estimator, smc, pressure-io (and
    /// rig-sim) on SCHED_FIFO (priorities pressure-io 49, smc 47, estimator 45, camera 43,
    /// rig-sim 41; the recorder, the feedforward and the launcher stay normal) with their
    /// memory locked (mlockall), on the CPUs of --cpus. Where the system refuses it (no
    /// CAP_SYS_NICE, `ulimit -r` 0) the stage warns with the error and what to do and runs on
    /// without it; the launcher prints each stage's policy. `--realtime` alone is `on`.
    /// Default: on with --profile rig, off with --profile sim. Not with --lockstep.
    #[arg(long, value_enum, value_name = "on|off", num_args = 0..=1, default_missing_value = "on")]
    realtime: Option<OnOff>,
    /// Start from vented valves (how the valve controller powers up: the arm hanging) through
    /// the start sequence of `[start]` in the parameter file: the smc ramps the pressures to the
    /// start pose's feedforward (at most `ramp_rate_pa_per_s`), waits until the camera's tip
    /// has settled, then closes the loop; a start that has not closed within `timeout_s` fails
    /// with an error and safe pressures. In the sim profile rig-sim's arm then starts vented
    /// too. `--vented-start` alone is `on`. Default: on with --profile rig, off with --profile
    /// sim (the arm at rest at the start pose).
    #[arg(long, value_enum, value_name = "on|off", num_args = 0..=1, default_missing_value = "on")]
    vented_start: Option<OnOff>,
}

/// A switch flag's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    /// On.
    On,
    /// Off.
    Off,
}

/// A supervised stage.
struct Stage {
    name: &'static str,
    program: PathBuf,
    args: Vec<String>,
    child: Child,
    status: Option<ExitStatus>,
    restarts: u32,
    restartable: bool,
}

/// Time a stage gets to exit after SIGTERM before SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// Starts `program` (with its `--realtime` SCHED_FIFO priority, if any), places it on `cpus`
/// (if given: before it opens anything, all its threads, so the ones it starts later inherit
/// the placement) and waits for its READY line;
/// forwards its later stdout to ours.
fn spawn(
    program: &Path,
    args: &[String],
    env: &[(String, String)],
    name: &str,
    (cpus, realtime): (Option<&CpuList>, Option<u8>),
    timeout: Duration,
    heartbeat: &mut Heartbeat,
) -> anyhow::Result<Child> {
    let mut cmd = Command::new(program);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        // Its own process group: Ctrl-C reaches the launcher only, which stops the stages in
        // order.
        .process_group(0);
    for (k, v) in env {
        cmd.env(k, v);
    }
    // `--realtime`: the stage locks its memory and takes SCHED_FIFO first thing.
    if let Some(p) = realtime {
        cmd.env(affinity::REALTIME_ENV, p.to_string());
    }
    let mut child = signals::unblocked_for_child(|| cmd.spawn())
        .with_context(|| format!("starting {name} ({})", program.display()))?;
    affinity::place_child(&mut child, cpus).with_context(|| format!("placing {name} (--cpus)"))?;
    let stdout = child.stdout.take().context("the stage's stdout")?;
    let (tx, rx) = mpsc::channel();
    let tag = name.to_string();
    std::thread::spawn(move || {
        let mut ready_sent = false;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if !ready_sent && line.starts_with("READY ") {
                ready_sent = true;
                let _ = tx.send(());
            } else {
                println!("[{tag}] {line}");
            }
        }
    });
    let deadline = Instant::now() + timeout;
    loop {
        heartbeat.beat();
        match rx.recv_timeout(Duration::from_millis(LauncherHeartbeat::PERIOD_MS / 2)) {
            Ok(()) => {
                if realtime.is_some() {
                    report_realtime(name, &child);
                }
                return Ok(child);
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = child.wait()?;
                bail!("{name} exited before it was ready ({status})");
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if signals::stop_requested() || Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            if signals::stop_requested() {
                bail!("interrupted while starting {name}");
            }
            bail!("{name} printed no READY line within {timeout:?}");
        }
    }
}

/// Prints the scheduling the kernel reports for a `--realtime` stage once it is ready (it set
/// it before its READY line, or warned why not).
fn report_realtime(name: &str, child: &Child) {
    match affinity::scheduling_of(child.id()) {
        Some(s) if s.policy == 1 => println!("softarm-launch: real time: {name} {s}"),
        Some(s) => println!(
            "softarm-launch: real time refused for {name} ({s}): see its warning; it runs on \
             without it"
        ),
        None => {}
    }
}

/// Sends SIGTERM (through kill(1), so no `unsafe`), waits, and SIGKILLs after the grace time.
fn stop(stage: &mut Stage, heartbeat: &mut Heartbeat) {
    if stage.status.is_some() {
        return;
    }
    let _ = Command::new("kill")
        .args(["-TERM", &stage.child.id().to_string()])
        .status();
    let deadline = Instant::now() + STOP_GRACE;
    loop {
        if let Ok(Some(s)) = stage.child.try_wait() {
            stage.status = Some(s);
            return;
        }
        if Instant::now() > deadline {
            eprintln!(
                "softarm-launch: {} did not stop within {STOP_GRACE:?}: SIGKILL",
                stage.name
            );
            let _ = stage.child.kill();
            stage.status = stage.child.wait().ok();
            return;
        }
        heartbeat.sleep(Duration::from_millis(5));
    }
}

fn main() -> ExitCode {
    // iceoryx2's handler first (it takes SIGINT and SIGTERM while a stage is started), then
    // the signals blocked before any thread starts (threads inherit the mask): signals.rs.
    pipeline::install_signal_handler();
    if let Err(e) = signals::block() {
        eprintln!("softarm-launch: error: {e:#}");
        return ExitCode::FAILURE;
    }
    softarm::telemetry::init("softarm-launch");
    let result = run();
    // An interrupted run exits 128 + the signal's number, after its cleanup and table.
    if let Some(sig) = pipeline::stop_signal() {
        if let Err(e) = &result {
            eprintln!("softarm-launch: error: {e:#}");
        }
        return ExitCode::from(signals::exit_code(sig));
    }
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("softarm-launch: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<bool> {
    let mut cli = Cli::parse();
    cli.cpus = cli.cpus.resolve(!cli.lockstep);
    let realtime = match (cli.realtime, cli.profile) {
        (Some(OnOff::On), _) if cli.lockstep => bail!(
            "--realtime is for real-time runs: a lockstep run computes flat out, and on \
             SCHED_FIFO it would take the CPUs from everything else"
        ),
        (Some(v), _) => v == OnOff::On,
        (None, Profile::Rig) => !cli.lockstep,
        (None, Profile::Sim) => false,
    };
    let rt_priority = |name: &str| {
        if realtime {
            affinity::realtime_priority(name)
        } else {
            None
        }
    };
    let bin_dir = match &cli.bin_dir {
        Some(d) => d.clone(),
        None => pipeline::bin_dir()?,
    };
    let run_cfg = match &cli.prefix {
        Some(p) => RunConfig::with_prefix(p)?,
        None => RunConfig::unique("run"),
    }
    .with_events(cli.events);
    let prefix = run_cfg.prefix().to_string();
    let log = cli
        .log
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("softarm-{prefix}log")));
    for (flag, path) in [("--log", Some(&log)), ("--trace", cli.trace.as_ref())] {
        if path.is_some_and(|p| softarm::record::is_stdout(p)) {
            bail!(
                "{flag} -: the launcher's standard output carries its progress and the error table; give a file"
            );
        }
    }
    let vented_start = match (cli.vented_start, cli.profile) {
        (Some(v), _) => v == OnOff::On,
        (None, Profile::Rig) => true,
        (None, Profile::Sim) => false,
    };
    // The flags every stage gets, and the run's duration (to stop a real-time run).
    let setup_args = pipeline::CommonArgs {
        config: cli.config.clone(),
        control: cli.control.clone(),
        plant_config: cli.plant_config.clone(),
        plant: cli.plant,
        scenario: cli.scenario.clone(),
        duration: cli.duration,
        prefix: Some(prefix.clone()),
        clock: if cli.lockstep {
            pipeline::ClockMode::Lockstep
        } else {
            pipeline::ClockMode::Realtime
        },
        seed: cli.seed,
        preset: cli.preset.clone(),
        camera_rate: cli.camera_rate,
        cpus: None,
        vented_start,
        events: cli.events,
    };
    let common = setup_args.to_args();
    let setup = pipeline::RunSetup::load("softarm-launch", &setup_args)?;
    let run_s = PREROLL_S + setup.scenario.duration_s;
    let epoch_ns = pipeline::monotonic_ns();
    let mut env = vec![
        (PREFIX_ENV.to_string(), prefix.clone()),
        (EPOCH_ENV.to_string(), epoch_ns.to_string()),
        // Each stage asks the kernel for SIGTERM when the launcher dies (supervision.rs).
        (LAUNCHER_PID_ENV.to_string(), std::process::id().to_string()),
    ];
    let span_dir = cli.trace.as_deref().map(trace::span_dir);
    if let Some(dir) = &span_dir {
        env.push((
            softarm::telemetry::TRACE_DIR_ENV.to_string(),
            dir.display().to_string(),
        ));
    }
    let order = profile::stages(
        cli.profile,
        cli.camera.as_deref(),
        &cli.rig,
        &bin_dir,
        &common,
        &log,
        cli.lockstep,
    )?;
    if cli.rig.dry_run {
        print!("{}", profile::dry_run(&order, &env, &cli.cpus, realtime));
        print!(
            "{}",
            profile::settings_listing(
                cli.profile,
                cli.camera.as_deref(),
                &cli.rig,
                &setup.params.plant_params().camera,
            )?
        );
        return Ok(true);
    }
    if let Some(dir) = &span_dir {
        trace::create_span_dir(dir)
            .with_context(|| format!("creating the span directory {}", dir.display()))?;
    }
    println!(
        "softarm-launch: {} run of `{}` ({run_s:.1} s with the pre-roll), prefix {prefix}, log {}, CPUs {}",
        if cli.lockstep {
            "lockstep"
        } else if realtime {
            "real-time (--realtime: SCHED_FIFO, memory locked)"
        } else {
            "real-time"
        },
        cli.scenario,
        log.display(),
        match &cli.cpus {
            CpuPlan::Auto | CpuPlan::Off => "left to the scheduler".to_string(),
            CpuPlan::Split { critical, rest } =>
                format!("{critical} (camera, estimator, smc, pressure-io) and {rest} (the rest)"),
        }
    );
    if vented_start {
        let st = &setup.params.start;
        println!(
            "softarm-launch: vented start: ramp to the start pose's feedforward at {:.2} MPa/s, \
             then the loop closes once the tip moves at most {:.1} mm/s over {} s (else the \
             start fails after {} s)",
            st.ramp_rate_pa_per_s * 1e-6,
            st.settle_speed_m_s * 1e3,
            st.settle_window_s,
            st.timeout_s
        );
    }
    let timeout = Duration::from_secs_f64(cli.ready_timeout.max(1.0));
    let mut monitor = latency::LatencyMonitor::open(&run_cfg)
        .with_context(|| format!("opening {} for the latency table", LatencyService::NAME))?;
    // Declared after the monitor, whose node it uses: dropped before it.
    let mut heartbeat = Heartbeat::open(monitor.bus(), !cli.lockstep).with_context(|| {
        format!(
            "opening {} for pressure-io's launcher watch",
            HeartbeatService::NAME
        )
    })?;
    heartbeat.beat();
    let mut stages: Vec<Stage> = Vec::new();
    let mut failed = false;
    let started = Instant::now();
    for profile::StagePlan {
        name,
        program,
        args,
        restartable,
    } in order
    {
        match spawn(
            &program,
            &args,
            &env,
            name,
            (cli.cpus.for_stage(name), rt_priority(name)),
            timeout,
            &mut heartbeat,
        ) {
            Ok(child) => {
                println!("softarm-launch: started {name} (pid {})", child.id());
                stages.push(Stage {
                    name,
                    program,
                    args,
                    child,
                    status: None,
                    restarts: 0,
                    restartable,
                });
            }
            Err(e) => {
                eprintln!("softarm-launch: {e:#}");
                failed = true;
                break;
            }
        }
    }
    let t_ready = started.elapsed();
    // Supervise.
    let end = Instant::now() + Duration::from_secs_f64(run_s);
    let mut abort = failed;
    while !abort && !signals::stop_requested() {
        let mut all_done = true;
        for s in &mut stages {
            if s.status.is_none() {
                s.status = s.child.try_wait()?;
            }
            let Some(status) = s.status else {
                all_done = false;
                continue;
            };
            if cli.lockstep && status.success() {
                continue;
            }
            eprintln!("softarm-launch: stage {} exited: {status}", s.name);
            if s.restartable && s.restarts < MAX_RESTARTS {
                s.restarts += 1;
                eprintln!(
                    "softarm-launch: restarting {} ({}/{MAX_RESTARTS})",
                    s.name, s.restarts
                );
                s.args = restart::restart_args(s.name, &s.args);
                match spawn(
                    &s.program,
                    &s.args,
                    &env,
                    s.name,
                    (cli.cpus.for_stage(s.name), rt_priority(s.name)),
                    timeout,
                    &mut heartbeat,
                ) {
                    Ok(child) => {
                        println!("softarm-launch: restarted {} (pid {})", s.name, child.id());
                        s.child = child;
                        s.status = None;
                        all_done = false;
                        continue;
                    }
                    Err(e) => eprintln!("softarm-launch: {e:#}"),
                }
            }
            failed = true;
            abort = true;
            break;
        }
        if (cli.lockstep && all_done) || (!cli.lockstep && Instant::now() >= end) {
            break;
        }
        monitor.poll()?;
        heartbeat.sleep(Duration::from_millis(LauncherHeartbeat::PERIOD_MS));
    }
    let wall = started.elapsed();
    let interrupted = signals::stop_requested()
        .then(pipeline::stop_signal)
        .flatten();
    if let Some(sig) = interrupted {
        eprintln!(
            "softarm-launch: interrupted by {}: stopping the pipeline",
            signals::name(sig)
        );
    }
    // Stop (restart.rs): the control chain first, so pressure-io sees its commands stop and
    // goes to safe pressures (its deadline is 10 ms) while the recorder still records; then
    // pressure-io, rig-sim, and the recorder last.
    for name in restart::stop_first() {
        if let Some(s) = stages.iter_mut().find(|s| s.name == name) {
            stop(s, &mut heartbeat);
        }
    }
    heartbeat.sleep(Duration::from_millis(150));
    for name in restart::stop_last() {
        if let Some(s) = stages.iter_mut().find(|s| s.name == name) {
            stop(s, &mut heartbeat);
        }
    }
    drop(heartbeat);
    for s in &stages {
        match s.status {
            Some(st) if st.success() => {}
            // SIGTERM ends a stage cleanly (exit 0); anything else is a failure.
            Some(st) => {
                eprintln!("softarm-launch: stage {} ended with {st}", s.name);
                failed = true;
            }
            None => failed = true,
        }
    }
    // pressure-io published its final summary when it stopped.
    monitor.poll()?;
    let summary = monitor.last().copied();
    drop(monitor);
    let restarted: Vec<String> = stages
        .iter()
        .filter(|s| s.restarts > 0)
        .map(|s| format!("{} {}", s.name, s.restarts))
        .collect();
    if !restarted.is_empty() {
        println!(
            "softarm-launch: stages restarted after a crash: {}",
            restarted.join(", ")
        );
    }
    if let Some(sig) = interrupted {
        println!(
            "softarm-launch: run interrupted by {} after {:.2} s of its {run_s:.1} s",
            signals::name(sig),
            (wall - t_ready).as_secs_f64()
        );
    }
    let removed = cleanup_prefix(&prefix)?;
    let left = files_of_prefix(&prefix)?;
    if !left.is_empty() {
        eprintln!("softarm-launch: files of the run left behind: {left:?}");
        failed = true;
    }
    println!(
        "softarm-launch: stages ready after {:.2} s; run took {:.2} s wall ({:.2} simulated s per wall s); removed {removed} shared-memory files",
        t_ready.as_secs_f64(),
        (wall - t_ready).as_secs_f64(),
        if cli.lockstep {
            run_s / (wall - t_ready).as_secs_f64().max(1e-9)
        } else {
            1.0
        }
    );
    if log.exists() {
        let status = Command::new(bin_dir.join("softarm"))
            .arg("report-table")
            .arg(&log)
            .status()
            .context("running softarm report-table")?;
        // On the rig there is no true tip (no rig-sim): the table needs one, so its absence
        // is no failure of the run.
        if !status.success() && cli.profile == Profile::Sim {
            eprintln!("softarm-launch: softarm report-table failed ({status})");
            failed = true;
        }
    } else {
        eprintln!("softarm-launch: no log at {}", log.display());
        failed = true;
    }
    match summary {
        Some(s) => println!("\n{}", latency::table(&s, cli.lockstep)),
        None => eprintln!("softarm-launch: pressure-io published no latency summary"),
    }
    if let (Some(file), Some(dir)) = (&cli.trace, &span_dir) {
        // The critical path first, in the frame's order of travel, then the others.
        use pipeline::Stage as S;
        let order = [
            S::Camera(pipeline::CameraSource::Sim),
            S::Estimator,
            S::Smc,
            S::PressureIo,
            S::RigSim,
            S::Feedforward,
            S::Recorder,
        ]
        .map(S::binary);
        match trace::merge(dir, file, epoch_ns, &order) {
            Ok(m) => {
                println!(
                    "trace: {} ({} processes, {} spans, {} frames with a flow); open it in \
                     ui.perfetto.dev",
                    file.display(),
                    m.processes,
                    m.spans,
                    m.frames
                );
                let _ = std::fs::remove_dir_all(dir);
            }
            Err(e) => {
                eprintln!("softarm-launch: writing the trace: {e:#}");
                failed = true;
            }
        }
    }
    Ok(!failed)
}
