//! `softarm bench`: the latency of the pipeline's critical path beside bare chains of the same
//! shape ([`crate::bench_chain`]: iceoryx2 with WaitSets, iceoryx2 with semaphore events and
//! blocking waits, Unix domain sockets; with their CPU time), the lockstep
//! pipeline's throughput ([`crate::bench_pipeline`]), the cost of the per-tick spans, and
//! medians (and p99) of the model's computations, and the closed-loop simulation's speed per
//! core on both plants ([`closed_loop`]), all measured in one run (`--only` runs one part).
//!
//! Each figure times batches of calls and reports the median and 99th percentile of the
//! per-call time over the batches, so a shared, noisy machine shows in the p99 and not in the
//! median. Results print as a markdown table and, with `--json`, as JSON.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use nalgebra::{DVector, Vector3};
use serde::Serialize;
use softarm::config::Params;
use softarm::model::arm::{ArmModel, Statics};
use softarm::model::kinematics::{BackbonePoint, Kinematics};
use softarm::model::statics::nearest_equilibrium;
use softarm::msg::{LatencyStage, LatencySummary, Percentiles};
use softarm::pipeline::affinity::CpuPlan;
use softarm::pipeline::window::{SpinWindow, WaitPolicy};
use softarm::plant::PccPlant;
use softarm::services::Events;
use tracing_subscriber::Layer as _;

#[path = "bench_closed_loop.rs"]
pub mod closed_loop;
#[path = "bench_load.rs"]
pub mod load;

/// A part of `softarm bench` that runs on its own (`--only`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchPart {
    /// The closed-loop simulation's speed on both plants (`closed_loop_realtime_factor`): a
    /// camera run of `track` per plant, three times each; a few seconds.
    ClosedLoop,
    /// The real-time pipeline under a CPU hog on every CPU (issue 15): three launcher runs of
    /// `reach` of `--seconds` each (unloaded; loaded; loaded with `--realtime`), their missed
    /// deadlines, safe-state outages, control-period jitter and tracking error.
    Load,
    /// The lockstep pipeline's speed (`lockstep_realtime_factor`): simulated s per wall s of
    /// one run of `reach` through the processes, 10 s after the pre-roll (1 s with `--quick`).
    Lockstep,
    /// The four bare chains (iceoryx2 with WaitSets, iceoryx2 with semaphore events and
    /// blocking waits, the same with the wait window, Unix domain sockets), each placed by
    /// `--cpus` and left to the scheduler, with their processes' CPU time (`chains`); 20 s
    /// each (2 s with `--quick`).
    Chains,
    /// The real-time pipeline with each event mechanism of its critical path (`--events
    /// semaphore`, `socket`) and each wait (`--wait block`, `window`), each placed by `--cpus`
    /// and left to the scheduler, with the CPU time of the critical path's processes, beside
    /// the four bare chains of the same run (`pipeline_by_events`, `chains`); 20 s each (2 s
    /// with `--quick`).
    Pipeline,
}

/// Arguments of `softarm bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Write the figures as JSON; `-` writes them to standard output instead of the table.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Fewer samples (a smoke run: the figures are noisier).
    #[arg(long)]
    quick: bool,
    /// Where the processes run, as `softarm-launch --cpus`: `auto` (in real time the critical
    /// path's processes, and every process of the bare chains, on the last CPU, the rest on
    /// the others; lockstep left to the scheduler), `off` (the scheduler decides), or
    /// CRITICAL:REST (e.g. `1:0`, also in lockstep). With a placement, the real-time pipeline
    /// is also measured once unplaced, for comparison.
    #[arg(long, default_value = "auto", value_name = "auto|off|CRITICAL:REST")]
    cpus: CpuPlan,
    /// Run only this part and report only its figures (`--json`: the `machine` and that key).
    #[arg(long, value_enum, value_name = "PART")]
    only: Option<BenchPart>,
    /// With `--only load`: each run's seconds after the 3 s pre-roll, > 0.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    seconds: f64,
    /// The wait window of the `--wait window` rows (the pipeline's and the bare chain's), us:
    /// BEFORE:AFTER each frame's expected arrival, as `softarm-launch --wait-window-us`.
    #[arg(long, default_value = "200:200", value_name = "BEFORE:AFTER")]
    wait_window_us: SpinWindow,
}

/// Median and tail of one measured operation, microseconds per call.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// What was measured.
    pub name: String,
    /// Median per call, us.
    pub median_us: f64,
    /// 99th percentile per call, us.
    pub p99_us: f64,
    /// Number of batches timed.
    pub samples: usize,
}

/// Times `f` in `samples` batches of `batch` calls.
pub fn measure(name: &str, samples: usize, batch: usize, mut f: impl FnMut()) -> Figure {
    for _ in 0..batch.min(100) {
        f();
    }
    let mut per_call: Vec<f64> = (0..samples)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..batch {
                f();
            }
            t0.elapsed().as_secs_f64() * 1e6 / batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    let q = |p: f64| per_call[((per_call.len() - 1) as f64 * p).round() as usize];
    Figure {
        name: name.to_string(),
        median_us: q(0.5),
        p99_us: q(0.99),
        samples,
    }
}

/// Cost of the model's main computations for one segment count.
#[derive(Debug, Clone, Serialize)]
pub struct Scaling {
    /// Segments n.
    pub segments: usize,
    /// Median SMC tick (projection + law), us.
    pub smc_tick_us: f64,
    /// Median warm f_xg solve, us.
    pub ff_warm_us: f64,
    /// Median cost of one RK4 plant step (4 mass points per segment; the step shrinks as
    /// (4/n)^3 for n > 4 to stay stable), us.
    /// (`null` where the plant diverged at that step: it is reported, not hidden).
    pub plant_step_us: Option<f64>,
}

