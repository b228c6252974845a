//! Plumbing shared by the pipeline's processes (`rig-sim`, `camera-sim`, `estimator`,
//! `feedforward`, `smc`, `pressure-io`, `recorder`): the common flags, the run's settings, the
//! clock (real time or lockstep), signal handling, the readiness line and the lockstep helpers.
//!
//! The stages themselves live in their modules ([`crate::camera`], [`crate::estimate`],
//! [`crate::control`], [`crate::plant`]); a process is a thin `main` that parses
//! [`CommonArgs`], builds a [`RunSetup`], opens its ports through [`crate::services::Bus`],
//! prints [`ready`] and loops.
//!
//! # Clocks
//!
//! - **Lockstep** ([`ClockMode::Lockstep`]): simulated time, deterministic. `rig-sim` is the
//!   clock: it publishes `RigState(t_k)` and steps only when the `AppliedPressure` of tick `k`
//!   has arrived. Every time stamp of a lockstep run is a tick time `k * dt`, and every process
//!   turns stamps back into seconds through the tick index ([`TickPlan::t_s`]), so that the
//!   times the stages compute with are bit for bit those of the in-process simulation
//!   ([`crate::sim::run`]). A lockstep run covers ticks `0..=last_tick` (the pre-roll of
//!   [`crate::sim::PREROLL_S`] and the scenario's duration) and every process exits when its
//!   part of the last tick is done.
//! - **Real time** ([`ClockMode::Realtime`]): `CLOCK_MONOTONIC` nanoseconds; seconds are
//!   counted from the run's epoch ([`EPOCH_ENV`], set by the launcher; 0 without it). The
//!   processes run until SIGINT or SIGTERM.

pub mod affinity;
pub mod bins;
pub mod convert;
pub mod replay;
pub mod timer;
pub mod watchdog;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use iceoryx2_bb_posix::clock::{ClockType, Time};
use iceoryx2_bb_posix::signal::SignalHandler;
use nalgebra::Vector3;

pub use bins::{BinDirError, STAGES, bin_dir, bin_dir_of};

use crate::config::{ConfigError, Params};
use crate::control::ControlConfig;
use crate::control::controller::TipState;
use crate::control::feedforward::{Feedforward, FeedforwardModel, Setpoint as StageSetpoint};
use crate::plant::Plant;
use crate::scenario::{FeedforwardKind, SCENARIO_NAMES, Scenario, ScenarioError};
use crate::services::{
    AppliedService, Bus, BusError, CommandService, MarkerService, Receiver, RunConfig, ServiceSpec,
    SetpointService, StateService,
};
use crate::sim::{PREROLL_S, SimError};

/// Environment variable holding the `CLOCK_MONOTONIC` nanoseconds of a real-time run's time 0
/// (set by the launcher, so that every process counts seconds from the same instant).
pub const EPOCH_ENV: &str = "SOFTARM_EPOCH_NS";

/// How long a lockstep stage waits without progress before it warns (and again after each
/// further period).
pub const STALL_WARNING: Duration = Duration::from_secs(5);

/// Errors of setting up or running a pipeline process.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A parameter or control file is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The scenario cannot be loaded.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A shared-memory operation failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The simulation's start or the plant failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A flag or a received sample is not usable.
    #[error("{0}")]
    Invalid(String),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, PipelineError>;

/// Where the ticks of a run come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockMode {
    /// Wall clock (`CLOCK_MONOTONIC`): the camera at its frame rate, the rig at its step, the
    /// smc on its timer and on every new estimate.
    Realtime,
    /// Simulated time: the rig steps only when the command of the tick has arrived;
    /// deterministic, as fast as the processes compute.
    Lockstep,
}

impl ClockMode {
    /// The name used on the command line and in logs.
    pub fn name(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        }
    }
}

