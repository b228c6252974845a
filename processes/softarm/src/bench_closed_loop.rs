//! The closed-loop simulation's speed (`softarm bench`, key `closed_loop_realtime_factor`): a
//! camera run of the `track` scenario with the `default` preset, in process, through the
//! pipeline's nodes (plant, actuator, camera, estimator, feedforward, controller) as
//! `softarm simulate --scenario track --sensing camera` runs it, once per plant model.
//!
//! The factor is the simulated time (the pre-roll included: it is simulated like the rest) over
//! the CPU time of the thread that ran it (`CLOCK_THREAD_CPUTIME_ID`), so a loaded machine
//! shows less than it would in wall time; the median of [`RUNS`] runs.

use anyhow::Context;
use nix::time::{ClockId, clock_gettime};
use serde::Serialize;
use softarm::config::{Params, PlantModel};
use softarm::scenario::Scenario;
use softarm::sim::{self, Sensing};

/// Runs per plant model; the figure is their median.
pub const RUNS: usize = 3;

/// The scenario timed.
pub const SCENARIO: &str = "track";

/// Simulated seconds per CPU second of one thread, per plant model (`null`: the run failed,
/// reported as such and not hidden).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ClosedLoopFactor {
    /// The PCC plant (the controller's model family).
    pub pcc: Option<f64>,
    /// The Cosserat rod.
    pub cosserat: Option<f64>,
}

/// CPU time consumed by the calling thread, s.
fn thread_cpu_s() -> anyhow::Result<f64> {
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID)
        .context("reading the thread's CPU-time clock")?;
    Ok(t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9)
}

/// The median of `values` (not empty).
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// The real-time factor of the closed-loop camera run of [`SCENARIO`] on the plant `model`
/// (the controller on `params`, the plant on `params`' plant parameters with `model`): the
/// median over [`RUNS`] runs. Errors if a run fails (the plant diverges or the chain stalls).
pub fn realtime_factor(params: &Params, model: PlantModel) -> anyhow::Result<f64> {
    let scenario = Scenario::load_named(SCENARIO).context("loading the timed scenario")?;
    let mut spec = sim::default_spec(scenario, Sensing::Camera, "default");
    spec.params = params.clone().with_plant(None, Some(model));
    let simulated_s = sim::PREROLL_S + spec.scenario.duration_s;
    let mut factors = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        let t0 = thread_cpu_s()?;
        let result = sim::run(&spec).with_context(|| {
            format!(
                "the closed-loop {SCENARIO} run on the {} plant",
                model.name()
            )
        })?;
        let cpu_s = (thread_cpu_s()? - t0).max(1e-9);
        std::hint::black_box(&result);
        factors.push(simulated_s / cpu_s);
    }
    Ok(median(factors))
}

/// Both plants' factors; a plant whose run fails is reported as `None` with a warning.
pub fn measure(params: &Params) -> ClosedLoopFactor {
    let one = |model: PlantModel| {
        eprintln!(
            "softarm bench: the closed loop ({SCENARIO}, camera, default preset) on the {} plant, \
             {RUNS} runs",
            model.name()
        );
        match realtime_factor(params, model) {
            Ok(f) => Some(f),
            Err(e) => {
                eprintln!("softarm bench: {e:#}");
                None
            }
        }
    };
    ClosedLoopFactor {
        pcc: one(PlantModel::Pcc),
        cosserat: one(PlantModel::Cosserat),
    }
}

/// The table row of the factors.
pub fn row(f: &ClosedLoopFactor) -> String {
    let show = |v: Option<f64>| v.map_or("failed".to_string(), |v| format!("{v:.1}x"));
    format!(
        "closed-loop simulation real-time factor ({SCENARIO}, camera, default preset; simulated s \
         per thread CPU s, median of {RUNS}): PCC plant {}, Cosserat plant {}",
        show(f.pcc),
        show(f.cosserat)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    /// The thread's CPU clock advances with work done on the thread.
    #[test]
    fn thread_cpu_clock_advances_with_work() {
        let t0 = thread_cpu_s().expect("clock");
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
        }
        std::hint::black_box(x);
        let t1 = thread_cpu_s().expect("clock");
        assert!(t1 > t0, "{t0} -> {t1}");
    }
}
