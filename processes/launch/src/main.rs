//! `softarm-launch`: starts the pipeline's processes in dependency order, waits for each
//! `READY` line, supervises them, restarts crashed ones (real time), stops them (the recorder
//! last), removes the run's shared-memory files and prints the run's error table and latency
//! summary. The script `launch/softarm-launch` builds and runs it; `launch/README.md` is its
//! manual.
//!
//! A run is five phases: plan (`plan`: the flags and profile resolved into every stage's
//! program and arguments), spawn (`stage`, `supervise::start_all`), supervise
//! (`supervise::supervise`), stop (`supervise::stop_all`) and summarise (`summary`).

mod latency;
mod plan;
mod profile;
mod restart;
mod signals;
mod stage;
mod summary;
mod supervise;
mod trace;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::{self, affinity::CpuPlan};
use softarm::services::{HeartbeatService, LatencyService, ServiceSpec};

use plan::Plan;
use profile::Profile;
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
    preset: softarm::control::PresetName,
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
    /// How the critical path's stages (estimator, smc, pressure-io) wait for their input in
    /// real time, handed to them: `block` sleeps in the kernel until a sample or the stage's
    /// deadline; `window` polls the listener, yielding the CPU between polls, in a window
    /// around each camera frame's expected arrival (--wait-window-us) and sleeps as `block`
    /// outside it: the receiver is awake when the frame comes, for a few per cent of a core
    /// (`softarm bench --only pipeline` measures both). Deadlines stay exact. Ignored in
    /// lockstep.
    #[arg(long, value_enum, default_value = "block", value_name = "block|window")]
    wait: softarm::pipeline::window::WaitMode,
    /// The window of `--wait window`, microseconds: BEFORE:AFTER each frame's expected arrival
    /// (a frame period after the last frame), or one value for both, each at most 5000; the
    /// whole window at most half the frame period. Handed on.
    #[arg(long, default_value = "200:200", value_name = "BEFORE:AFTER")]
    wait_window_us: softarm::pipeline::window::SpinWindow,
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

/// The run: plan, spawn, supervise, stop, summarise. Returns whether it succeeded.
fn run() -> anyhow::Result<bool> {
    let plan = Plan::new(Cli::parse())?;
    if plan.cli.rig.dry_run {
        plan.print_dry_run()?;
        return Ok(true);
    }
    plan.create_span_dir()?;
    plan.announce();
    let mut monitor = latency::LatencyMonitor::open(&plan.run)
        .with_context(|| format!("opening {} for the latency table", LatencyService::NAME))?;
    // Declared after the monitor, whose node it uses: dropped before it.
    let mut heartbeat = Heartbeat::open(monitor.bus(), !plan.lockstep()).with_context(|| {
        format!(
            "opening {} for pressure-io's launcher watch",
            HeartbeatService::NAME
        )
    })?;
    heartbeat.beat();
    let started = Instant::now();
    let (mut stages, all_started) = supervise::start_all(&plan, &mut heartbeat);
    let ready = started.elapsed();
    let failed =
        !all_started || supervise::supervise(&plan, &mut stages, &mut monitor, &mut heartbeat)?;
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
    supervise::stop_all(&mut stages, &mut heartbeat);
    drop(heartbeat);
    let times = summary::Times {
        ready,
        wall,
        interrupted,
    };
    let failed = summary::summarise(&plan, &stages, monitor, &times, failed)?;
    Ok(!failed)
}