/// The flags every pipeline process takes.
#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// Parameter file (arm, plant, contact, actuator, camera, feedforward); default: the
    /// project's launch/arm.toml, compiled in.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Controller settings file (control rate, gain presets, tip filter); default:
    /// launch/control.toml, compiled in.
    #[arg(long, value_name = "FILE")]
    pub control: Option<PathBuf>,
    /// The plant's own parameter file (the keys of --config): the plant runs on it while the
    /// controller keeps --config (a real arm never matches its model). Only the plant is built
    /// from it: rig-sim's, and the estimator's start pose (the true tip at rest, as in the
    /// in-process simulation).
    #[arg(long, value_name = "FILE")]
    pub plant_config: Option<PathBuf>,
    /// The plant model, overriding `[plant] model` of the plant's parameters.
    #[arg(long, value_enum, value_name = "MODEL")]
    pub plant: Option<crate::config::PlantModel>,
    /// Scenario: a compiled-in name (reach-ff, reach, reach-disturbed, circle, track, swing,
    /// collide, collide-aware) or the path of a scenario TOML file.
    #[arg(long, value_name = "NAME|FILE", default_value = "reach")]
    pub scenario: String,
    /// Duration of the scenario after the 3 s pre-roll, s (default: the scenario's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// iceoryx2 file prefix of the run (default: $SOFTARM_IOX2_PREFIX, else `softarm_`).
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
    /// Where ticks come from: the wall clock, or simulated time driven by rig-sim.
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: ClockMode,
    /// Seed of the camera noise and drops (default: the scenario's seed).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Gain preset of the controller settings ("default" or "paper").
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// Run only on these CPUs (kernel list syntax: `1`, `0,2`, `0-3`); default: wherever the
    /// scheduler puts it. The launcher's `--cpus` sets it per process.
    #[arg(long, value_name = "LIST")]
    pub cpus: Option<affinity::CpuList>,
}

/// The ticks of a run: the control period, the pre-roll and the last tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickPlan {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Control period `1 / rate_hz`, s.
    pub dt_s: f64,
    /// Control period rounded to ns (the step of lockstep time stamps).
    pub dt_ns: u64,
    /// Ticks of the pre-roll (`round(PREROLL_S / dt)`); tick `preroll` is trajectory time 0.
    pub preroll: u64,
    /// The last tick of a lockstep run (`preroll + round(duration / dt)`).
    pub last_tick: u64,
}

impl TickPlan {
    /// The plan of a run at `rate_hz` lasting `duration_s` after the pre-roll; the same tick
    /// counts as [`crate::sim::run`].
    pub fn new(rate_hz: f64, duration_s: f64) -> Self {
        let dt_s = 1.0 / rate_hz;
        let preroll = (PREROLL_S / dt_s).round() as u64;
        Self {
            rate_hz,
            dt_s,
            dt_ns: ((1e9 / rate_hz).round() as u64).max(1),
            preroll,
            last_tick: preroll + (duration_s / dt_s).round() as u64,
        }
    }

    /// Time of tick `k` since the pre-roll began, s: `k * dt`, computed as the simulation does.
    pub fn t_s(&self, k: u64) -> f64 {
        k as f64 * self.dt_s
    }

    /// Trajectory time of tick `k`, s (negative during the pre-roll), as the simulation does.
    pub fn t_run_s(&self, k: u64) -> f64 {
        (k as f64 - self.preroll as f64) * self.dt_s
    }

    /// Lockstep time stamp of tick `k`, ns.
    pub fn t_ns(&self, k: u64) -> u64 {
        k.saturating_mul(self.dt_ns)
    }

    /// The tick of a lockstep time stamp (the nearest tick).
    pub fn tick_of_ns(&self, t_ns: u64) -> u64 {
        (t_ns + self.dt_ns / 2) / self.dt_ns
    }

    /// The tick of a time in s since the pre-roll began (the nearest tick, 0 for negative).
    pub fn tick_of_s(&self, t_s: f64) -> u64 {
        (t_s * self.rate_hz).round().max(0.0) as u64
    }
}

/// The clock of a run: how time stamps are made and turned into seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// Simulated time on the ticks of the plan.
    Lockstep(TickPlan),
    /// `CLOCK_MONOTONIC`, seconds counted from `epoch_ns`.
    Realtime {
        /// `CLOCK_MONOTONIC` ns of time 0.
        epoch_ns: u64,
    },
}

