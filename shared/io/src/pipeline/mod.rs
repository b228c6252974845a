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
pub mod alarm;
pub use crate::node::{convert, watchdog};
pub mod bins;
pub mod driver;
pub mod replay;
pub mod supervision;
pub mod timer;
pub mod window;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
use nalgebra::Vector3;

pub use crate::time::{Clock, TickPlan};
pub use bins::{BinDirError, CameraSource, STAGES, Stage, bin_dir, bin_dir_of};

use crate::config::{ConfigError, Params};
use crate::control::controller::TipState;
use crate::control::{ControlConfig, PresetName};
use crate::node::watchdog::Timeouts;
use crate::node::{
    CameraNode, EstimatorNode, FeedforwardNode, NodeError, PressureIoNode, RigNode, SafePressure,
    SmcNode, Valves,
};
use crate::plant::Plant;
use crate::scenario::{SCENARIO_NAMES, Scenario, ScenarioError};
use crate::services::{
    AppliedService, Bus, BusError, CommandService, MarkerService, Receiver, RunConfig, ServiceSpec,
    SetpointService, StateService,
};
use crate::sim::SimError;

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
    /// A node failed.
    #[error(transparent)]
    Node(#[from] NodeError),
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
    /// Duration of the scenario after the 3 s pre-roll, s, > 0 (default: the scenario's).
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = crate::scenario::parse_duration_s)]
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
    /// Gain preset of the controller settings: "default" or "paper" (the presets the
    /// controller switches to by itself are not accepted).
    #[arg(long, default_value = "default", value_name = "default|paper")]
    pub preset: PresetName,
    /// The camera's frame rate, Hz, 1..=1000, overriding `[camera] rate_hz` of --config and
    /// --plant-config (and of the scenario): the camera runs at it and every watchdog of the
    /// critical path is derived from it (`softarm::node::watchdog::Timeouts`).
    #[arg(long, value_name = "HZ", value_parser = parse_camera_rate)]
    pub camera_rate: Option<f64>,
    /// Run only on these CPUs (kernel list syntax: `1`, `0,2`, `0-3`); default: wherever the
    /// scheduler puts it. The launcher's `--cpus` sets it per process.
    #[arg(long, value_name = "LIST")]
    pub cpus: Option<affinity::CpuList>,
    /// Start from vented valves (how the rig's valve controller powers up: the arm hanging)
    /// through the start sequence of `[start]` in --config: the smc ramps the pressures to the
    /// start pose's feedforward, waits until the camera's tip has settled and closes the loop;
    /// rig-sim's plant starts vented. Without it the arm starts at rest at the start pose.
    #[arg(long)]
    pub vented_start: bool,
    /// How the critical path's events (softarm/marker, softarm/state, softarm/command) are
    /// delivered: process-shared semaphores (the faster, measured by `softarm bench`) or
    /// iceoryx2's Unix datagram sockets. Every process of a run must be given the same.
    #[arg(
        long,
        value_enum,
        default_value = "semaphore",
        value_name = "semaphore|socket"
    )]
    pub events: crate::services::Events,
    /// How the critical path's stages (estimator, smc, pressure-io) wait for their input in real
    /// time: `block` sleeps in the kernel until a sample or the stage's deadline; `window` polls
    /// the listener, yielding the CPU between polls, from BEFORE ahead of each camera frame's
    /// expected arrival (a frame period after the last frame) to AFTER past it
    /// (--wait-window-us), and sleeps as `block` outside (`softarm bench --only pipeline`
    /// measures both). Every deadline stays exact. Other stages and lockstep ignore it.
    #[arg(long, value_enum, default_value = "block", value_name = "block|window")]
    pub wait: window::WaitMode,
    /// The window of `--wait window`, microseconds: BEFORE:AFTER the expected arrival, or one
    /// value for both, each at most 5000; the whole window at most half the frame period.
    #[arg(long, default_value = "200:200", value_name = "BEFORE:AFTER")]
    pub wait_window_us: window::SpinWindow,
}

/// The range of `--camera-rate`, Hz.
pub const CAMERA_RATE_RANGE_HZ: std::ops::RangeInclusive<f64> = 1.0..=1000.0;

