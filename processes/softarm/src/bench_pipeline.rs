//! The real pipeline under `softarm bench`: the seven processes (sim backends) in a prefix of
//! their own, in real time (the critical path's latency from pressure-io's final
//! `LatencySummary`, and the CPU time of its processes) or in lockstep (throughput), with the
//! critical path's events on the mechanism given (`--events` of every stage) and its stages
//! waiting as given (`--wait`, `--wait-window-us`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use softarm::msg::LatencySummary;
use softarm::pipeline::affinity::CpuPlan;
use softarm::pipeline::window::WaitPolicy;
use softarm::pipeline::{self, EPOCH_ENV};
use softarm::services::{Bus, Events, LatencyService, PREFIX_ENV, RunConfig, cleanup_prefix};
use softarm::telemetry::TRACE_DIR_ENV;

use crate::bench_chain::{cpu_of, start_ready};

/// The flags of every stage for the critical path's `events` and `wait`.
fn path_args(events: Events, wait: WaitPolicy) -> Vec<String> {
    let mut a = vec!["--events".to_string(), events.name().to_string()];
    if let WaitPolicy::Window(w) = wait {
        a.extend([
            "--wait".to_string(),
            "window".to_string(),
            "--wait-window-us".to_string(),
            w.to_string(),
        ]);
    }
    a
}

/// The processes of the critical path, by binary name.
const CRITICAL_BINARIES: [&str; 4] = ["camera-sim", "estimator", "smc", "pressure-io"];

struct Stages {
    children: Vec<(&'static str, Child)>,
}

impl Stages {
    fn start(
        prefix: &str,
        clock: &str,
        duration_s: f64,
        log: &Path,
        extra_env: &[(String, String)],
        plan: &CpuPlan,
        path: &[String],
    ) -> anyhow::Result<Self> {
        let dir = pipeline::bin_dir()?;
        let mut env = vec![
            (PREFIX_ENV.to_string(), prefix.to_string()),
            (EPOCH_ENV.to_string(), pipeline::monotonic_ns().to_string()),
        ];
        env.extend_from_slice(extra_env);
        let mut s = Self {
            children: Vec::new(),
        };
        for name in pipeline::STAGES {
            let program = dir.join(name);
            if !program.exists() {
                bail!(
                    "{} is missing: build the pipeline first (cargo build --release --workspace)",
                    program.display()
                );
            }
            let mut args: Vec<String> = [
                "--clock",
                clock,
                "--scenario",
                "reach",
                "--duration",
                &duration_s.to_string(),
                "--prefix",
                prefix,
            ]
            .iter()
            .map(ToString::to_string)
            .collect();
            args.extend_from_slice(path);
            if name == "recorder" {
                args.extend(["--log".to_string(), log.display().to_string()]);
            }

            let (child, _lines) = start_ready(
                &program,
                &args,
                &env,
                plan.for_stage(name),
                Duration::from_secs(60),
            )?;
            s.children.push((name, child));
        }
        Ok(s)
    }