impl Clock {
    /// Whether this is a lockstep clock.
    pub fn is_lockstep(&self) -> bool {
        matches!(self, Clock::Lockstep(_))
    }

    /// A time stamp in s: in lockstep the time of its tick (exactly `k * dt`), in real time
    /// the seconds since the epoch.
    pub fn secs(&self, t_ns: u64) -> f64 {
        match self {
            Clock::Lockstep(plan) => plan.t_s(plan.tick_of_ns(t_ns)),
            Clock::Realtime { epoch_ns } => (t_ns as i128 - *epoch_ns as i128) as f64 * 1e-9,
        }
    }

    /// The time stamp of a time in s (the inverse of [`Clock::secs`]; in lockstep `t_s` must
    /// be a tick time).
    pub fn ns(&self, t_s: f64) -> u64 {
        match self {
            Clock::Lockstep(plan) => plan.t_ns(plan.tick_of_s(t_s)),
            Clock::Realtime { epoch_ns } => {
                (*epoch_ns as f64 + (t_s * 1e9).round()).max(0.0) as u64
            }
        }
    }
}

/// `CLOCK_MONOTONIC` now, ns (0 if the clock cannot be read, which POSIX rules out).
pub fn monotonic_ns() -> u64 {
    match Time::now_with_clock(ClockType::Monotonic) {
        Ok(t) => t.seconds() * 1_000_000_000 + u64::from(t.nanoseconds()),
        Err(_) => 0,
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

/// Installs iceoryx2's signal handler (SIGINT and SIGTERM are then recorded instead of killing
/// the process). Call it first thing in `main`: a signal before it ends the process at once.
pub fn install_signal_handler() {
    if SignalHandler::termination_requested() {
        STOP.store(true, Ordering::Relaxed);
    }
}

/// True once SIGINT or SIGTERM has arrived (latched: iceoryx2 reports a signal only once).
pub fn stop_requested() -> bool {
    if SignalHandler::termination_requested() {
        STOP.store(true, Ordering::Relaxed);
    }
    STOP.load(Ordering::Relaxed)
}

/// Records that the process should stop (e.g. a WaitSet reported a termination request).
pub fn request_stop() {
    STOP.store(true, Ordering::Relaxed);
}

/// Sleeps `d` on the node (returns early on a signal); returns false if the process should
/// stop.
pub fn sleep(bus: &Bus, d: Duration) -> bool {
    if bus.node().wait(d).is_err() {
        request_stop();
    }
    !stop_requested()
}

/// Prints the readiness line `READY <name>` on stdout (the launcher waits for it).
pub fn ready(name: &str) {
    let mut out = std::io::stdout().lock();
    // A closed stdout (launcher gone) is no reason to stop the stage.
    let _ = writeln!(out, "READY {name}");
    let _ = out.flush();
}

/// Loads a scenario by compiled-in name or file path.
pub fn load_scenario(name: &str) -> Result<Scenario> {
    if SCENARIO_NAMES.contains(&name) {
        Ok(Scenario::load_named(name)?)
    } else if Path::new(name).exists() {
        Ok(Scenario::load(Path::new(name))?)
    } else {
        Err(PipelineError::Invalid(format!(
            "unknown scenario `{name}`: give one of {} or a scenario file path",
            SCENARIO_NAMES.join(", ")
        )))
    }
}

/// Everything a pipeline process needs to know about its run, loaded once at start-up.
#[derive(Debug, Clone)]
pub struct RunSetup {
    /// The process name (`rig-sim`, ...), also its iceoryx2 node name.
    pub name: &'static str,
    /// Parameters with the scenario's overrides applied (as [`crate::sim::run`] does).
    pub params: Params,
    /// Controller settings.
    pub control: ControlConfig,
    /// The scenario (its duration overridden by `--duration`).
    pub scenario: Scenario,
    /// Seed of the camera.
    pub seed: u64,
    /// Gain preset name (validated).
    pub preset: String,
    /// The run's iceoryx2 configuration.
    pub run: RunConfig,
    /// The clock mode.
    pub mode: ClockMode,
    /// The run's ticks.
    pub plan: TickPlan,
    /// The clock.
    pub clock: Clock,
    /// `CLOCK_MONOTONIC` ns of the run's start: the epoch if given, else this process's start.
    pub run_start_ns: u64,
}

impl RunSetup {
    /// Loads the files named by `args` and validates them.
    pub fn load(name: &'static str, args: &CommonArgs) -> Result<Self> {
        if let Some(cpus) = &args.cpus {
            cpus.apply_to_this_process()
                .map_err(|e| PipelineError::Invalid(format!("--cpus: {e}")))?;
        }
        let base = match &args.config {
            Some(p) => Params::load(p)?,
            None => Params::default_arm(),
        };
        let plant_config = args.plant_config.as_deref().map(Params::load).transpose()?;
        let base = base.with_plant(plant_config, args.plant);
        let control = match &args.control {
            Some(p) => ControlConfig::load(p)?,
            None => ControlConfig::default_control(),
        };
        control
            .preset(&args.preset)
            .map_err(PipelineError::Invalid)?;
        let mut scenario = load_scenario(&args.scenario)?;
        if let Some(d) = args.duration {
            if !(d.is_finite() && d >= 0.0) {
                return Err(PipelineError::Invalid(format!(
                    "--duration must be a finite number of seconds >= 0, got {d}"
                )));
            }
            scenario.duration_s = d;
        }
        let params = scenario.params(&base);
        let run = match &args.prefix {
            Some(p) => RunConfig::with_prefix(p)?,
            None => RunConfig::from_env()?,
        };
        let plan = TickPlan::new(control.rate_hz, scenario.duration_s);
        let epoch = std::env::var(EPOCH_ENV)
            .ok()
            .map(|v| {
                v.trim().parse::<u64>().map_err(|_| {
                    PipelineError::Invalid(format!("{EPOCH_ENV}=`{v}` is not a number of ns"))
                })
            })
            .transpose()?;
        let clock = match args.clock {
            ClockMode::Lockstep => Clock::Lockstep(plan),
            ClockMode::Realtime => Clock::Realtime {
                epoch_ns: epoch.unwrap_or(0),
            },
        };
        Ok(Self {
            name,
            seed: args.seed.unwrap_or(scenario.seed),
            preset: args.preset.clone(),
            params,
            control,
            scenario,
            run,
            mode: args.clock,
            plan,
            clock,
            run_start_ns: epoch.unwrap_or_else(monotonic_ns),
        })
    }

    /// Opens this process's iceoryx2 node.
    pub fn bus(&self) -> Result<Bus> {
        Ok(Bus::new(self.name, &self.run)?)
    }

    /// A fresh feedforward stage of the scenario (model, obstacles), as the simulation builds
    /// it.
    pub fn feedforward(&self) -> Feedforward {
        let kind = match self.scenario.controller.feedforward {
            FeedforwardKind::Static => FeedforwardModel::Static,
            FeedforwardKind::ContactAware => FeedforwardModel::ContactAware,
        };
        Feedforward::new(&self.params, self.scenario.obstacles.clone(), kind)
    }

    /// The start point's setpoint: the first call on a fresh feedforward, as in the
    /// simulation (it also warm-starts `ff` the same way).
    pub fn start_setpoint(&self, ff: &mut Feedforward) -> StageSetpoint {
        let traj = self.scenario.trajectory();
        ff.setpoint(0.0, &traj.sample(0.0))
    }

    /// The plant at its start: at rest under the start point's feedforward
    /// ([`crate::sim::start_plant`]).
    pub fn start_plant(&self) -> Result<Box<dyn Plant>> {
        let mut ff = self.feedforward();
        let sp0 = self.start_setpoint(&mut ff);
        Ok(crate::sim::start_plant(
            &self.params,
            &self.scenario,
            sp0.p_ff_pa.as_slice(),
        )?)
    }

    /// The estimate the controller holds before the first camera frame: the start pose's true
    /// tip, at rest, at time 0 (as in the simulation).
    pub fn start_estimate(&self) -> Result<TipState> {
        let state = self.start_plant()?.state();
        Ok(TipState {
            t_s: 0.0,
            position_m: state.tip_m,
            velocity_m_s: Vector3::zeros(),
        })
    }

    /// The time stamp of "now": the tick time `k` in lockstep, `CLOCK_MONOTONIC` in real time.
    pub fn stamp(&self, k: u64) -> u64 {
        match self.clock {
            Clock::Lockstep(plan) => plan.t_ns(k),
            Clock::Realtime { .. } => monotonic_ns(),
        }
    }
}

/// What a lockstep stage waits for: the critical-path services that still lack a publisher.
/// A process opens its subscribers before its publishers, so when every one of these has a
/// publisher, every stage's inputs are connected and tick 0 can start.
pub fn missing_stages(bus: &Bus) -> Result<Vec<&'static str>> {
    let mut missing = Vec::new();
    let mut need = |name: &'static str, pubs: usize| {
        if pubs == 0 {
            missing.push(name);
        }
    };
    need(
        "camera (softarm/marker)",
        bus.port_counts::<MarkerService>()?.0,
    );
    need(
        "estimator (softarm/state)",
        bus.port_counts::<StateService>()?.0,
    );
    need(
        "feedforward (softarm/setpoint)",
        bus.port_counts::<SetpointService>()?.0,
    );
    need(
        "smc (softarm/command)",
        bus.port_counts::<CommandService>()?.0,
    );
    need(
        "pressure-io (softarm/applied)",
        bus.port_counts::<AppliedService>()?.0,
    );
    Ok(missing)
}

