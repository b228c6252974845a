//! The run's plan, built from the flags and the profile before anything starts: the settings
//! the flags leave open (real time, vented start), the run's prefix, log and duration, the
//! environment every stage gets, and every stage's program and arguments.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use softarm::pipeline::affinity::{self, CpuList, CpuPlan};
use softarm::pipeline::supervision::LAUNCHER_PID_ENV;
use softarm::pipeline::{self, EPOCH_ENV};
use softarm::services::{PREFIX_ENV, RunConfig};
use softarm::sim::PREROLL_S;

use crate::profile::{self, Profile, StagePlan};
use crate::{Cli, OnOff, trace};

/// Everything a run needs to know before its first stage starts.
pub struct Plan {
    /// The flags as given (`--cpus` resolved).
    pub cli: Cli,
    /// SCHED_FIFO and locked memory for the critical path (`--realtime`, or the profile's).
    pub realtime: bool,
    /// Start from vented valves (`--vented-start`, or the profile's).
    pub vented_start: bool,
    /// The run's iceoryx2 configuration (prefix and events).
    pub run: RunConfig,
    /// The recorder's log.
    pub log: PathBuf,
    /// Directory of the process binaries.
    pub bin_dir: PathBuf,
    /// The parameters, controller settings and scenario every stage loads.
    pub setup: pipeline::RunSetup,
    /// The run's length with the pre-roll, s.
    pub run_s: f64,
    /// The run's epoch (`CLOCK_MONOTONIC` ns), handed to every stage for the traces.
    pub epoch_ns: u64,
    /// The environment every stage gets.
    pub env: Vec<(String, String)>,
    /// Where the stages write their spans (`--trace`).
    pub span_dir: Option<PathBuf>,
    /// The stages in start order.
    pub stages: Vec<StagePlan>,
    /// How long each stage may take to print READY.
    pub ready_timeout: Duration,
}

impl Plan {
    /// The plan of the run the flags `cli` ask for; errors for flags that contradict each
    /// other or files that do not load.
    pub fn new(mut cli: Cli) -> anyhow::Result<Plan> {
        cli.cpus = cli.cpus.resolve(!cli.lockstep);
        let realtime = realtime(&cli)?;
        let bin_dir = match &cli.bin_dir {
            Some(d) => d.clone(),
            None => pipeline::bin_dir()?,
        };
        let run = match &cli.prefix {
            Some(p) => RunConfig::with_prefix(p)?,
            None => RunConfig::unique("run"),
        }
        .with_events(cli.events);
        let prefix = run.prefix().to_string();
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
        let setup_args = common_args(&cli, &prefix, vented_start);
        let common = setup_args.to_args();
        let setup = pipeline::RunSetup::load("softarm-launch", &setup_args)?;
        let run_s = PREROLL_S + setup.scenario.duration_s;
        let epoch_ns = pipeline::monotonic_ns();
        let span_dir = cli.trace.as_deref().map(trace::span_dir);
        let env = environment(&prefix, epoch_ns, span_dir.as_deref());
        let stages = profile::stages(
            cli.profile,
            cli.camera.as_deref(),
            &cli.rig,
            &bin_dir,
            &common,
            &log,
            cli.lockstep,
        )?;
        let ready_timeout = Duration::from_secs_f64(cli.ready_timeout.max(1.0));
        Ok(Plan {
            cli,
            realtime,
            vented_start,
            run,
            log,
            bin_dir,
            setup,
            run_s,
            epoch_ns,
            env,
            span_dir,
            stages,
            ready_timeout,
        })
    }

    /// Whether the run is in simulated time.
    pub fn lockstep(&self) -> bool {
        self.cli.lockstep
    }

    /// The run's prefix.
    pub fn prefix(&self) -> &str {
        self.run.prefix()
    }

    /// Where stage `name` runs: its CPUs (`--cpus`) and its SCHED_FIFO priority (`--realtime`).
    pub fn placement(&self, name: &str) -> (Option<&CpuList>, Option<u8>) {
        let priority = if self.realtime {
            affinity::realtime_priority(name)
        } else {
            None
        };
        (self.cli.cpus.for_stage(name), priority)
    }