/// The control-tick stage with the default preset of the compiled-in `launch/control.toml`.
fn default_controller(params: &Params) -> anyhow::Result<softarm::control::controller::Controller> {
    let control = softarm::control::ControlConfig::default_control();
    let gains = control
        .preset("default")
        .map_err(anyhow::Error::msg)?
        .clone();
    Ok(softarm::control::controller::Controller::new(
        params,
        gains,
        softarm::control::controller::ControlMode::SlidingMode,
    ))
}

/// The arm of `params` cut into `n` sections of one segment each (same total length and mass).
fn arm_with_sections(params: &Params, n: usize) -> Params {
    let mut p = params.clone();
    let total = params.arm.section_natural_length_m * params.arm.sections as f64;
    p.arm.sections = n;
    p.arm.section_natural_length_m = total / n as f64;
    p
}

/// The reach move of the figures: from the straight arm's tip 0.16 m out and 0.03 m up.
const REACH: (Vector3<f64>, Vector3<f64>) =
    (Vector3::new(0.0, 0.0, 0.56), Vector3::new(0.16, 0.0, 0.53));

/// The feedforward stage (static model) solving the 2 s reach move 0.16 m out, one setpoint
/// every 1 ms, each warm-started as the stage does: `samples` batches cover the whole move
/// once (2000 solves; the first ones, at rest, are the warm-up).
fn ff_warm_along_reach(params: &Params, name: &str, samples: usize) -> Figure {
    const STEPS: usize = 2000;
    let (start, goal) = REACH;
    let mut ff = softarm::control::feedforward::Feedforward::new(
        params,
        Vec::new(),
        softarm::control::feedforward::FeedforwardModel::Static,
    );
    let batch = STEPS.div_ceil(samples.max(1));
    let mut k = 0usize;
    measure(name, samples, batch, || {
        let s = (k % STEPS) as f64 / STEPS as f64;
        let blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let x = start + (goal - start) * blend;
        black_box(ff.setpoint(
            k as f64 * 1e-3,
            &softarm::trajectory::TrajectorySample::at_rest(x),
        ));
        k += 1;
    })
}

fn scaling(params: &Params, n: usize, samples: usize) -> anyhow::Result<Scaling> {
    let pn = arm_with_sections(params, n);
    let (start, goal) = REACH;
    let ff = ff_warm_along_reach(&pn, "ff", samples);
    // SMC tick at the goal.
    let mut ctrl = default_controller(&pn)?;
    let mut ffs = softarm::control::feedforward::Feedforward::new(
        &pn,
        Vec::new(),
        softarm::control::feedforward::FeedforwardModel::Static,
    );
    let sp = ffs.setpoint(0.0, &softarm::trajectory::TrajectorySample::at_rest(goal));
    let est = softarm::control::controller::TipState {
        t_s: 0.0,
        position_m: goal + Vector3::new(0.002, 0.0, -0.001),
        velocity_m_s: Vector3::new(0.01, 0.0, 0.0),
    };
    let smc = measure("smc", samples, 50, || {
        black_box(ctrl.tick(0.001, 1e-3, black_box(&est), &sp));
    });
    // Plant of n segments: n/2 sections of two segments (n = 2: one section of two).
    let mut pp = params.clone();
    pp.arm.sections = (n / 2).max(1);
    pp.arm.section_natural_length_m =
        params.arm.section_natural_length_m * params.arm.sections as f64 / pp.arm.sections as f64;
    pp.plant.segments_per_section = n / pp.arm.sections;
    // Shorter segments vibrate faster: the stable RK4 step shrinks about as (4/n)^3.
    pp.plant.dt_s = (params.plant.dt_s * (4.0 / n as f64).powi(3)).min(params.plant.dt_s);
    let pm = ArmModel::plant(&pp.arm, &pp.plant);
    let mut pst = Statics::new(pm.clone());
    let p0 = vec![1.5e5; pm.chambers()];
    let near = nearest_equilibrium(&mut pst, &start, &p0, &pm.straight(0.56), 60);
    let mut plant = PccPlant::with_model(pm, &pp, near.q.clone(), near.pressures_pa.as_slice());
    let p = near.pressures_pa.as_slice().to_vec();
    let mut failed = false;
    let step = measure("plant", samples, 20, || {
        if plant.step(black_box(&p), pp.plant.dt_s).is_err() {
            failed = true;
        }
    });
    if failed {
        eprintln!(
            "softarm bench: the {n}-segment plant diverged at dt = {} s",
            pp.plant.dt_s
        );
    }
    Ok(Scaling {
        segments: n,
        smc_tick_us: smc.median_us,
        ff_warm_us: ff.median_us,
        plant_step_us: (!failed).then_some(step.median_us),
    })
}

/// Percentiles of a latency, us.
#[derive(Debug, Clone, Copy, Serialize)]
struct Pct {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
}

impl From<Percentiles> for Pct {
    fn from(p: Percentiles) -> Self {
        let us = |ns: u64| ns as f64 * 1e-3;
        Self {
            p50: us(p.p50_ns),
            p99: us(p.p99_ns),
            p999: us(p.p999_ns),
            max: us(p.max_ns),
        }
    }
}

/// Medians of the per-stage compute, us.
#[derive(Debug, Serialize)]
struct Compute {
    estimator_tick: f64,
    smc_tick: f64,
    ff_warm: f64,
    ff_contact: f64,
    plant_step: f64,
}

/// Per hop and stage of the real pipeline, from pressure-io's summary, us.
#[derive(Debug, Clone, Serialize)]
struct Hops {
    camera_to_estimator: Pct,
    estimator_compute: Pct,
    estimator_to_smc: Pct,
    smc_compute: Pct,
    smc_to_pressure_io: Pct,
    end_to_end_from_capture: Pct,
    period_jitter: Pct,
    commands: u64,
    missed_deadlines: u64,
    lost_frames: u64,
}