/// Waits (sleeping 10 ms at a time: start-up only) until every stage of the lockstep chain is
/// connected; returns false if the process should stop first.
pub fn wait_for_pipeline(bus: &Bus) -> Result<bool> {
    let start = Instant::now();
    let mut warned = Duration::ZERO;
    loop {
        let missing = missing_stages(bus)?;
        if missing.is_empty() {
            return Ok(true);
        }
        if start.elapsed() > warned + STALL_WARNING {
            warned += STALL_WARNING;
            tracing::warn!(?missing, "lockstep start: waiting for stages");
        }
        if !sleep(bus, Duration::from_millis(10)) {
            return Ok(false);
        }
    }
}

/// Takes the samples of `rx` one by one, passing each to `take`, until `take` returns true
/// (the sample the caller waited for; later samples stay buffered); sleeps on the listener
/// between samples. Returns false if the process should stop first. `what` names the awaited
/// sample in the stall warning.
pub fn wait_for<S: ServiceSpec>(
    rx: &Receiver<S>,
    what: &dyn Fn() -> String,
    mut take: impl FnMut(S::Payload) -> Result<bool>,
) -> Result<bool> {
    let mut start = Instant::now();
    let mut warned = Duration::ZERO;
    let mut errors = 0;
    loop {
        while let Some(sample) = rx.try_receive()? {
            // Progress: the stall warning counts from the last sample.
            start = Instant::now();
            warned = Duration::ZERO;
            if take(sample)? {
                return Ok(true);
            }
        }
        if stop_requested() {
            return Ok(false);
        }
        if start.elapsed() > warned + STALL_WARNING {
            warned += STALL_WARNING;
            tracing::warn!(service = S::NAME, waiting_for = what(), "no progress");
        }
        match rx.wait(Duration::from_millis(100)) {
            Ok(_) => errors = 0,
            // A signal interrupts the wait; any other failure three times in a row is fatal.
            Err(e) => {
                if stop_requested() {
                    return Ok(false);
                }
                errors += 1;
                if errors >= 3 {
                    return Err(e.into());
                }
            }
        }
    }
}