    /// Stops the stages in the launcher's order (the control chain first, pressure-io last).
    fn stop(&mut self) {
        for name in [
            "camera-sim",
            "estimator",
            "smc",
            "feedforward",
            "rig-sim",
            "recorder",
            "pressure-io",
        ] {
            if let Some((_, c)) = self.children.iter_mut().find(|(n, _)| *n == name) {
                if let Ok(None) = c.try_wait() {
                    let _ = Command::new("kill")
                        .args(["-TERM", &c.id().to_string()])
                        .status();
                }
                let deadline = Instant::now() + Duration::from_secs(5);
                while matches!(c.try_wait(), Ok(None)) && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }

    /// CPU time (ns) and involuntary context switches so far of the stages named in `names`
    /// (all their threads; [`cpu_of`]).
    fn cpu(&self, names: &[&str]) -> anyhow::Result<(u64, u64)> {
        let mut total = (0, 0);
        for (name, c) in &self.children {
            if names.contains(name) {
                let (ns, invol) = cpu_of(c.id())?;
                total.0 += ns;
                total.1 += invol;
            }
        }
        Ok(total)
    }

    /// Waits until every stage exited by itself (a lockstep run); false on timeout.
    fn wait_all(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self
                .children
                .iter_mut()
                .all(|(_, c)| !matches!(c.try_wait(), Ok(None)))
            {
                return true;
            }
            if Instant::now() > deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Stages {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// A scratch directory and prefix of one benchmark run, removed on drop.
struct Scratch {
    cfg: RunConfig,
    dir: PathBuf,
}

impl Scratch {
    fn new(tag: &str) -> anyhow::Result<Self> {
        let cfg = RunConfig::unique(tag);
        let dir = std::env::temp_dir().join(format!("softarm-bench-{}", cfg.prefix()));
        std::fs::create_dir_all(&dir)?;
        Ok(Self { cfg, dir })
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = cleanup_prefix(self.cfg.prefix());
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// What one real-time run of the pipeline measured.
#[derive(Debug, Clone, Copy)]
pub struct RealtimeRun {
    /// pressure-io's final latency summary.
    pub summary: LatencySummary,
    /// CPU time of the critical path's four processes (camera-sim, estimator, smc,
    /// pressure-io; all their threads), ms per s of the run from the last READY to the stop
    /// (1000: one core kept busy).
    pub cpu_ms_per_s: f64,
    /// Their involuntary context switches per s.
    pub involuntary_per_s: f64,
    /// CPU time of all seven processes, ms per s.
    pub cpu_all_ms_per_s: f64,
}

/// Runs the pipeline in real time for `duration_s` after the pre-roll, its stages placed by
/// `plan` (as the launcher does), its critical path on `events` and its stages waiting with
/// `wait`; returns pressure-io's final latency summary and the processes' CPU time. With
/// `trace`, every stage writes its span trace.
pub fn realtime(
    duration_s: f64,
    trace: bool,
    plan: &CpuPlan,
    events: Events,
    wait: WaitPolicy,
) -> anyhow::Result<RealtimeRun> {
    let scratch = Scratch::new("benchrt")?;
    let mut env = Vec::new();
    if trace {
        env.push((
            TRACE_DIR_ENV.to_string(),
            scratch.dir.join("spans").display().to_string(),
        ));
    }
    let (summary, cpu, cpu_all, wall) = {
        let bus = Bus::new("bench", &scratch.cfg)?;
        let rx = bus.open_receiver::<LatencyService>()?;
        let mut stages = Stages::start(
            scratch.cfg.prefix(),
            "realtime",
            duration_s,
            &scratch.dir.join("run.log"),
            &env,
            plan,
            &path_args(events, wait),
        )?;
        let all: Vec<&str> = pipeline::STAGES.to_vec();
        let t0 = Instant::now();
        let cpu0 = stages.cpu(&CRITICAL_BINARIES)?;
        let all0 = stages.cpu(&all)?;
        let end = t0 + Duration::from_secs_f64(softarm::sim::PREROLL_S + duration_s);
        while Instant::now() < end && !pipeline::stop_requested() {
            // Keep the subscriber's buffer short; the final summary is what counts.
            let _ = rx.latest()?;
            std::thread::sleep(Duration::from_millis(100));
        }
        let wall = t0.elapsed().as_secs_f64().max(1e-9);
        let cpu1 = stages.cpu(&CRITICAL_BINARIES)?;
        let all1 = stages.cpu(&all)?;
        stages.stop();
        let cpu = (cpu1.0.saturating_sub(cpu0.0), cpu1.1.saturating_sub(cpu0.1));
        (rx.latest()?, cpu, all1.0.saturating_sub(all0.0), wall)
    };
    Ok(RealtimeRun {
        summary: summary.context("pressure-io published no latency summary")?,
        cpu_ms_per_s: cpu.0 as f64 / 1e6 / wall,
        involuntary_per_s: cpu.1 as f64 / wall,
        cpu_all_ms_per_s: cpu_all as f64 / 1e6 / wall,
    })
}

/// Runs the pipeline in lockstep for `duration_s` after the pre-roll, placed by `plan`, on the
/// default events; returns the simulated seconds and the wall seconds from the last READY to
/// the last exit.
pub fn lockstep(duration_s: f64, plan: &CpuPlan) -> anyhow::Result<(f64, f64)> {
    let scratch = Scratch::new("benchls")?;
    let mut stages = Stages::start(
        scratch.cfg.prefix(),
        "lockstep",
        duration_s,
        &scratch.dir.join("run.log"),
        &[],
        plan,
        &path_args(Events::default(), WaitPolicy::Block),
    )?;
    let t0 = Instant::now();
    let simulated = softarm::sim::PREROLL_S + duration_s;
    if !stages.wait_all(Duration::from_secs_f64(simulated * 10.0 + 60.0)) {
        bail!("the lockstep pipeline did not finish");
    }
    let wall = t0.elapsed().as_secs_f64();
    for (name, c) in &mut stages.children {
        if let Ok(Some(st)) = c.try_wait()
            && !st.success()
        {
            bail!("lockstep stage {name} failed ({st})");
        }
    }
    Ok((simulated, wall))
}