impl From<&LatencySummary> for Hops {
    fn from(s: &LatencySummary) -> Self {
        Self {
            camera_to_estimator: s.stage(LatencyStage::CameraToEstimator).into(),
            estimator_compute: s.stage(LatencyStage::EstimatorCompute).into(),
            estimator_to_smc: s.stage(LatencyStage::EstimatorToSmc).into(),
            smc_compute: s.stage(LatencyStage::SmcCompute).into(),
            smc_to_pressure_io: s.stage(LatencyStage::SmcToPressureIo).into(),
            end_to_end_from_capture: s.stage(LatencyStage::EndToEnd).into(),
            period_jitter: s.stage(LatencyStage::PeriodJitter).into(),
            commands: s.count,
            missed_deadlines: s.missed_deadlines,
            lost_frames: s.lost_frames,
        }
    }
}

/// The cost of the per-tick spans.
#[derive(Debug, Serialize)]
struct TracingCost {
    /// One span entered and closed with no span trace installed (the default), ns.
    span_off_ns: f64,
    /// The same with the span trace writing to a file, ns.
    span_on_ns: f64,
    /// The pipeline's critical path with every stage writing its span trace, us.
    critical_path_trace_on_us: Pct,
}

#[derive(Debug, Serialize)]
struct Report {
    machine: String,
    /// The placement of the processes (`--cpus`).
    cpus: String,
    critical_path_us: Pct,
    /// The critical path with every process left to the scheduler (`--cpus off`); absent when
    /// that is the placement measured above.
    critical_path_unplaced_us: Option<Pct>,
    bare_iceoryx2_us: Pct,
    /// The bare chain on semaphore events (`services::Sem`), blocking listener waits.
    bare_semaphore_us: Pct,
    /// The same chain with the wait window (`--wait window`).
    bare_semaphore_window_us: Pct,
    uds_us: Pct,
    /// The critical path with `--wait window` (default events), placed as `critical_path_us`.
    critical_path_window_us: Pct,
    /// The same left to the scheduler; absent as `critical_path_unplaced_us`.
    critical_path_window_unplaced_us: Option<Pct>,
    /// The wait window of the window rows, us (`BEFORE:AFTER`).
    wait_window_us: String,
    /// The four bare chains with their processes' CPU time.
    chains: Vec<ChainRow>,
    /// The pipeline's critical path per event mechanism, wait and placement, with its CPU
    /// time (the first row is `critical_path_us`).
    pipeline_by_events: Vec<PipelineRow>,
    ratio_p50_vs_bare: f64,
    ratio_p50_uds_vs_bare: f64,
    hops_us: Hops,
    samples: Samples,
    compute_us: Compute,
    lockstep_realtime_factor: f64,
    lockstep_ticks_per_s: f64,
    tracing: TracingCost,
    figures: Vec<Figure>,
    scaling: Vec<Scaling>,
    plant_realtime_factor: f64,
    plant_step_s: f64,
    /// Simulated s per wall s of the Cosserat plant (`[plant.cosserat]`, 40 elements by
    /// default) stepped in 1 ms chunks through the actuator, as rig-sim steps it; one core.
    cosserat_realtime_factor: f64,
    /// The Cosserat plant's integration step, s.
    cosserat_step_s: f64,
    /// Simulated s per CPU s of one thread of the closed-loop camera run of `track` with the
    /// default preset (the whole controller), per plant model; median of three runs.
    closed_loop_realtime_factor: closed_loop::ClosedLoopFactor,
}

/// The report of `softarm bench --only lockstep`.
#[derive(Debug, Serialize)]
struct LockstepReport {
    machine: String,
    /// Simulated s after the pre-roll.
    lockstep_s: f64,
    /// Simulated s (pre-roll included) per wall s.
    lockstep_realtime_factor: f64,
}

/// The report of `softarm bench --only closed-loop`.
#[derive(Debug, Serialize)]
struct ClosedLoopReport {
    machine: String,
    closed_loop_realtime_factor: closed_loop::ClosedLoopFactor,
}

/// The Cosserat plant at the start pose stepped in 1 ms chunks under a bending command (as
/// rig-sim steps it): its figure, and (real-time factor, integration step).
fn cosserat_figure(
    params: &Params,
    figures: &mut Vec<Figure>,
    samples: usize,
) -> anyhow::Result<(f64, f64)> {
    let mut rod_params = params.plant_params().clone();
    rod_params.plant.model = softarm::config::PlantModel::Cosserat;
    let mut rod = softarm::plant::start(&rod_params, &[1.5e5; 6])
        .context("starting the Cosserat plant for the benchmark")?;
    let cmd = [1.5e5, 2.5e5, 1.5e5, 1.5e5, 2.5e5, 1.5e5];
    let mut failed = false;
    let c = &rod_params.plant.cosserat;
    let name = format!(
        "Cosserat plant, 1 ms chunk (N = {}, dt = {} s, through the actuator)",
        c.elements, c.dt_s
    );
    let fig = measure(&name, samples.min(200), 10, || {
        if rod.step(black_box(&cmd), 1e-3).is_err() {
            failed = true;
        }
    });
    if failed {
        anyhow::bail!("the Cosserat plant diverged during the benchmark");
    }
    let rtf = 1e3 / fig.median_us;
    figures.push(fig);
    Ok((rtf, c.dt_s))
}

/// How many latency samples each figure is over.
#[derive(Debug, Serialize)]
struct Samples {
    bare_iceoryx2: u64,
    bare_semaphore: u64,
    bare_semaphore_window: u64,
    uds: u64,
}