/// Parses `--camera-rate`: a frame rate in Hz within [`CAMERA_RATE_RANGE_HZ`].
pub fn parse_camera_rate(v: &str) -> std::result::Result<f64, String> {
    let hz: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{v}` is not a number of Hz"))?;
    if hz.is_finite() && CAMERA_RATE_RANGE_HZ.contains(&hz) {
        Ok(hz)
    } else {
        Err(format!(
            "the camera rate must be within {}..={} Hz, got {v}",
            CAMERA_RATE_RANGE_HZ.start(),
            CAMERA_RATE_RANGE_HZ.end()
        ))
    }
}

pub use crate::clock::monotonic_ns;

static STOP: AtomicBool = AtomicBool::new(false);
/// The signal that requested the stop (0: none, or a stop for another reason).
static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);

/// Installs iceoryx2's signal handler (SIGINT and SIGTERM are then recorded instead of killing
/// the process). Call it first thing in `main`: a signal before it ends the process at once.
pub fn install_signal_handler() {
    latch_signal();
}

/// Takes iceoryx2's last signal into the process's stop latch. iceoryx2 keeps one signal, the
/// last, in one slot that any later signal it catches overwrites (SIGCONT too) and that a
/// read empties: a process that must never miss a stop (the launcher) blocks its signals and
/// reads them from a signalfd instead, and records them with [`record_stop_signal`].
fn latch_signal() {
    let sig = match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) => nix::sys::signal::Signal::SIGINT as i32,
        Some(NonFatalFetchableSignal::Terminate) => nix::sys::signal::Signal::SIGTERM as i32,
        _ => return,
    };
    record_stop_signal(sig);
}

/// Records that signal `sig` requested the stop (the first such signal is kept).
pub fn record_stop_signal(sig: i32) {
    let _ = STOP_SIGNAL.compare_exchange(0, sig, Ordering::Relaxed, Ordering::Relaxed);
    STOP.store(true, Ordering::Relaxed);
}

/// True once SIGINT or SIGTERM has arrived (latched), or a stop was requested otherwise.
pub fn stop_requested() -> bool {
    latch_signal();
    STOP.load(Ordering::Relaxed)
}

/// The signal that requested the stop, if one did (SIGINT, SIGTERM, or what
/// [`record_stop_signal`] recorded).
pub fn stop_signal() -> Option<i32> {
    stop_requested();
    match STOP_SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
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

impl CommonArgs {
    /// The flags that give a process these arguments (parsing them gives `self` back): the
    /// scenario, the prefix, the clock, then each optional flag that is set, and the preset,
    /// the camera rate, the CPUs, the events and the wait when not the defaults. The launcher and `softarm bench` hand them to
    /// every stage.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = vec!["--scenario".to_string(), self.scenario.clone()];
        if let Some(p) = &self.prefix {
            a.extend(["--prefix".into(), p.clone()]);
        }
        a.extend(["--clock".into(), self.clock.name().into()]);
        if let Some(d) = self.duration {
            a.extend(["--duration".into(), d.to_string()]);
        }
        if let Some(s) = self.seed {
            a.extend(["--seed".into(), s.to_string()]);
        }
        for (flag, v) in [
            ("--config", &self.config),
            ("--control", &self.control),
            ("--plant-config", &self.plant_config),
        ] {
            if let Some(p) = v {
                a.extend([flag.into(), p.display().to_string()]);
            }
        }
        if let Some(m) = self.plant {
            a.extend(["--plant".into(), m.name().into()]);
        }
        if self.preset.as_str() != PresetName::DEFAULT {
            a.extend(["--preset".into(), self.preset.to_string()]);
        }
        if let Some(hz) = self.camera_rate {
            a.extend(["--camera-rate".into(), hz.to_string()]);
        }
        if let Some(c) = &self.cpus {
            a.extend(["--cpus".into(), c.to_string()]);
        }
        if self.vented_start {
            a.push("--vented-start".into());
        }
        if self.events != crate::services::Events::default() {
            a.extend(["--events".into(), self.events.name().into()]);
        }
        if self.wait != window::WaitMode::default() {
            a.extend(["--wait".into(), self.wait.name().into()]);
        }
        if self.wait_window_us != window::SpinWindow::default() {
            a.extend(["--wait-window-us".into(), self.wait_window_us.to_string()]);
        }
        a
    }
}

/// The gain presets a run may be started with (`--preset`): every preset of `control` but the
/// ones the controller switches to by itself (`contact_preset`, `[authority_schedule]
/// preset`), which are internal; `default` is always a run preset.
pub fn run_presets(control: &ControlConfig) -> Vec<&str> {
    let internal = |name: &str| {
        name != PresetName::DEFAULT
            && (control
                .contact_preset
                .as_ref()
                .is_some_and(|p| p.as_str() == name)
                || control
                    .authority_schedule
                    .as_ref()
                    .is_some_and(|a| a.preset.as_str() == name))
    };
    control
        .presets
        .keys()
        .map(PresetName::as_str)
        .filter(|n| !internal(n))
        .collect()
}

/// Checks `--preset name` against [`run_presets`]: an unknown or internal preset is refused,
/// naming the run presets.
pub fn check_run_preset(control: &ControlConfig, name: &str) -> std::result::Result<(), String> {
    let run = run_presets(control);
    if run.contains(&name) {
        return Ok(());
    }
    let why = if control.presets.contains_key(name) {
        format!(
            "preset `{name}` is internal (the controller switches to it by itself, on contact or \
             on lost authority)"
        )
    } else {
        format!("unknown preset `{name}`")
    };
    Err(format!("{why}: the run presets are {}", run.join(", ")))
}

/// Loads a scenario by compiled-in name or file path.
pub fn load_scenario(name: &str) -> Result<Scenario> {
    if Scenario::is_compiled_in(name) {
        Ok(Scenario::load_named(name)?)
    } else if Path::new(name).exists() {
        Ok(Scenario::load(Path::new(name))?)
    } else {
        Err(PipelineError::Invalid(format!(
            "unknown scenario `{name}`: give one of {}, external or a scenario file path",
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
    /// Gain preset (a run preset of the controller settings: [`check_run_preset`]).
    pub preset: PresetName,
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
    /// The run starts from vented valves through the start sequence (`--vented-start`).
    pub vented_start: bool,
    /// How the critical path's stages wait for their input (`--wait`, `--wait-window-us`).
    pub wait: window::WaitPolicy,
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
        check_run_preset(&control, args.preset.as_str()).map_err(PipelineError::Invalid)?;
        let preset = args.preset.clone();
        let mut scenario = load_scenario(&args.scenario)?;
        if let Some(d) = args.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(PipelineError::Invalid(format!(
                    "--duration must be a finite number of seconds > 0, got {d}"
                )));
            }
            scenario.duration_s = d;
        }
        let mut params = scenario.params(&base);
        if let Some(hz) = args.camera_rate {
            params.set_camera_rate(hz);
        }
        // A trajectory the arm cannot follow is refused here, naming the waypoint.
        scenario.check_reachable(&params)?;
        let run = match &args.prefix {
            Some(p) => RunConfig::with_prefix(p)?,
            None => RunConfig::from_env()?,
        }
        .with_events(args.events);
        let wait = window::WaitPolicy::of(args.wait, args.wait_window_us);
        wait.check(frame_period_of(&params))
            .map_err(PipelineError::Invalid)?;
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
            preset,
            params,
            control,
            scenario,
            run,
            mode: args.clock,
            plan,
            clock,
            run_start_ns: epoch.unwrap_or_else(monotonic_ns),
            vented_start: args.vented_start,
            wait,
        })
    }

    /// How a critical-path stage of this run waits for its input: `--wait` in real time,
    /// blocking in lockstep (a lockstep stage's input comes when the clock moves, not at the
    /// camera's rate).
    pub fn input_wait(&self) -> window::WaitPolicy {
        if self.clock.is_lockstep() {
            window::WaitPolicy::Block
        } else {
            self.wait
        }
    }

    /// The configured camera frame period (`[camera] rate_hz`, `--camera-rate`).
    pub fn frame_period(&self) -> Duration {
        frame_period_of(&self.params)
    }

    /// Opens this process's iceoryx2 node.
    pub fn bus(&self) -> Result<Bus> {
        Ok(Bus::new(self.name, &self.run)?)
    }

    /// The plant at its start: at rest under the start point's feedforward, or hanging under
    /// vented valves with `--vented-start` ([`crate::scenario::Scenario::start_plant`]).
    pub fn start_plant(&self) -> Result<Box<dyn Plant>> {
        let p_start = if self.vented_start {
            crate::plant::vented_pressures(self.params.plant_params())
        } else {
            FeedforwardNode::start_of(&self.params, &self.scenario)
                .p_ff_pa
                .as_slice()
                .to_vec()
        };
        Ok(self
            .scenario
            .start_plant(&self.params, &p_start)
            .map_err(crate::sim::SimError::from)?)
    }

    /// The estimate the controller holds before the first camera frame: the true tip of the
    /// plant at its start ([`RunSetup::start_plant`]), at rest, at time 0 (as in the
    /// simulation).
    pub fn start_estimate(&self) -> Result<TipState> {
        let state = self.start_plant()?.state();
        Ok(TipState {
            t_s: 0.0,
            position_m: state.tip_m,
            velocity_m_s: Vector3::zeros(),
        })
    }

    /// The rig node of the run: the plant at its start.
    pub fn rig_node(&self) -> Result<RigNode> {
        Ok(RigNode::new(
            self.start_plant()?,
            self.plan.dt_s,
            self.clock.is_lockstep(),
        ))
    }

    /// The camera node of the run: the physical camera, of the plant's own parameters
    /// ([`Params::plant_params`], as in [`crate::sim::run`]).
    pub fn camera_node(&self) -> Result<CameraNode> {
        Ok(
            CameraNode::new(&self.params.plant_params().camera, self.seed, self.clock)
                .map_err(NodeError::from)?,
        )
    }

    /// The watchdog timeouts of the run, derived from the configured camera rate and the
    /// control rate as in [`crate::sim::run`] ([`Timeouts::for_rates`]).
    pub fn timeouts(&self) -> Timeouts {
        Timeouts::of(&self.params, &self.control)
    }

    /// The estimator node of the run, its frame watchdog tripping after `frame_timeout`.
    pub fn estimator_node(&self, frame_timeout: Duration) -> Result<EstimatorNode> {
        Ok(EstimatorNode::new(
            &self.params,
            &self.control,
            self.start_estimate()?,
            frame_timeout,
            self.clock,
        ))
    }

    /// The feedforward node of the run.
    pub fn feedforward_node(&self) -> FeedforwardNode {
        FeedforwardNode::new(&self.params, &self.scenario, self.plan)
    }

    /// The smc node of the run, its state watchdog tripping after `state_timeout` (with the
    /// start sequence of `[start]` if the run starts vented).
    pub fn smc_node(&self, state_timeout: Duration) -> Result<SmcNode> {
        let smc = SmcNode::new(
            &self.params,
            &self.control,
            &self.preset,
            self.scenario.controller.mode,
            self.plan,
            state_timeout,
            self.clock,
        )?;
        Ok(if self.vented_start {
            smc.with_start(self.params.start.clone(), self.params.arm.p_min_pa)
        } else {
            smc
        })
    }

    /// The pressure-io node of the run over `valves`.
    pub fn pressure_io_node<V: Valves>(
        &self,
        valves: V,
        safe: SafePressure,
        command_timeout: Duration,
    ) -> PressureIoNode<V> {
        PressureIoNode::new(
            valves,
            self.params.arm.p_min_pa,
            self.params.arm.p_max_pa,
            safe,
            command_timeout,
        )
        .with_rate_limit(self.params.actuator.rate_limit_pa_per_s)
    }

    /// The time stamp of "now": the tick time `k` in lockstep, `CLOCK_MONOTONIC` in real time.
    pub fn stamp(&self, k: u64) -> u64 {
        match self.clock {
            Clock::Lockstep(plan) => plan.t_ns(k),
            Clock::Realtime { .. } => monotonic_ns(),
        }
    }
}