    /// The `--dry-run` listing: the stages that would start, then the settings of the camera
    /// and the valves' link.
    pub fn print_dry_run(&self) -> anyhow::Result<()> {
        print!(
            "{}",
            profile::dry_run(&self.stages, &self.env, &self.cli.cpus, self.realtime)
        );
        print!(
            "{}",
            profile::settings_listing(
                self.cli.profile,
                self.cli.camera.as_deref(),
                &self.cli.rig,
                &self.setup.params.plant_params().camera,
            )?
        );
        Ok(())
    }

    /// Creates the span directory of `--trace`, if any.
    pub fn create_span_dir(&self) -> anyhow::Result<()> {
        if let Some(dir) = &self.span_dir {
            trace::create_span_dir(dir)
                .with_context(|| format!("creating the span directory {}", dir.display()))?;
        }
        Ok(())
    }

    /// Prints what the run is: its clock, scenario, length, prefix, log and CPUs, and the
    /// vented start's settings.
    pub fn announce(&self) {
        let cli = &self.cli;
        println!(
            "softarm-launch: {} run of `{}` ({:.1} s with the pre-roll), prefix {}, log {}, CPUs {}",
            if cli.lockstep {
                "lockstep"
            } else if self.realtime {
                "real-time (--realtime: SCHED_FIFO, memory locked)"
            } else {
                "real-time"
            },
            cli.scenario,
            self.run_s,
            self.prefix(),
            self.log.display(),
            match &cli.cpus {
                CpuPlan::Auto | CpuPlan::Off => "left to the scheduler".to_string(),
                CpuPlan::Split { critical, rest } => format!(
                    "{critical} (camera, estimator, smc, pressure-io) and {rest} (the rest)"
                ),
            }
        );
        if self.vented_start {
            let st = &self.setup.params.start;
            println!(
                "softarm-launch: vented start: ramp to the start pose's feedforward at {:.2} \
                 MPa/s, then the loop closes once the tip moves at most {:.1} mm/s over {} s \
                 (else the start fails after {} s)",
                st.ramp_rate_pa_per_s * 1e-6,
                st.settle_speed_m_s * 1e3,
                st.settle_window_s,
                st.timeout_s
            );
        }
    }
}

/// `--realtime` resolved: as given (refused with `--lockstep`), else on for a real-time run of
/// the rig profile.
fn realtime(cli: &Cli) -> anyhow::Result<bool> {
    Ok(match (cli.realtime, cli.profile) {
        (Some(OnOff::On), _) if cli.lockstep => bail!(
            "--realtime is for real-time runs: a lockstep run computes flat out, and on \
             SCHED_FIFO it would take the CPUs from everything else"
        ),
        (Some(v), _) => v == OnOff::On,
        (None, Profile::Rig) => !cli.lockstep,
        (None, Profile::Sim) => false,
    })
}

/// The flags every stage gets.
fn common_args(cli: &Cli, prefix: &str, vented_start: bool) -> pipeline::CommonArgs {
    pipeline::CommonArgs {
        config: cli.config.clone(),
        control: cli.control.clone(),
        plant_config: cli.plant_config.clone(),
        plant: cli.plant,
        scenario: cli.scenario.clone(),
        duration: cli.duration,
        prefix: Some(prefix.to_string()),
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
        wait: cli.wait,
        wait_window_us: cli.wait_window_us,
    }
}

/// The environment every stage gets: the run's prefix and epoch, the launcher's pid (each
/// stage asks the kernel for SIGTERM when the launcher dies: supervision.rs) and, with
/// `--trace`, the span directory.
fn environment(
    prefix: &str,
    epoch_ns: u64,
    span_dir: Option<&std::path::Path>,
) -> Vec<(String, String)> {
    let mut env = vec![
        (PREFIX_ENV.to_string(), prefix.to_string()),
        (EPOCH_ENV.to_string(), epoch_ns.to_string()),
        (LAUNCHER_PID_ENV.to_string(), std::process::id().to_string()),
    ];
    if let Some(dir) = span_dir {
        env.push((
            softarm::telemetry::TRACE_DIR_ENV.to_string(),
            dir.display().to_string(),
        ));
    }
    env
}