/// One bare chain run (`crate::bench_chain`).
#[derive(Debug, Clone, Serialize)]
struct ChainRow {
    /// `iceoryx2` (WaitSets, socket events), `semaphore` (semaphore events, blocking waits),
    /// `semaphore-window` (the same with the wait window) or `uds`.
    transport: &'static str,
    /// The placement (`--cpus`).
    cpus: String,
    /// "source publish -> received by the sink", us.
    latency_us: Pct,
    samples: u64,
    /// CPU time of the four processes, ms per s of the run (1000: one core kept busy).
    cpu_ms_per_s: f64,
    /// Involuntary context switches of the four processes per s.
    involuntary_per_s: f64,
}

/// The real-time pipeline with one event mechanism, one wait and one placement.
#[derive(Debug, Clone, Serialize)]
struct PipelineRow {
    /// `--events`: `semaphore` or `socket`.
    events: &'static str,
    /// `--wait`: `block` or `window`.
    wait: &'static str,
    /// The placement (`--cpus`).
    cpus: String,
    /// Camera publish -> pressures written, us.
    critical_path_us: Pct,
    /// CPU time of the critical path's four processes (camera-sim, estimator, smc,
    /// pressure-io; all threads), ms per s of the run (1000: one core kept busy).
    cpu_ms_per_s: f64,
    /// Their involuntary context switches per s.
    involuntary_per_s: f64,
    /// CPU time of all seven processes, ms per s.
    cpu_all_ms_per_s: f64,
    /// The hops and stages of that run.
    hops_us: Hops,
}

/// The report of `softarm bench --only pipeline`.
#[derive(Debug, Serialize)]
struct PipelineReport {
    machine: String,
    load_before: String,
    load_after: String,
    /// The wait window of the window rows, us (`BEFORE:AFTER`).
    wait_window_us: String,
    pipeline_by_events: Vec<PipelineRow>,
    chains: Vec<ChainRow>,
}

/// The event mechanisms and waits of the pipeline's critical path, the default first.
const RUNS: [(Events, bool); 4] = [
    (Events::Semaphore, false),
    (Events::Socket, false),
    (Events::Semaphore, true),
    (Events::Socket, true),
];

fn pipeline_row(
    run_s: f64,
    plan: &CpuPlan,
    events: Events,
    wait: WaitPolicy,
) -> anyhow::Result<(PipelineRow, LatencySummary)> {
    let wait_name = match wait {
        WaitPolicy::Block => "block",
        WaitPolicy::Window(_) => "window",
    };
    eprintln!(
        "softarm bench: the pipeline in real time, --events {} --wait {wait_name} --cpus {plan} \
         ({run_s} s after the 3 s pre-roll)",
        events.name()
    );
    let r = crate::bench_pipeline::realtime(run_s, false, plan, events, wait)?;
    let s = r.summary;
    Ok((
        PipelineRow {
            events: events.name(),
            wait: wait_name,
            cpus: plan.to_string(),
            critical_path_us: s.stage(LatencyStage::CriticalPath).into(),
            cpu_ms_per_s: r.cpu_ms_per_s,
            involuntary_per_s: r.involuntary_per_s,
            cpu_all_ms_per_s: r.cpu_all_ms_per_s,
            hops_us: Hops::from(&s),
        },
        s,
    ))
}

/// The pipeline with each event mechanism and wait (`window` with `window`), placed by `plan`
/// and (if that is a placement) left to the scheduler: rows in [`RUNS`] order per placement,
/// and the first run's summary.
fn pipeline_rows(
    run_s: f64,
    plan: &CpuPlan,
    window: SpinWindow,
) -> anyhow::Result<(Vec<PipelineRow>, LatencySummary)> {
    let mut plans = vec![plan.clone()];
    if *plan != CpuPlan::Off {
        plans.push(CpuPlan::Off);
    }
    let mut rows = Vec::new();
    let mut first = None;
    for p in &plans {
        for (e, windowed) in RUNS {
            let wait = if windowed {
                WaitPolicy::Window(window)
            } else {
                WaitPolicy::Block
            };
            let (row, s) = pipeline_row(run_s, p, e, wait)?;
            rows.push(row);
            first.get_or_insert(s);
        }
    }
    let first = first.context("no pipeline run")?;
    Ok((rows, first))
}

fn pipeline_table(rows: &[PipelineRow]) -> String {
    let mut t = String::from(
        "| pipeline --events | --wait | --cpus | p50 (us) | p99 (us) | p99.9 (us) | max (us) | commands | missed deadlines | CPU (ms/s) | involuntary switches/s | CPU, all 7 (ms/s) |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let p = &r.critical_path_us;
        t.push_str(&format!(
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {:.1} | {:.1} | {:.1} |\n",
            r.events,
            r.wait,
            r.cpus,
            p.p50,
            p.p99,
            p.p999,
            p.max,
            r.hops_us.commands,
            r.hops_us.missed_deadlines,
            r.cpu_ms_per_s,
            r.involuntary_per_s,
            r.cpu_all_ms_per_s
        ));
    }
    t
}

/// The row of `rows` with `events`, `wait` and a placement (`placed`: not `off`), if any.
fn find_row<'a>(
    rows: &'a [PipelineRow],
    events: Events,
    wait: &str,
    placed: bool,
) -> Option<&'a PipelineRow> {
    rows.iter().find(|r| {
        r.events == events.name()
            && r.wait == wait
            && (r.cpus != CpuPlan::Off.to_string()) == placed
    })
}

/// The report of `softarm bench --only chains`.
#[derive(Debug, Serialize)]
struct ChainsReport {
    machine: String,
    /// `/proc/loadavg` before and after the runs (others on the machine show here).
    load_before: String,
    load_after: String,
    chains: Vec<ChainRow>,
}