/// Runs a process's `main` body: installs the signal handler and logging, runs `body`, prints
/// its error (with causes, `{:#}`) and returns the exit code (0 on success, 1 on error).
pub fn main_with<E: std::fmt::Display>(
    name: &str,
    body: impl FnOnce() -> std::result::Result<(), E>,
) -> std::process::ExitCode {
    install_signal_handler();
    crate::telemetry::init(name);
    let result = body();
    crate::telemetry::flush();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Runs a WaitSet until `on_event` returns `Ok(false)` (done), an error, or a signal. The
/// callback gets each attachment that fired; it must drain the listeners it serves
/// ([`Receiver::drain_notifications`]) or the WaitSet spins.
pub fn run_waitset(
    waitset: &iceoryx2::prelude::WaitSet<crate::services::Ipc>,
    mut on_event: impl FnMut(
        iceoryx2::prelude::WaitSetAttachmentId<crate::services::Ipc>,
    ) -> Result<bool>,
) -> Result<()> {
    run_waitset_quiet(waitset, None, |id| match id {
        Some(id) => on_event(id),
        None => Ok(true),
    })
}

/// How long a WaitSet sleeps at most between checks of [`stop_requested`].
const WAITSET_POLL: Duration = Duration::from_millis(200);

/// [`run_waitset`] with deferred work: after a wake-up that called `on_event`, once `quiet`
/// passes without another, `on_event(None)` is called (once). A stage does there the work that
/// must not delay the next stage (which its publication has just woken, on the same core):
/// the estimator projects q^ there, after the smc and pressure-io are done with the frame.
/// `quiet = None` never calls it.
pub fn run_waitset_quiet(
    waitset: &iceoryx2::prelude::WaitSet<crate::services::Ipc>,
    quiet: Option<Duration>,
    mut on_event: impl FnMut(
        Option<iceoryx2::prelude::WaitSetAttachmentId<crate::services::Ipc>>,
    ) -> Result<bool>,
) -> Result<()> {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::waitset::WaitSetRunResult;
    let mut armed = false;
    loop {
        let mut failure = None;
        let mut done = false;
        let mut called = false;
        let timeout = match quiet {
            Some(q) if armed => q.min(WAITSET_POLL),
            _ => WAITSET_POLL,
        };
        let result = waitset.wait_and_process_once_with_timeout(
            |id| {
                called = true;
                match on_event(Some(id)) {
                    Ok(true) => CallbackProgression::Continue,
                    Ok(false) => {
                        done = true;
                        CallbackProgression::Stop
                    }
                    Err(e) => {
                        failure = Some(e);
                        CallbackProgression::Stop
                    }
                }
            },
            timeout,
        );
        if let Some(e) = failure {
            return Err(e);
        }
        if done {
            return Ok(());
        }
        if called {
            armed = quiet.is_some();
        } else if armed && matches!(result, Ok(WaitSetRunResult::AllEventsHandled)) {
            armed = false;
            if !on_event(None)? {
                return Ok(());
            }
        }
        match result {
            Ok(WaitSetRunResult::TerminationRequest) => {
                request_stop();
                return Ok(());
            }
            Ok(_) => {}
            Err(e) => {
                if stop_requested() {
                    return Ok(());
                }
                return Err(PipelineError::Invalid(format!(
                    "waiting on the WaitSet: {e:?}"
                )));
            }
        }
        if stop_requested() {
            return Ok(());
        }
    }
}

/// Creates a WaitSet of the ipc flavour.
pub fn waitset() -> Result<iceoryx2::prelude::WaitSet<crate::services::Ipc>> {
    iceoryx2::prelude::WaitSetBuilder::new()
        .create::<crate::services::Ipc>()
        .map_err(|e| PipelineError::Invalid(format!("cannot create a WaitSet: {e:?}")))
}

/// Turns a WaitSet attachment failure into an error naming what was attached.
pub fn attach_error(
    what: &'static str,
) -> impl FnOnce(iceoryx2::waitset::WaitSetAttachmentError) -> PipelineError {
    move |e| PipelineError::Invalid(format!("cannot attach {what} to the WaitSet: {e:?}"))
}