/// The camera frame period of `params` (`[camera] rate_hz`).
fn frame_period_of(params: &Params) -> Duration {
    Duration::try_from_secs_f64(1.0 / params.camera.rate_hz).unwrap_or(Duration::MAX)
}

/// What a lockstep stage waits for: the critical-path services that still lack a publisher.
/// A process opens its subscribers before its publishers, so when every one of these has a
/// publisher, every stage's inputs are connected and tick 0 can start.
pub fn missing_stages(bus: &Bus) -> Result<Vec<String>> {
    /// `stage (service)` if `S` has no publisher yet.
    fn need<S: ServiceSpec>(bus: &Bus, stage: &str, missing: &mut Vec<String>) -> Result<()> {
        if bus.port_counts::<S>()?.0 == 0 {
            missing.push(format!("{stage} ({})", S::NAME));
        }
        Ok(())
    }
    let mut missing = Vec::new();
    need::<MarkerService>(bus, "camera", &mut missing)?;
    need::<StateService>(bus, "estimator", &mut missing)?;
    need::<SetpointService>(bus, "feedforward", &mut missing)?;
    need::<CommandService>(bus, "smc", &mut missing)?;
    need::<AppliedService>(bus, "pressure-io", &mut missing)?;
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

/// What a lockstep stage sleeps on in [`wait_for`]: a [`Receiver`] on socket events (a timed
/// wait), or an [`alarm::Input`] (a blocking wait, its alarm at the stall warning): a stage
/// on the critical path waits on its input the same way in lockstep as in real time.
pub trait Awaited<S: ServiceSpec> {
    /// The receiver.
    fn rx(&self) -> &Receiver<S>;
    /// Sleeps until a notification comes or `timeout` passes (a signal may end it earlier).
    fn sleep(&self, timeout: Duration) -> Result<()>;
}

impl<S: ServiceSpec> Awaited<S> for Receiver<S> {
    fn rx(&self) -> &Receiver<S> {
        self
    }
    fn sleep(&self, timeout: Duration) -> Result<()> {
        // A timed wait on a socket is a clean sleep; 100 ms at most between stop checks.
        self.wait(timeout.min(Duration::from_millis(100)))?;
        Ok(())
    }
}

impl<S: ServiceSpec> Awaited<S> for alarm::Input<S> {
    fn rx(&self) -> &Receiver<S> {
        self.receiver()
    }
    fn sleep(&self, timeout: Duration) -> Result<()> {
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        self.wait_until(Some(deadline))?;
        Ok(())
    }
}

/// Takes the samples of `rx` one by one, passing each to `take`, until `take` returns true
/// (the sample the caller waited for; later samples stay buffered); sleeps on the listener
/// between samples. Returns false if the process should stop first. `what` names the awaited
/// sample in the stall warning.
pub fn wait_for<S: ServiceSpec>(
    input: &impl Awaited<S>,
    what: &dyn Fn() -> String,
    mut take: impl FnMut(S::Payload) -> Result<bool>,
) -> Result<bool> {
    let rx = input.rx();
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
        let next_warning = (warned + STALL_WARNING).saturating_sub(start.elapsed());
        match input.sleep(next_warning.max(Duration::from_millis(1))) {
            Ok(()) => errors = 0,
            // A signal interrupts the wait; any other failure three times in a row is fatal.
            Err(e) => {
                if stop_requested() {
                    return Ok(false);
                }
                errors += 1;
                if errors >= 3 {
                    return Err(e);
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
    supervision::watch_launcher();
    crate::telemetry::init(name);
    let result = body();
    // The body's node and ports are gone: with the launcher dead, the last stage cleans up.
    supervision::cleanup_if_last();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        common: CommonArgs,
    }

    /// The presets the controller schedules by itself are refused on the command line, with
    /// the run presets named; the two run presets are accepted.
    #[test]
    fn internal_presets_are_not_run_presets() {
        let c = ControlConfig::default_control();
        assert_eq!(
            c.contact_preset.as_ref().map(PresetName::as_str),
            Some("contact")
        );
        assert_eq!(run_presets(&c), ["default", "paper"]);
        for ok in ["default", "paper"] {
            assert_eq!(check_run_preset(&c, ok), Ok(()));
        }
        for internal in ["contact", "blocked"] {
            let e = check_run_preset(&c, internal).expect_err("internal");
            assert!(
                e.contains(&format!("preset `{internal}` is internal"))
                    && e.ends_with("the run presets are default, paper"),
                "{e}"
            );
        }
        let e = check_run_preset(&c, "fast").expect_err("unknown");
        assert!(
            e.starts_with("unknown preset `fast`: the run presets"),
            "{e}"
        );
    }

    /// `to_args` is the inverse of parsing: every flag survives the round trip.
    #[test]
    fn common_args_round_trip_through_their_flags() {
        use clap::Parser;
        let args = [
            "x",
            "--scenario",
            "swing",
            "--prefix",
            "p_",
            "--clock",
            "lockstep",
            "--duration",
            "1.5",
            "--seed",
            "7",
            "--config",
            "a.toml",
            "--control",
            "c.toml",
            "--plant-config",
            "plant.toml",
            "--plant",
            "cosserat",
            "--preset",
            "paper",
            "--camera-rate",
            "60",
            "--cpus",
            "0-1",
            "--events",
            "socket",
            "--wait",
            "window",
            "--wait-window-us",
            "150:80",
        ];
        let parsed = Cli::parse_from(args).common;
        let again = Cli::parse_from(std::iter::once("x".to_string()).chain(parsed.to_args()));
        assert_eq!(format!("{:?}", again.common), format!("{parsed:?}"));
        assert_eq!(parsed.to_args(), args[1..]);
    }
}