const TRANSPORTS: [crate::bench_chain::Transport; 4] = [
    crate::bench_chain::Transport::Iceoryx2,
    crate::bench_chain::Transport::Semaphore,
    crate::bench_chain::Transport::SemaphoreWindow,
    crate::bench_chain::Transport::Uds,
];

fn chain_row(
    transport: crate::bench_chain::Transport,
    count: u64,
    rate_hz: f64,
    plan: &CpuPlan,
    window: SpinWindow,
) -> anyhow::Result<ChainRow> {
    eprintln!(
        "softarm bench: the bare {} chain ({count} samples at {rate_hz} Hz, --cpus {plan})",
        transport.name()
    );
    let r = crate::bench_chain::run_chain(transport, count, rate_hz, plan, window)?;
    Ok(ChainRow {
        transport: transport.name(),
        cpus: plan.to_string(),
        latency_us: r.latency.into(),
        samples: r.samples,
        cpu_ms_per_s: r.cpu_ms_per_s,
        involuntary_per_s: r.involuntary_per_s,
    })
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

fn chains_table(rows: &[ChainRow]) -> String {
    let mut t = String::from(
        "| chain | --cpus | p50 (us) | p99 (us) | p99.9 (us) | max (us) | samples | CPU (ms/s) | involuntary switches/s |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        t.push_str(&format!(
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {:.1} | {:.1} |\n",
            r.transport,
            r.cpus,
            r.latency_us.p50,
            r.latency_us.p99,
            r.latency_us.p999,
            r.latency_us.max,
            r.samples,
            r.cpu_ms_per_s,
            r.involuntary_per_s
        ));
    }
    t
}

/// Cost of one span, ns: entered and closed `batch` times per sample.
fn span_cost(samples: usize) -> anyhow::Result<(f64, f64)> {
    use tracing_subscriber::layer::SubscriberExt as _;
    let mut k = 0u64;
    let mut one = || {
        k += 1;
        let _s = softarm::tick_span!("bench", frame_seq = k).entered();
        black_box(k);
    };
    // Off: the processes' default subscriber (log at info), no span trace.
    let off_sub = tracing_subscriber::registry().with(
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::sink)
            .with_filter(tracing_subscriber::EnvFilter::new("info")),
    );
    let off =
        tracing::subscriber::with_default(off_sub, || measure("span off", samples, 1000, &mut one));
    let dir = std::env::temp_dir().join(format!("softarm-bench-spans-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let (on_sub, handle) = softarm::telemetry::spans::span_trace_only(&dir.join("bench.jsonl"))?;
    let on =
        tracing::subscriber::with_default(on_sub, || measure("span on", samples, 100, &mut one));
    handle.flush();
    let _ = std::fs::remove_dir_all(&dir);
    Ok((off.median_us * 1e3, on.median_us * 1e3))
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown cpu".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    format!("{cpu}, {cores} cores")
}

/// Runs `softarm bench`.
pub fn run(params: &Params, args: &BenchArgs) -> anyhow::Result<()> {
    if args.only == Some(BenchPart::Load) {
        let report = load::measure(machine(), args.seconds)?;
        let json = serde_json::to_string_pretty(&report)?;
        match &args.json {
            Some(path) if softarm::record::is_stdout(path) => println!("{json}"),
            other => {
                println!("machine: {}\n\n{}", report.machine, load::table(&report));
                if let Some(path) = other {
                    std::fs::write(path, json)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
        }
        return Ok(());
    }
    if args.only == Some(BenchPart::Lockstep) {
        let lockstep_s = if args.quick { 1.0 } else { 10.0 };
        eprintln!("softarm bench: the pipeline in lockstep ({lockstep_s} s after the pre-roll)");
        let (simulated_s, wall_s) =
            crate::bench_pipeline::lockstep(lockstep_s, &args.cpus.resolve(false))?;
        let report = LockstepReport {
            machine: machine(),
            lockstep_s,
            lockstep_realtime_factor: simulated_s / wall_s.max(1e-9),
        };
        let text = format!(
            "machine: {}

lockstep pipeline: {:.1} simulated s per wall s ({simulated_s:.1} s \
             in {wall_s:.1} s)",
            report.machine, report.lockstep_realtime_factor
        );
        match &args.json {
            Some(path) if softarm::record::is_stdout(path) => {
                println!("{}", serde_json::to_string_pretty(&report)?);
            }
            other => {
                println!("{text}");
                if let Some(path) = other {
                    std::fs::write(path, serde_json::to_string_pretty(&report)?)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
        }
        return Ok(());
    }
    if args.only == Some(BenchPart::Chains) {
        let chain_s = if args.quick { 2.0 } else { 20.0 };
        let rate = params.camera.rate_hz;
        let count = (chain_s * rate).round().max(10.0) as u64;
        let plan = args.cpus.resolve(true);
        let mut plans = vec![plan.clone()];
        if plan != CpuPlan::Off {
            plans.push(CpuPlan::Off);
        }
        let load_before = loadavg();
        let mut chains = Vec::new();
        for p in &plans {
            for t in TRANSPORTS {
                chains.push(chain_row(t, count, rate, p, args.wait_window_us)?);
            }
        }
        let report = ChainsReport {
            machine: machine(),
            load_before,
            load_after: loadavg(),
            chains,
        };
        let json = serde_json::to_string_pretty(&report)?;
        match &args.json {
            Some(path) if softarm::record::is_stdout(path) => println!("{json}"),
            other => {
                println!(
                    "machine: {}; load average before {}, after {}\n\n{}",
                    report.machine,
                    report.load_before,
                    report.load_after,
                    chains_table(&report.chains)
                );
                if let Some(path) = other {
                    std::fs::write(path, json)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
        }
        return Ok(());
    }
    if args.only == Some(BenchPart::Pipeline) {
        let run_s = if args.quick { 2.0 } else { 20.0 };
        let rate = params.camera.rate_hz;
        let count = (run_s * rate).round().max(10.0) as u64;
        let plan = args.cpus.resolve(true);
        let load_before = loadavg();
        let (pipeline_by_events, _) = pipeline_rows(run_s, &plan, args.wait_window_us)?;
        let mut chains = Vec::new();
        let mut plans = vec![plan.clone()];
        if plan != CpuPlan::Off {
            plans.push(CpuPlan::Off);
        }
        for p in &plans {
            for t in TRANSPORTS {
                chains.push(chain_row(t, count, rate, p, args.wait_window_us)?);
            }
        }
        let report = PipelineReport {
            machine: machine(),
            load_before,
            load_after: loadavg(),
            wait_window_us: args.wait_window_us.to_string(),
            pipeline_by_events,
            chains,
        };
        let json = serde_json::to_string_pretty(&report)?;
        match &args.json {
            Some(path) if softarm::record::is_stdout(path) => println!("{json}"),
            other => {
                println!(
                    "machine: {}; load average before {}, after {}; wait window {} us\n\n{}\n{}",
                    report.machine,
                    report.load_before,
                    report.load_after,
                    report.wait_window_us,
                    pipeline_table(&report.pipeline_by_events),
                    chains_table(&report.chains)
                );
                if let Some(path) = other {
                    std::fs::write(path, json)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
            }
        }
        return Ok(());
    }
    if args.only == Some(BenchPart::ClosedLoop) {
        let report = ClosedLoopReport {
            machine: machine(),
            closed_loop_realtime_factor: closed_loop::measure(params),
        };
        let json = serde_json::to_string_pretty(&report)?;
        match &args.json {
            Some(path) if softarm::record::is_stdout(path) => println!("{json}"),
            Some(path) => {
                println!("machine: {}\n", report.machine);
                println!("{}", closed_loop::row(&report.closed_loop_realtime_factor));
                std::fs::write(path, json)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            None => {
                println!("machine: {}\n", report.machine);
                println!("{}", closed_loop::row(&report.closed_loop_realtime_factor));
            }
        }
        return Ok(());
    }
    let samples = if args.quick { 30 } else { 300 };
    // Latency first, on a quiet machine: the real pipeline in real time, then the bare chains
    // of the same shape at the camera's rate, then the pipeline again with the span trace on.
    let (run_s, chain_s, trace_s, lockstep_s) = if args.quick {
        (2.0, 2.0, 2.0, 1.0)
    } else {
        (20.0, 20.0, 10.0, 10.0)
    };
    let camera_hz = params.camera.rate_hz;
    let plan = &args.cpus.resolve(true);
    eprintln!("softarm bench: placement of the processes in real time: --cpus {plan}");
    // The pipeline with each event mechanism, placed and left to the scheduler; the first
    // (the default mechanism, placed) is the critical path of the report.
    let window = args.wait_window_us;
    let (pipeline_by_events, pipeline_summary) = pipeline_rows(run_s, plan, window)?;
    let chain_count = (chain_s * camera_hz).round().max(10.0) as u64;
    let mut chains = Vec::new();
    for t in TRANSPORTS {
        chains.push(chain_row(t, chain_count, camera_hz, plan, window)?);
    }
    let (bare, sem, sem_window, uds) = (&chains[0], &chains[1], &chains[2], &chains[3]);
    eprintln!("softarm bench: the pipeline with the span trace on ({trace_s} s)");
    let traced_summary =
        crate::bench_pipeline::realtime(trace_s, true, plan, Events::default(), WaitPolicy::Block)?
            .summary;
    // The default mechanism left to the scheduler, and with the window (rows of
    // `pipeline_by_events`).
    let placed = *plan != CpuPlan::Off;
    let default_events = Events::default();
    let unplaced = placed
        .then(|| find_row(&pipeline_by_events, default_events, "block", false))
        .flatten()
        .map(|r| r.critical_path_us);
    let window_placed = find_row(&pipeline_by_events, default_events, "window", placed)
        .map(|r| r.critical_path_us)
        .context("no window row")?;
    let window_unplaced = placed
        .then(|| find_row(&pipeline_by_events, default_events, "window", false))
        .flatten()
        .map(|r| r.critical_path_us);
    eprintln!("softarm bench: the pipeline in lockstep ({lockstep_s} s after the pre-roll)");
    let (simulated_s, lockstep_wall_s) =
        crate::bench_pipeline::lockstep(lockstep_s, &args.cpus.resolve(false))?;
    let (span_off_ns, span_on_ns) = span_cost(samples)?;
    let mut figures = Vec::new();
    let ctrl = ArmModel::controller(&params.arm);

    // Jacobian of the tip, n = 2.
    let q2 = DVector::from_vec(vec![0.29, 0.35, 0.0, 0.28, -0.05, 0.0]);
    let mut kin = Kinematics::new(2, vec![BackbonePoint::segment_tip(1)]);
    figures.push(measure("tip Jacobian (n = 2)", samples, 200, || {
        kin.update(black_box(&q2), None);
        black_box(&kin.jacobians);
    }));

    // f_gp: statics update and holding pressures, n = 2.
    let mut st = Statics::new(ctrl.clone());
    figures.push(measure("f_gp (n = 2)", samples, 200, || {
        st.update(black_box(&q2));
        black_box(st.model.holding_pressures(st.static_load()));
    }));

    // f_xg warm solve: the feedforward stage along the reach move, 1 ms apart.
    let (start, goal) = REACH;
    figures.push(ff_warm_along_reach(
        params,
        "f_xg warm solve (n = 2, feedforward stage, 1 ms apart along reach)",
        samples,
    ));

    // Estimator tick: one camera frame through the tip filter (120 Hz track).
    let mut est = softarm::estimate::Estimator::new(
        softarm::control::ControlConfig::default_control().tip_filter,
    );
    let mut kf = 0u64;
    figures.push(measure(
        "estimator tick (one frame through the tip filter)",
        samples,
        200,
        || {
            kf += 1;
            let t = kf as f64 / 120.0;
            let x = Vector3::new(0.1 * (t * 0.5).sin(), 0.0, 0.55 + 0.01 * (t * 0.3).cos());
            black_box(est.on_frame(t + 0.008, t, black_box(x), None));
        },
    ));

    // Control tick: latency compensation, q^ projection, q'^, sliding mode law (n = 2).
    let mut ctrl = default_controller(params)?;
    let mut ff = softarm::control::feedforward::Feedforward::new(
        params,
        Vec::new(),
        softarm::control::feedforward::FeedforwardModel::Static,
    );
    let traj_sample = softarm::trajectory::TrajectorySample {
        position: goal,
        velocity: Vector3::new(0.01, 0.0, -0.002),
        acceleration: Vector3::zeros(),
    };
    let sp = ff.setpoint(0.0, &traj_sample);
    let tip_est = softarm::control::controller::TipState {
        t_s: 0.0,
        position_m: goal + Vector3::new(0.002, 0.0005, -0.001),
        velocity_m_s: Vector3::new(0.012, 0.0, -0.001),
    };
    let mut tk = 0u64;
    figures.push(measure(
        "SMC tick (projection + sliding mode law, n = 2)",
        samples,
        200,
        || {
            tk += 1;
            black_box(ctrl.tick(0.008 + tk as f64 * 1e-9, 1e-3, black_box(&tip_est), &sp));
        },
    ));

    // Contact-aware solve at the collision target (cold: from the non-contact solution).
    let capsule = softarm::model::obstacle::Obstacle::Capsule {
        a: Vector3::new(-0.16, -0.3, 0.40),
        b: Vector3::new(-0.16, 0.3, 0.40),
        radius: 0.02,
    };
    let mut ffc = softarm::control::feedforward::Feedforward::new(
        params,
        vec![capsule],
        softarm::control::feedforward::FeedforwardModel::ContactAware,
    );
    let collide = softarm::trajectory::TrajectorySample::at_rest(Vector3::new(-0.2, 0.0, 0.53));
    let _ = ffc.setpoint(0.0, &collide);
    figures.push(measure(
        "contact-aware feedforward (detection + solve, collide target)",
        samples.min(100),
        1,
        || {
            black_box(ffc.setpoint(0.0, black_box(&collide)));
        },
    ));

    // Plant step, n = 4 with 16 mass points, at its default step.
    let plant_model = ArmModel::plant(&params.arm, &params.plant);
    let mut pst = Statics::new(plant_model.clone());
    let near = nearest_equilibrium(
        &mut pst,
        &start,
        &[1.5e5; 6],
        &plant_model.straight(0.56),
        60,
    );
    let mut p = near.pressures_pa.as_slice().to_vec();
    p[1] += 1e5;
    let mut plant = PccPlant::new(params, near.q.clone(), near.pressures_pa.as_slice());
    let dt = params.plant.dt_s;
    let mut failed = false;
    let step = measure("plant step (n = 4, 16 mass points)", samples, 50, || {
        if plant.step_with_pressures(black_box(&p), dt).is_err() {
            failed = true;
        }
    });
    if failed {
        anyhow::bail!("the plant diverged during the benchmark");
    }
    let rtf = dt * 1e6 / step.median_us;
    figures.push(step);
    let (cosserat_rtf, cosserat_step) = cosserat_figure(params, &mut figures, samples)?;
    let closed_loop_factor = closed_loop::measure(params);

    let mut scale = Vec::new();
    for n in [2, 4, 8, 16] {
        scale.push(scaling(params, n, samples.min(60))?);
    }
    let median_of = |prefix: &str| {
        figures
            .iter()
            .find(|f: &&Figure| f.name.starts_with(prefix))
            .map_or(f64::NAN, |f| f.median_us)
    };
    let compute = Compute {
        estimator_tick: median_of("estimator tick"),
        smc_tick: median_of("SMC tick"),
        ff_warm: median_of("f_xg warm solve"),
        ff_contact: median_of("contact-aware feedforward"),
        plant_step: median_of("plant step"),
    };
    let path = pipeline_summary.stage(LatencyStage::CriticalPath);
    let plan = softarm::pipeline::TickPlan::new(
        softarm::control::ControlConfig::default_control().rate_hz,
        lockstep_s,
    );
    let report = Report {
        machine: machine(),
        cpus: format!(
            "{} (real time {}, lockstep {})",
            args.cpus,
            args.cpus.resolve(true),
            args.cpus.resolve(false)
        ),
        critical_path_us: path.into(),
        critical_path_unplaced_us: unplaced,
        bare_iceoryx2_us: bare.latency_us,
        bare_semaphore_us: sem.latency_us,
        bare_semaphore_window_us: sem_window.latency_us,
        uds_us: uds.latency_us,
        critical_path_window_us: window_placed,
        critical_path_window_unplaced_us: window_unplaced,
        wait_window_us: window.to_string(),
        ratio_p50_vs_bare: path.p50_ns as f64 * 1e-3 / bare.latency_us.p50.max(1e-9),
        ratio_p50_uds_vs_bare: uds.latency_us.p50 / bare.latency_us.p50.max(1e-9),
        chains: chains.clone(),
        pipeline_by_events,
        hops_us: Hops::from(&pipeline_summary),
        samples: Samples {
            bare_iceoryx2: bare.samples,
            bare_semaphore: sem.samples,
            bare_semaphore_window: sem_window.samples,
            uds: uds.samples,
        },
        compute_us: compute,
        lockstep_realtime_factor: simulated_s / lockstep_wall_s.max(1e-9),
        lockstep_ticks_per_s: (plan.last_tick + 1) as f64 / lockstep_wall_s.max(1e-9),
        tracing: TracingCost {
            span_off_ns,
            span_on_ns,
            critical_path_trace_on_us: traced_summary.stage(LatencyStage::CriticalPath).into(),
        },
        figures,
        scaling: scale,
        plant_realtime_factor: rtf,
        plant_step_s: dt,
        cosserat_realtime_factor: cosserat_rtf,
        cosserat_step_s: cosserat_step,
        closed_loop_realtime_factor: closed_loop_factor,
    };
    match &args.json {
        Some(path) if softarm::record::is_stdout(path) => {
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        Some(path) => {
            print_report(&report, dt, rtf);
            std::fs::write(path, serde_json::to_string_pretty(&report)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        None => print_report(&report, dt, rtf),
    }
    Ok(())
}

fn pct_row(what: &str, p: &Pct) -> String {
    format!(
        "| {what} | {:.1} | {:.1} | {:.1} | {:.1} |",
        p.p50, p.p99, p.p999, p.max
    )
}

fn print_report(report: &Report, dt: f64, rtf: f64) {
    println!(
        "machine: {}; processes placed: --cpus {}\n",
        report.machine, report.cpus
    );
    println!("latency, us (camera publish -> pressures written; chains: the same 3 hops):\n");
    println!("| path | p50 | p99 | p99.9 | max |");
    println!("|---|---:|---:|---:|---:|");
    let h = &report.hops_us;
    for (what, p) in [
        (
            "pipeline critical path (real time, sim backends, default events)",
            &report.critical_path_us,
        ),
        (
            "bare iceoryx2 chain (WaitSet, same payloads)",
            &report.bare_iceoryx2_us,
        ),
        (
            "bare iceoryx2 chain (semaphore events, blocking waits)",
            &report.bare_semaphore_us,
        ),
        (
            "bare iceoryx2 chain (semaphore events, wait window)",
            &report.bare_semaphore_window_us,
        ),
        ("Unix domain socket chain (blocking reads)", &report.uds_us),
        (
            "pipeline critical path, --wait window",
            &report.critical_path_window_us,
        ),
        (
            "pipeline with the span trace on",
            &report.tracing.critical_path_trace_on_us,
        ),
    ] {
        println!("{}", pct_row(what, p));
    }
    if let Some(p) = &report.critical_path_unplaced_us {
        println!(
            "{}",
            pct_row("pipeline left to the scheduler (--cpus off)", p)
        );
    }
    if let Some(p) = &report.critical_path_window_unplaced_us {
        println!(
            "{}",
            pct_row("pipeline, --wait window, left to the scheduler", p)
        );
    }
    for (what, p) in [
        ("- hop camera -> estimator", &h.camera_to_estimator),
        ("- estimator compute", &h.estimator_compute),
        ("- hop estimator -> smc", &h.estimator_to_smc),
        ("- smc compute", &h.smc_compute),
        ("- hop smc -> pressure-io", &h.smc_to_pressure_io),
        (
            "frame capture -> written (with the camera's delay)",
            &h.end_to_end_from_capture,
        ),
        ("control period jitter", &h.period_jitter),
    ] {
        println!("{}", pct_row(what, p));
    }
    println!(
        "\nratio p50 pipeline / bare iceoryx2: {:.2}; UDS / bare iceoryx2: {:.2}; {} commands, \
         {} missed deadlines, {} frames without a command; samples: bare {}, semaphore {}, \
         semaphore with the window {}, UDS {}; wait window {} us",
        report.ratio_p50_vs_bare,
        report.ratio_p50_uds_vs_bare,
        h.commands,
        h.missed_deadlines,
        h.lost_frames,
        report.samples.bare_iceoryx2,
        report.samples.bare_semaphore,
        report.samples.bare_semaphore_window,
        report.samples.uds,
        report.wait_window_us
    );
    println!(
        "\nthe pipeline per event mechanism and wait:\n\n{}",
        pipeline_table(&report.pipeline_by_events)
    );
    println!(
        "the bare chains' CPU time:\n\n{}",
        chains_table(&report.chains)
    );
    println!(
        "span cost: {:.1} ns off, {:.1} ns with the span trace on",
        report.tracing.span_off_ns, report.tracing.span_on_ns
    );
    println!(
        "lockstep pipeline: {:.1} simulated s per wall s, {:.0} ticks/s\n",
        report.lockstep_realtime_factor, report.lockstep_ticks_per_s
    );
    println!("| operation | median (us) | p99 (us) | batches |");
    println!("|---|---:|---:|---:|");
    for f in &report.figures {
        println!(
            "| {} | {:.2} | {:.2} | {} |",
            f.name, f.median_us, f.p99_us, f.samples
        );
    }
    println!(
        "\nplant real-time factor at dt = {} s: {:.1}x (one core)",
        dt, rtf
    );
    println!(
        "Cosserat plant real-time factor (1 ms chunks, dt = {} s): {:.1}x (one core)",
        report.cosserat_step_s, report.cosserat_realtime_factor
    );
    println!("{}", closed_loop::row(&report.closed_loop_realtime_factor));
    println!("\n| segments n | SMC tick (us) | warm f_xg (us) | plant step (us) |");
    println!("|---:|---:|---:|---:|");
    for s in &report.scaling {
        let plant = s
            .plant_step_us
            .map_or("diverged".to_string(), |v| format!("{v:.1}"));
        println!(
            "| {} | {:.2} | {:.1} | {} |",
            s.segments, s.smc_tick_us, s.ff_warm_us, plant
        );
    }
}
