//! `softarm robustness`: the mismatch sweep. Draws plant mismatches from a documented family
//! (shared/docs/robustness.md), runs the scenarios in the in-process simulation with the
//! controller's nominal settings and the plant on the perturbed parameters, and reports the
//! error percentiles and the failures; sharded for batch schedulers (`--shard I/N --out DIR`,
//! then `softarm robustness merge DIR`).

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use softarm::config::{Params, PlantModel};
use softarm::control::{ControlConfig, PresetName};
use softarm::msg::{AppliedPressure, PressureCommand};
use softarm::scenario::{SCENARIO_NAMES, Scenario};
use softarm::sim::{self, RunSpec, Sensing};

/// The default seed of the sweep.
pub const DEFAULT_SEED: u64 = 2024;

/// A run whose peak |error| on any axis exceeds this has diverged, m.
pub const DIVERGENCE_PEAK_M: f64 = 0.1;

/// A run whose command saturates for more than this fraction of its scored ticks fails.
pub const SATURATION_LIMIT: f64 = 0.1;

/// Probability that a frame is lost in transport, every draw.
pub const LOST_FRAME_PROBABILITY: f64 = 0.02;

/// The family's ranges: (low, high) of each drawn quantity (shared/docs/robustness.md).
pub mod family {
    /// Factor on E.
    pub const ELASTIC_MODULUS: (f64, f64) = (0.7, 1.3);
    /// Factor on the mass.
    pub const MASS: (f64, f64) = (0.8, 1.2);
    /// Factor on the chamber area A_d.
    pub const CHAMBER_AREA: (f64, f64) = (0.9, 1.1);
    /// Offset of each chamber's angle, deg.
    pub const CHAMBER_ANGLE_OFFSET_DEG: (f64, f64) = (-5.0, 5.0);
    /// Factor on every damping coefficient of the plant (drawn log-uniform).
    pub const DAMPING: (f64, f64) = (0.5, 2.0);
    /// Actuator lag, s.
    pub const LAG_S: (f64, f64) = (0.015, 0.060);
    /// Actuator rate limit, Pa/s.
    pub const RATE_LIMIT_PA_PER_S: (f64, f64) = (5.0e6, 20.0e6);
    /// Actuator hysteresis (full width), Pa.
    pub const HYSTERESIS_PA: (f64, f64) = (0.0, 15.0e3);
    /// Camera rate, Hz (the configured rate too).
    pub const CAMERA_RATE_HZ: (f64, f64) = (60.0, 240.0);
    /// Camera transport delay, s.
    pub const CAMERA_DELAY_S: (f64, f64) = (0.004, 0.020);
    /// Camera noise (sigma per axis), m.
    pub const CAMERA_NOISE_M: (f64, f64) = (0.2e-3, 1.0e-3);
}

/// The sweep's scenarios by default.
pub const DEFAULT_SCENARIOS: &str = "reach,track,swing";

/// Arguments of `softarm robustness`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RobustnessArgs {
    #[command(subcommand)]
    action: Option<Action>,
    /// Draws per scenario and plant, >= 1.
    #[arg(long, default_value_t = 200, value_parser = parse_draws)]
    draws: u64,
    /// Comma-separated scenario names (of: reach-ff, reach, reach-disturbed, circle, track,
    /// swing, collide, collide-aware).
    #[arg(long, default_value = DEFAULT_SCENARIOS, value_name = "A,B")]
    scenarios: String,
    /// Comma-separated plants: pcc, cosserat (the sweep draws the plant: the global --plant
    /// and --plant-config do not apply).
    #[arg(long, default_value = "pcc,cosserat", value_name = "A,B")]
    plants: String,
    /// Seed of the draws (the same seed gives the same JSON, byte for byte).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Threads (default: the number of CPUs); the results do not depend on it.
    #[arg(long, value_name = "J", value_parser = clap::value_parser!(u64).range(1..=1024))]
    jobs: Option<u64>,
    /// Controller settings file (default: launch/control.toml, compiled in; the `default`
    /// preset runs).
    #[arg(long, value_name = "FILE")]
    control: Option<PathBuf>,
    /// Write the results as JSON, `-` for standard output (the table then goes to standard
    /// error).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Run only the draws of shard I of N: draw indices k with k % N == I - 1 (every scenario
    /// and plant of a draw runs in the same shard); needs --out.
    #[arg(long, value_name = "I/N", value_parser = parse_shard, requires = "out")]
    shard: Option<Shard>,
    /// Directory the shard writes its part into (`part-I-of-N.json`; created if missing).
    #[arg(long, value_name = "DIR", requires = "shard")]
    out: Option<PathBuf>,
    /// Re-run only draw K (0-based index, < --draws): prints its parameters and each run's
    /// outcome.
    #[arg(long, value_name = "K", conflicts_with = "shard")]
    draw: Option<u64>,
    /// With --draw: record each of its runs to `DIR/<scenario>-<plant>.log` (the format of
    /// `softarm simulate --log`, for `softarm report` and `softarm export`; created if missing).
    #[arg(long, value_name = "DIR", requires = "draw")]
    log_dir: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum Action {
    /// Combine the parts that `--shard I/N --out DIR` wrote into the JSON and table of an
    /// unsharded run.
    Merge(MergeArgs),
}

#[derive(Debug, Args)]
struct MergeArgs {
    /// The directory holding the parts (`part-I-of-N.json`, every I of 1..=N once).
    dir: PathBuf,
    /// Write the merged results as JSON, `-` for standard output.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// I, 1..=count.
    pub index: u64,
    /// N, >= 1.
    pub count: u64,
}

impl Shard {
    /// Whether draw `k` belongs to this shard.
    pub fn holds(&self, k: u64) -> bool {
        k % self.count == self.index - 1
    }
}

fn parse_shard(v: &str) -> Result<Shard, String> {
    let bad = || format!("`{v}` is not I/N (e.g. 1/4: shard 1 of 4)");
    let (i, n) = v.split_once('/').ok_or_else(bad)?;
    let index: u64 = i.trim().parse().map_err(|_| bad())?;
    let count: u64 = n.trim().parse().map_err(|_| bad())?;
    if count == 0 || index == 0 || index > count {
        return Err(format!("shard I/N needs 1 <= I <= N, got {v}"));
    }
    Ok(Shard { index, count })
}

fn parse_draws(v: &str) -> Result<u64, String> {
    let n: u64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{v}` is not a number of draws"))?;
    if n == 0 {
        return Err("needs at least 1 draw".into());
    }
    Ok(n)
}

fn parse_scenarios(v: &str) -> anyhow::Result<Vec<String>> {
    let mut out: Vec<String> = Vec::new();
    for name in v.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        if !SCENARIO_NAMES.contains(&name) {
            bail!(
                "--scenarios: unknown scenario `{name}`: give some of {}",
                SCENARIO_NAMES.join(", ")
            );
        }
        if !out.iter().any(|s| s == name) {
            out.push(name.to_string());
        }
    }
    if out.is_empty() {
        bail!("--scenarios: give at least one scenario");
    }
    Ok(out)
}

fn parse_plants(v: &str) -> anyhow::Result<Vec<PlantModel>> {
    let mut out = Vec::new();
    for name in v.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let Ok(p) = <PlantModel as clap::ValueEnum>::from_str(name, false) else {
            bail!("--plants: unknown plant `{name}`: give pcc, cosserat or both");
        };
        if !out.contains(&p) {
            out.push(p);
        }
    }
    if out.is_empty() {
        bail!("--plants: give at least one plant");
    }
    Ok(out)
}

/// One draw of the family: the mismatch of the plant and the camera against the controller's
/// nominal parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Draw {
    /// The draw's index.
    pub index: u64,
    /// Factor on E.
    pub elastic_modulus_factor: f64,
    /// Factor on the mass.
    pub mass_factor: f64,
    /// Factor on A_d.
    pub chamber_area_factor: f64,
    /// Offsets of the chamber angles, deg.
    pub chamber_angle_offsets_deg: [f64; 3],
    /// Factor on every damping coefficient of the plant.
    pub damping_factor: f64,
    /// Actuator lag, s.
    pub lag_s: f64,
    /// Actuator rate limit, Pa/s.
    pub rate_limit_pa_per_s: f64,
    /// Actuator hysteresis, Pa.
    pub hysteresis_pa: f64,
    /// Camera rate, Hz (physical and configured).
    pub camera_rate_hz: f64,
    /// Camera delay, s (physical only).
    pub camera_delay_s: f64,
    /// Camera noise, m (physical only).
    pub camera_noise_m: f64,
    /// Lost-frame probability (physical only).
    pub drop_probability: f64,
    /// Seed of the camera's noise and losses.
    pub camera_seed: u64,
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Draw {
    /// Draw `index` of the sweep seeded by `seed`: a function of the two only (not of the
    /// shard, the thread count or the other draws).
    pub fn new(seed: u64, index: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed ^ splitmix64(index)));
        let mut u = |(lo, hi): (f64, f64)| lo + (hi - lo) * rng.random::<f64>();
        let elastic_modulus_factor = u(family::ELASTIC_MODULUS);
        let mass_factor = u(family::MASS);
        let chamber_area_factor = u(family::CHAMBER_AREA);
        let chamber_angle_offsets_deg = [
            u(family::CHAMBER_ANGLE_OFFSET_DEG),
            u(family::CHAMBER_ANGLE_OFFSET_DEG),
            u(family::CHAMBER_ANGLE_OFFSET_DEG),
        ];
        let (d_lo, d_hi) = family::DAMPING;
        let damping_factor = u((d_lo.ln(), d_hi.ln())).exp().clamp(d_lo, d_hi);
        let lag_s = u(family::LAG_S);
        let rate_limit_pa_per_s = u(family::RATE_LIMIT_PA_PER_S);
        let hysteresis_pa = u(family::HYSTERESIS_PA);
        let camera_rate_hz = u(family::CAMERA_RATE_HZ);
        let camera_delay_s = u(family::CAMERA_DELAY_S);
        let camera_noise_m = u(family::CAMERA_NOISE_M);
        Self {
            index,
            elastic_modulus_factor,
            mass_factor,
            chamber_area_factor,
            chamber_angle_offsets_deg,
            damping_factor,
            lag_s,
            rate_limit_pa_per_s,
            hysteresis_pa,
            camera_rate_hz,
            camera_delay_s,
            camera_noise_m,
            drop_probability: LOST_FRAME_PROBABILITY,
            camera_seed: rng.random::<u64>(),
        }
    }

    /// The run's parameters: the controller keeps `nominal` (with the drawn camera rate, which
    /// it is configured with); the plant of kind `plant` runs on the perturbed copy, whose
    /// camera (rate, delay, noise, losses) is the physical one.
    pub fn params(&self, nominal: &Params, plant: PlantModel) -> anyhow::Result<Params> {
        let mut p = nominal.clone();
        p.plant_config = None;
        p.plant.model = plant;
        p.arm.elastic_modulus_pa *= self.elastic_modulus_factor;
        p.arm.mass_kg *= self.mass_factor;
        p.arm.chamber_area_m2 *= self.chamber_area_factor;
        for (a, o) in p
            .arm
            .chamber_angles_deg
            .iter_mut()
            .zip(self.chamber_angle_offsets_deg)
        {
            *a += o;
        }
        let d = self.damping_factor;
        p.plant.damping_mass_rate_per_s *= d;
        p.plant.damping_stiffness_time_s *= d;
        let c = &mut p.plant.cosserat;
        c.damping_mass_rate_per_s *= d;
        c.damping_bending_time_s *= d;
        c.damping_torsion_time_s *= d;
        c.damping_axial_time_s *= d;
        p.actuator.lag_s = self.lag_s;
        p.actuator.rate_limit_pa_per_s = self.rate_limit_pa_per_s;
        p.actuator.hysteresis_pa = self.hysteresis_pa;
        p.camera.rate_hz = self.camera_rate_hz;
        p.camera.delay_s = self.camera_delay_s;
        p.camera.noise_m = self.camera_noise_m;
        p.camera.drop_probability = self.drop_probability;
        p.validate()
            .map_err(|e| e.in_file(Path::new(&format!("draw {}", self.index))))
            .with_context(|| format!("draw {} leaves the parameters' ranges", self.index))?;
        let mut all = nominal.clone().with_plant(Some(p), None);
        all.set_camera_rate(self.camera_rate_hz);
        Ok(all)
    }
}

/// What one run gave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// The largest over x, y, z of the run's mean |error|, m (None: no figure).
    #[serde(with = "f64_bits_opt")]
    pub mean_abs_m: Option<f64>,
    /// The largest over x, y, z of the run's peak |error|, m.
    #[serde(with = "f64_bits_opt")]
    pub peak_abs_m: Option<f64>,
    /// Fraction of the scored ticks whose command saturated.
    #[serde(with = "f64_bits_opt")]
    pub saturated_fraction: Option<f64>,
    /// Safe-state episodes: runs of ticks with a safe command (`FLAG_SAFE`) or safe pressures
    /// written (`FLAG_SAFE_STATE`), pre-roll included.
    pub safe_episodes: u64,
    /// Ticks in the safe state.
    pub safe_ticks: u64,
    /// The simulation's error, if it stopped (the plant diverged, no start equilibrium).
    pub error: Option<String>,
}

/// Floats as their bit patterns in the parts, so that a merge reads back exactly what the
/// shard computed.
mod f64_bits_opt {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => s.serialize_some(&format!("{:016x}", x.to_bits())),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        let v: Option<String> = Option::deserialize(d)?;
        v.map(|h| {
            u64::from_str_radix(&h, 16)
                .map(f64::from_bits)
                .map_err(|_| serde::de::Error::custom(format!("`{h}` is not a float's bits")))
        })
        .transpose()
    }
}

impl Outcome {
    /// Why the run failed (empty: it passed): a divergence (the simulation stopped, a
    /// non-finite figure, or a peak |error| above [`DIVERGENCE_PEAK_M`]), a safe-state outage
    /// (no fault is injected) or saturation for more than [`SATURATION_LIMIT`] of the run.
    pub fn failures(&self) -> Vec<String> {
        let mut why = Vec::new();
        if let Some(e) = &self.error {
            why.push(format!("divergence: the simulation stopped: {e}"));
            return why;
        }
        let finite = |v: Option<f64>| v.filter(|x| x.is_finite());
        match (finite(self.mean_abs_m), finite(self.peak_abs_m)) {
            (Some(_), Some(peak)) if peak > DIVERGENCE_PEAK_M => why.push(format!(
                "divergence: peak error {:.1} mm > {:.0} mm",
                peak * 1e3,
                DIVERGENCE_PEAK_M * 1e3
            )),
            (Some(_), Some(_)) => {}
            _ => why.push("divergence: non-finite error".into()),
        }
        if self.safe_episodes > 0 {
            why.push(format!(
                "safe state: {} episode(s), {} ticks",
                self.safe_episodes, self.safe_ticks
            ));
        }
        if let Some(s) = self.saturated_fraction
            && s > SATURATION_LIMIT
        {
            why.push(format!("saturation: {:.1} % of the run", s * 100.0));
        }
        why
    }

    fn kind(&self) -> [bool; 3] {
        let f = self.failures();
        [
            f.iter().any(|w| w.starts_with("divergence")),
            f.iter().any(|w| w.starts_with("safe state")),
            f.iter().any(|w| w.starts_with("saturation")),
        ]
    }
}

/// One run of the sweep: draw, scenario, plant and what it gave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// Draw index.
    pub draw: u64,
    /// Scenario name.
    pub scenario: String,
    /// Plant.
    pub plant: PlantModel,
    /// Outcome.
    pub outcome: Outcome,
}

/// What a sweep runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// Seed of the draws.
    pub seed: u64,
    /// Draws per scenario and plant.
    pub draws: u64,
    /// Scenario names.
    pub scenarios: Vec<String>,
    /// Plants.
    pub plants: Vec<PlantModel>,
}

/// A shard's part file.
#[derive(Debug, Serialize, Deserialize)]
struct Part {
    format: String,
    spec: SweepSpec,
    shard: Shard,
    cases: Vec<Case>,
}

const PART_FORMAT: &str = "softarm-robustness-part-1";

/// Runs one draw of `scenario` on `plant`.
pub fn run_case(
    nominal: &Params,
    control: &ControlConfig,
    scenario: &Scenario,
    draw: &Draw,
    plant: PlantModel,
) -> Outcome {
    simulate_case(nominal, control, scenario, draw, plant).map_or_else(|o| o, |(o, _)| o)
}

/// Runs one draw of `scenario` on `plant` and records it to `log` (the format of
/// `softarm simulate --log`); a run that could not start is recorded as nothing.
pub fn run_case_logged(
    nominal: &Params,
    control: &ControlConfig,
    scenario: &Scenario,
    draw: &Draw,
    plant: PlantModel,
    log: &Path,
) -> anyhow::Result<Outcome> {
    match simulate_case(nominal, control, scenario, draw, plant) {
        Err(stopped) => Ok(stopped),
        Ok((outcome, result)) => {
            softarm::record::write_run_log(
                log,
                scenario,
                Sensing::Camera,
                PresetName::DEFAULT,
                draw.camera_seed,
                &result.ticks,
            )
            .with_context(|| format!("writing log {}", log.display()))?;
            Ok(outcome)
        }
    }
}

/// The run behind [`run_case`]: its outcome and result, or the outcome of a run that could
/// not start.
fn simulate_case(
    nominal: &Params,
    control: &ControlConfig,
    scenario: &Scenario,
    draw: &Draw,
    plant: PlantModel,
) -> Result<(Outcome, sim::RunResult), Outcome> {
    let stopped = |e: String| Outcome {
        mean_abs_m: None,
        peak_abs_m: None,
        saturated_fraction: None,
        safe_episodes: 0,
        safe_ticks: 0,
        error: Some(e),
    };
    let params = match draw.params(nominal, plant) {
        Ok(p) => p,
        Err(e) => return Err(stopped(format!("{e:#}"))),
    };
    let spec = RunSpec {
        scenario: scenario.clone(),
        params,
        control: control.clone(),
        preset: PresetName::default(),
        sensing: Sensing::Camera,
        seed: draw.camera_seed,
        vented_start: false,
    };
    let (result, trace) = match sim::run_traced(&spec, true) {
        Ok(r) => r,
        Err(e) => return Err(stopped(e.to_string())),
    };
    let w = &result.metrics.whole;
    let largest = |a: f64, b: f64, c: f64| {
        if a.is_finite() && b.is_finite() && c.is_finite() {
            Some(a.max(b).max(c))
        } else {
            Some(f64::NAN)
        }
    };
    let mut safe_episodes = 0;
    let mut safe_ticks = 0;
    let mut was_safe = false;
    for (c, a) in trace.commands.iter().zip(&trace.applied) {
        let safe = c.flags & PressureCommand::FLAG_SAFE != 0
            || a.flags & AppliedPressure::FLAG_SAFE_STATE != 0;
        if safe {
            safe_ticks += 1;
            if !was_safe {
                safe_episodes += 1;
            }
        }
        was_safe = safe;
    }
    let tip_finite = result
        .ticks
        .iter()
        .all(|t| t.tip_m.iter().all(|x| x.is_finite()));
    let outcome = Outcome {
        mean_abs_m: if tip_finite {
            largest(w.x.mean_abs, w.y.mean_abs, w.z.mean_abs)
        } else {
            Some(f64::NAN)
        },
        peak_abs_m: largest(w.x.peak_abs, w.y.peak_abs, w.z.peak_abs),
        saturated_fraction: Some(result.metrics.saturated_fraction),
        safe_episodes,
        safe_ticks,
        error: None,
    };
    Ok((outcome, result))
}

/// Runs the cases of `spec` whose draw `select` admits, on `jobs` threads; the cases in the
/// order (draw, scenario, plant), whatever `jobs`.
pub fn run_sweep(
    spec: &SweepSpec,
    nominal: &Params,
    control: &ControlConfig,
    draws: &[u64],
    jobs: usize,
) -> anyhow::Result<Vec<Case>> {
    let scenarios = spec
        .scenarios
        .iter()
        .map(|n| {
            let sc = Scenario::load_named(n).with_context(|| format!("loading scenario {n}"))?;
            sc.check_reachable(&sc.params(nominal))?;
            Ok(sc)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut jobs_list = Vec::new();
    for &k in draws {
        for si in 0..scenarios.len() {
            for &p in &spec.plants {
                jobs_list.push((k, si, p));
            }
        }
    }
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; jobs_list.len()]);
    let threads = jobs.clamp(1, jobs_list.len().max(1));
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(k, si, p)) = jobs_list.get(i) else {
                        break;
                    };
                    let draw = Draw::new(spec.seed, k);
                    let o = run_case(nominal, control, &scenarios[si], &draw, p);
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(o);
                    }
                }
            });
        }
    });
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a sweep thread panicked"))?;
    jobs_list
        .iter()
        .zip(results)
        .map(|(&(k, si, p), o)| {
            let outcome = o.ok_or_else(|| anyhow::anyhow!("run {k} was not done"))?;
            Ok(Case {
                draw: k,
                scenario: scenarios[si].name.clone(),
                plant: p,
                outcome,
            })
        })
        .collect()
}

/// Runs every scenario and plant of one draw in turn, each recorded to
/// `dir/<scenario>-<plant>.log`.
fn run_draw_logged(
    spec: &SweepSpec,
    nominal: &Params,
    control: &ControlConfig,
    draw: &Draw,
    dir: &Path,
) -> anyhow::Result<Vec<Case>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut cases = Vec::new();
    for name in &spec.scenarios {
        let sc = Scenario::load_named(name).with_context(|| format!("loading scenario {name}"))?;
        sc.check_reachable(&sc.params(nominal))?;
        for &p in &spec.plants {
            let log = dir.join(format!("{}-{}.log", sc.name, p.name()));
            let outcome = run_case_logged(nominal, control, &sc, draw, p, &log)?;
            cases.push(Case {
                draw: draw.index,
                scenario: sc.name.clone(),
                plant: p,
                outcome,
            });
        }
    }
    Ok(cases)
}

/// Aggregates of one group of runs.
#[derive(Debug, Clone, Serialize)]
struct Stats {
    p50_mean_abs_m: Option<f64>,
    p95_mean_abs_m: Option<f64>,
    failures: u64,
    max_mean_abs_m: Option<f64>,
    runs: u64,
    divergences: u64,
    safe_state_outages: u64,
    saturations: u64,
}

/// Nearest-rank percentile `q` (0..=1) of `v`; a run without a finite figure ranks above
/// every other, and a percentile that falls on one is None.
fn percentile(v: &[Option<f64>], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s: Vec<f64> = v
        .iter()
        .map(|x| x.filter(|x| x.is_finite()).unwrap_or(f64::INFINITY))
        .collect();
    s.sort_by(f64::total_cmp);
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    Some(s[rank - 1]).filter(|x| x.is_finite())
}

fn stats<'a>(cases: impl Iterator<Item = &'a Case>) -> Stats {
    let cases: Vec<&Case> = cases.collect();
    let means: Vec<Option<f64>> = cases.iter().map(|c| c.outcome.mean_abs_m).collect();
    let kinds: Vec<[bool; 3]> = cases.iter().map(|c| c.outcome.kind()).collect();
    let count = |i: usize| kinds.iter().filter(|k| k[i]).count() as u64;
    Stats {
        p50_mean_abs_m: percentile(&means, 0.5),
        p95_mean_abs_m: percentile(&means, 0.95),
        failures: kinds.iter().filter(|k| k.iter().any(|b| *b)).count() as u64,
        max_mean_abs_m: percentile(&means, 1.0),
        runs: cases.len() as u64,
        divergences: count(0),
        safe_state_outages: count(1),
        saturations: count(2),
    }
}

#[derive(Debug, Serialize)]
struct ScenarioJson {
    p50_mean_abs_m: Option<f64>,
    p95_mean_abs_m: Option<f64>,
    failures: u64,
    max_mean_abs_m: Option<f64>,
    runs: u64,
    plants: BTreeMap<&'static str, Stats>,
}

#[derive(Debug, Serialize)]
struct FailedJson {
    draw: u64,
    scenario: String,
    plant: &'static str,
    reasons: Vec<String>,
    mean_abs_m: Option<f64>,
    peak_abs_m: Option<f64>,
    saturated_fraction: Option<f64>,
    rerun: String,
    parameters: Draw,
}

#[derive(Debug, Serialize)]
struct ReportJson {
    draws: u64,
    failures: u64,
    scenarios: BTreeMap<String, ScenarioJson>,
    seed: u64,
    plants: Vec<&'static str>,
    runs: u64,
    family: &'static str,
    failed: Vec<FailedJson>,
}

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|x| x.is_finite())
}

fn report(spec: &SweepSpec, cases: &[Case]) -> ReportJson {
    let mut scenarios = BTreeMap::new();
    for name in &spec.scenarios {
        let of = cases.iter().filter(|c| &c.scenario == name);
        let all = stats(of.clone());
        let plants = spec
            .plants
            .iter()
            .map(|p| (p.name(), stats(of.clone().filter(|c| c.plant == *p))))
            .collect();
        scenarios.insert(
            name.clone(),
            ScenarioJson {
                p50_mean_abs_m: all.p50_mean_abs_m,
                p95_mean_abs_m: all.p95_mean_abs_m,
                failures: all.failures,
                max_mean_abs_m: all.max_mean_abs_m,
                runs: all.runs,
                plants,
            },
        );
    }
    let failed: Vec<FailedJson> = cases
        .iter()
        .filter_map(|c| {
            let reasons = c.outcome.failures();
            (!reasons.is_empty()).then(|| FailedJson {
                draw: c.draw,
                scenario: c.scenario.clone(),
                plant: c.plant.name(),
                reasons,
                mean_abs_m: finite(c.outcome.mean_abs_m),
                peak_abs_m: finite(c.outcome.peak_abs_m),
                saturated_fraction: finite(c.outcome.saturated_fraction),
                rerun: format!(
                    "softarm robustness --seed {} --draws {} --draw {} --scenarios {} --plants {}",
                    spec.seed,
                    spec.draws,
                    c.draw,
                    c.scenario,
                    c.plant.name()
                ),
                parameters: Draw::new(spec.seed, c.draw),
            })
        })
        .collect();
    ReportJson {
        draws: spec.draws,
        failures: failed.len() as u64,
        scenarios,
        seed: spec.seed,
        plants: spec.plants.iter().map(|p| p.name()).collect(),
        runs: cases.len() as u64,
        family: "shared/docs/robustness.md",
        failed,
    }
}

fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{:.2}", x * 1e3))
}

/// The markdown table of a report.
fn table(spec: &SweepSpec, r: &ReportJson) -> String {
    let mut s = format!(
        "Robustness sweep: seed {}, {} draws per scenario and plant, camera sensing, preset \
         default ({} runs, {} failed)\n\n",
        spec.seed, spec.draws, r.runs, r.failures
    );
    s.push_str(
        "| scenario | plant | runs | p50 mean (mm) | p95 mean (mm) | max mean (mm) | failures | diverged | safe state | saturated |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for name in &spec.scenarios {
        let Some(sc) = r.scenarios.get(name) else {
            continue;
        };
        for (plant, st) in &sc.plants {
            s.push_str(&format!(
                "| {name} | {plant} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                st.runs,
                mm(st.p50_mean_abs_m),
                mm(st.p95_mean_abs_m),
                mm(st.max_mean_abs_m),
                st.failures,
                st.divergences,
                st.safe_state_outages,
                st.saturations
            ));
        }
    }
    s.push_str(
        "\nmean = the run's largest over x, y, z of the mean |error|; percentiles by nearest \
         rank over runs (a stopped run ranks above all, `-`: no figure). A failure is a \
         divergence (stopped, non-finite or peak error > 100 mm), a safe-state outage or \
         saturation for > 10 % of the run.\n",
    );
    s
}

/// Writes `text` to `path` (`-`: standard output).
fn write_out(path: &Path, text: &str) -> anyhow::Result<()> {
    if path == Path::new("-") {
        let mut out = std::io::stdout().lock();
        out.write_all(text.as_bytes())?;
        out.flush()?;
        Ok(())
    } else {
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    }
}

/// Prints the table (on standard error when the JSON goes to standard output) and writes the
/// JSON.
fn emit(spec: &SweepSpec, cases: &[Case], json: Option<&Path>) -> anyhow::Result<()> {
    let r = report(spec, cases);
    let t = table(spec, &r);
    let json_to_stdout = json.is_some_and(|p| p == Path::new("-"));
    if json_to_stdout {
        eprint!("{t}");
    } else {
        print!("{t}");
    }
    if let Some(p) = json {
        let mut text = serde_json::to_string_pretty(&r)?;
        text.push('\n');
        write_out(p, &text)?;
    }
    Ok(())
}

/// `softarm robustness`.
pub fn run(params: &Params, args: &RobustnessArgs) -> anyhow::Result<()> {
    if let Some(Action::Merge(m)) = &args.action {
        return merge(m);
    }
    if params.plant_config.is_some() {
        bail!(
            "softarm robustness draws the plant's parameters itself: --plant-config and --plant do not apply (use --plants)"
        );
    }
    let spec = SweepSpec {
        seed: args.seed,
        draws: args.draws,
        scenarios: parse_scenarios(&args.scenarios)?,
        plants: parse_plants(&args.plants)?,
    };
    let control = match &args.control {
        Some(p) => ControlConfig::load(p)
            .with_context(|| format!("loading controller settings from {}", p.display()))?,
        None => ControlConfig::default_control(),
    };
    control.preset("default")?;
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    if let Some(k) = args.draw {
        if k >= spec.draws {
            bail!(
                "--draw {k}: the sweep has draws 0..{} (--draws {})",
                spec.draws,
                spec.draws
            );
        }
        let draw = Draw::new(spec.seed, k);
        println!(
            "draw {k} of seed {}:\n{}",
            spec.seed,
            serde_json::to_string_pretty(&draw)?
        );
        let cases = match &args.log_dir {
            Some(dir) => run_draw_logged(&spec, params, &control, &draw, dir)?,
            None => run_sweep(&spec, params, &control, &[k], jobs)?,
        };
        println!();
        for c in &cases {
            let o = &c.outcome;
            let why = o.failures();
            println!(
                "{} on {}: mean {} mm, peak {} mm, saturated {}, safe-state episodes {}: {}",
                c.scenario,
                c.plant.name(),
                mm(o.mean_abs_m.filter(|x| x.is_finite())),
                mm(o.peak_abs_m.filter(|x| x.is_finite())),
                o.saturated_fraction
                    .map_or("-".into(), |s| format!("{:.1} %", s * 100.0)),
                o.safe_episodes,
                if why.is_empty() {
                    "pass".to_string()
                } else {
                    format!("FAIL ({})", why.join("; "))
                }
            );
        }
        if let Some(p) = &args.json {
            let mut text = serde_json::to_string_pretty(&serde_json::json!({
                "draw": draw,
                "runs": cases.iter().map(|c| serde_json::json!({
                    "scenario": c.scenario,
                    "plant": c.plant.name(),
                    "mean_abs_m": finite(c.outcome.mean_abs_m),
                    "peak_abs_m": finite(c.outcome.peak_abs_m),
                    "saturated_fraction": finite(c.outcome.saturated_fraction),
                    "safe_episodes": c.outcome.safe_episodes,
                    "failures": c.outcome.failures(),
                })).collect::<Vec<_>>(),
            }))?;
            text.push('\n');
            write_out(p, &text)?;
        }
        return Ok(());
    }
    match (args.shard, &args.out) {
        (Some(shard), Some(dir)) => {
            let draws: Vec<u64> = (0..spec.draws).filter(|k| shard.holds(*k)).collect();
            let cases = run_sweep(&spec, params, &control, &draws, jobs)?;
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let path = dir.join(format!("part-{}-of-{}.json", shard.index, shard.count));
            let part = Part {
                format: PART_FORMAT.into(),
                spec,
                shard,
                cases,
            };
            let mut text = serde_json::to_string_pretty(&part)?;
            text.push('\n');
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            println!(
                "shard {}/{}: {} draws, {} runs written to {}",
                shard.index,
                shard.count,
                draws.len(),
                part.cases.len(),
                path.display()
            );
            Ok(())
        }
        _ => {
            let draws: Vec<u64> = (0..spec.draws).collect();
            let cases = run_sweep(&spec, params, &control, &draws, jobs)?;
            emit(&spec, &cases, args.json.as_deref())
        }
    }
}

/// `softarm robustness merge DIR`.
fn merge(m: &MergeArgs) -> anyhow::Result<()> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&m.dir)
        .with_context(|| format!("reading {}", m.dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("part-") && n.ends_with(".json"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("{}: no part-I-of-N.json file", m.dir.display());
    }
    let mut spec: Option<SweepSpec> = None;
    let mut count = 0;
    let mut seen = BTreeMap::new();
    let mut cases = Vec::new();
    for path in &paths {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let part: Part = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a part of a sweep", path.display()))?;
        if part.format != PART_FORMAT {
            bail!(
                "{}: format `{}`, expected `{PART_FORMAT}`",
                path.display(),
                part.format
            );
        }
        match &spec {
            None => {
                spec = Some(part.spec.clone());
                count = part.shard.count;
            }
            Some(s) => {
                if *s != part.spec || count != part.shard.count {
                    bail!(
                        "{} belongs to another sweep (seed, draws, scenarios, plants or shard count differ from {})",
                        path.display(),
                        paths[0].display()
                    );
                }
            }
        }
        if let Some(other) = seen.insert(part.shard.index, path.clone()) {
            bail!(
                "shard {}/{} is there twice: {} and {}",
                part.shard.index,
                count,
                other.display(),
                path.display()
            );
        }
        cases.extend(part.cases);
    }
    let Some(spec) = spec else {
        bail!("{}: no part", m.dir.display());
    };
    let missing: Vec<String> = (1..=count)
        .filter(|i| !seen.contains_key(i))
        .map(|i| format!("{i}/{count}"))
        .collect();
    if !missing.is_empty() {
        bail!(
            "{}: shard(s) {} missing",
            m.dir.display(),
            missing.join(", ")
        );
    }
    let order = |c: &Case| {
        (
            c.draw,
            spec.scenarios.iter().position(|s| *s == c.scenario),
            spec.plants.iter().position(|p| *p == c.plant),
        )
    };
    cases.sort_by_key(order);
    let expected = spec.draws as usize * spec.scenarios.len() * spec.plants.len();
    if cases.len() != expected {
        bail!(
            "the parts hold {} runs, the sweep has {expected}",
            cases.len()
        );
    }
    emit(&spec, &cases, m.json.as_deref())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn inside((lo, hi): (f64, f64), v: f64) -> bool {
        v >= lo && v <= hi
    }

    proptest! {
        /// Every draw is a function of the seed and its index only, and lies inside the
        /// family's ranges (shared/docs/robustness.md); the plant's parameters it gives pass
        /// the parameter file's validation and the controller keeps its nominal ones except
        /// the camera rate.
        #[test]
        fn draws_are_deterministic_and_inside_the_family(seed in any::<u64>(), k in 0u64..100_000) {
            let d = Draw::new(seed, k);
            prop_assert_eq!(&d, &Draw::new(seed, k));
            prop_assert!(inside(family::ELASTIC_MODULUS, d.elastic_modulus_factor));
            prop_assert!(inside(family::MASS, d.mass_factor));
            prop_assert!(inside(family::CHAMBER_AREA, d.chamber_area_factor));
            for o in d.chamber_angle_offsets_deg {
                prop_assert!(inside(family::CHAMBER_ANGLE_OFFSET_DEG, o));
            }
            prop_assert!(inside(family::DAMPING, d.damping_factor));
            prop_assert!(inside(family::LAG_S, d.lag_s));
            prop_assert!(inside(family::RATE_LIMIT_PA_PER_S, d.rate_limit_pa_per_s));
            prop_assert!(inside(family::HYSTERESIS_PA, d.hysteresis_pa));
            prop_assert!(inside(family::CAMERA_RATE_HZ, d.camera_rate_hz));
            prop_assert!(inside(family::CAMERA_DELAY_S, d.camera_delay_s));
            prop_assert!(inside(family::CAMERA_NOISE_M, d.camera_noise_m));
            prop_assert_eq!(d.drop_probability, LOST_FRAME_PROBABILITY);

            let nominal = Params::default_arm();
            let p = d.params(&nominal, PlantModel::Cosserat).expect("valid parameters");
            let plant = p.plant_params();
            prop_assert_eq!(plant.plant.model, PlantModel::Cosserat);
            prop_assert_eq!(plant.arm.elastic_modulus_pa, nominal.arm.elastic_modulus_pa * d.elastic_modulus_factor);
            prop_assert_eq!(plant.arm.mass_kg, nominal.arm.mass_kg * d.mass_factor);
            prop_assert_eq!(plant.plant.cosserat.damping_bending_time_s, nominal.plant.cosserat.damping_bending_time_s * d.damping_factor);
            prop_assert_eq!(plant.actuator.lag_s, d.lag_s);
            prop_assert_eq!(plant.camera.delay_s, d.camera_delay_s);
            prop_assert_eq!(plant.camera.rate_hz, d.camera_rate_hz);
            // The controller's side: nominal but for the configured camera rate.
            prop_assert_eq!(p.camera.rate_hz, d.camera_rate_hz);
            prop_assert_eq!(p.camera.delay_s, nominal.camera.delay_s);
            prop_assert_eq!(p.camera.noise_m, nominal.camera.noise_m);
            prop_assert_eq!(&p.arm, &nominal.arm);
            prop_assert_eq!(&p.actuator, &nominal.actuator);
        }
    }

    /// Draws differ from index to index and from seed to seed.
    #[test]
    fn different_indices_and_seeds_give_different_draws() {
        assert_ne!(Draw::new(1, 0), Draw::new(1, 1));
        assert_ne!(
            Draw::new(1, 0).elastic_modulus_factor,
            Draw::new(2, 0).elastic_modulus_factor
        );
    }

    /// Nearest rank: p50 of 1..=10 is 5, p95 is 10; a stopped run ranks last.
    #[test]
    fn percentiles_are_nearest_rank_with_stopped_runs_last() {
        let v: Vec<Option<f64>> = (1..=10).map(|i| Some(f64::from(i))).collect();
        assert_eq!(percentile(&v, 0.5), Some(5.0));
        assert_eq!(percentile(&v, 0.95), Some(10.0));
        let mut w = v.clone();
        w[0] = None;
        assert_eq!(percentile(&w, 1.0), None);
        assert_eq!(percentile(&w, 0.5), Some(6.0));
    }

    /// The failure rule: each criterion alone fails a run, and a clean run passes.
    #[test]
    fn each_failure_criterion_fails_a_run() {
        let ok = Outcome {
            mean_abs_m: Some(0.002),
            peak_abs_m: Some(0.01),
            saturated_fraction: Some(0.05),
            safe_episodes: 0,
            safe_ticks: 0,
            error: None,
        };
        assert!(ok.failures().is_empty());
        let peak = Outcome {
            peak_abs_m: Some(0.11),
            ..ok.clone()
        };
        assert!(peak.failures()[0].starts_with("divergence"));
        let nan = Outcome {
            mean_abs_m: Some(f64::NAN),
            ..ok.clone()
        };
        assert!(nan.failures()[0].starts_with("divergence"));
        let safe = Outcome {
            safe_episodes: 1,
            safe_ticks: 40,
            ..ok.clone()
        };
        assert!(safe.failures()[0].starts_with("safe state"));
        let sat = Outcome {
            saturated_fraction: Some(0.11),
            ..ok.clone()
        };
        assert!(sat.failures()[0].starts_with("saturation"));
        let stopped = Outcome {
            error: Some("the plant diverged".into()),
            ..ok
        };
        assert!(stopped.failures()[0].starts_with("divergence"));
    }

    #[test]
    fn bad_shards_are_refused_with_the_rule() {
        assert!(
            parse_shard("0/2")
                .expect_err("refused")
                .contains("1 <= I <= N")
        );
        assert!(
            parse_shard("3/2")
                .expect_err("refused")
                .contains("1 <= I <= N")
        );
        assert!(parse_shard("1/0").is_err());
        assert!(parse_shard("x").expect_err("refused").contains("I/N"));
        assert_eq!(parse_shard("2/3"), Ok(Shard { index: 2, count: 3 }));
        assert!(parse_draws("0").is_err());
        assert!(parse_scenarios("reach,nope").is_err());
        assert!(parse_plants("pcc,rod").is_err());
    }

    /// Every draw falls in exactly one shard.
    #[test]
    fn shards_partition_the_draws() {
        for n in 1..6 {
            for k in 0..50 {
                let holders = (1..=n)
                    .filter(|i| {
                        Shard {
                            index: *i,
                            count: n,
                        }
                        .holds(k)
                    })
                    .count();
                assert_eq!(holders, 1);
            }
        }
    }

    /// Draw `draw` of the default sweep (seed [`DEFAULT_SEED`]) of `scenario` on the rod, on the
    /// nominal arm's parameters with `control`.
    fn rod_run(scenario: &str, draw: u64, control: &ControlConfig) -> Outcome {
        let scenario = Scenario::load_named(scenario).expect("scenario");
        run_case(
            &Params::default_arm(),
            control,
            &scenario,
            &Draw::new(DEFAULT_SEED, draw),
            PlantModel::Cosserat,
        )
    }

    /// Draw 194 of the default sweep, a soft and lightly damped rod (E x0.77, damping x0.56,
    /// 35 ms valves, a 73 Hz camera 15 ms late): its second bending mode sits below the
    /// notch's configured centre, and `track` diverges with the notch held there; with the
    /// notch following the elastic scale (the default) it holds (shared/docs/model.md,
    /// section 9.7).
    #[test]
    fn a_soft_lightly_damped_rod_holds_with_the_notch_following_the_scale() {
        let run = |control: &ControlConfig| rod_run("track", 194, control);
        let control = ControlConfig::default_control();
        let follows = run(&control);
        assert!(follows.failures().is_empty(), "{follows:?}");
        assert!(follows.mean_abs_m.is_some_and(|m| m < 0.005), "{follows:?}");
        let mut fixed = control.clone();
        if let Some(e) = &mut fixed.elastic_scale {
            e.notch_follows = false;
        }
        // The resonance watch off too: it would move the notch down on its own.
        fixed.resonance_watch = None;
        let held = run(&fixed);
        assert!(!held.failures().is_empty(), "{held:?}");
    }

    /// Draw 41 of the default sweep: a rod with 0.90 of the modulus and 1.07 of the mass
    /// (modes at 0.92 of the nominal ones; the elastic scale sees the modulus only), damping
    /// x0.59, 38 ms valves and a 77 Hz camera 18 ms late: it oscillates at about 5 Hz from
    /// the pre-roll on, below the notch, and `reach` diverges; the resonance watch moves the
    /// notch onto the oscillation in the pre-roll's hold and the run holds
    /// (shared/docs/model.md, section 9.8).
    #[test]
    fn a_heavy_slow_rod_holds_with_the_resonance_watch() {
        let run = |control: &ControlConfig| rod_run("reach", 41, control);
        let control = ControlConfig::default_control();
        assert!(control.resonance_watch.is_some());
        let watched = run(&control);
        assert!(watched.failures().is_empty(), "{watched:?}");
        assert!(watched.mean_abs_m.is_some_and(|m| m < 0.003), "{watched:?}");
        let mut unwatched = control.clone();
        unwatched.resonance_watch = None;
        let lost = run(&unwatched);
        assert!(!lost.failures().is_empty(), "{lost:?}");
    }

    /// Draw 94 of the default sweep: a stiff rod (E x1.22, chamber area x1.09), damping x0.53,
    /// 47 ms valves and a camera 17 ms late. It holds through the pre-roll, then oscillates at
    /// 5.1-5.5 Hz once the swing moves, below the notch; at 13 mm the oscillation saturates the
    /// command beyond the authority schedule's 15 mm gate, the schedule took the arm for a
    /// pinned one, and under the soft lost-authority preset (no loop shaping) it diverged. With
    /// the watch's moving trigger (10 mm) the oscillating arm is not taken for a pinned one and
    /// the notch moves onto it; with the trigger out of reach it diverges as before
    /// (shared/docs/model.md, section 9.8).
    #[test]
    fn an_oscillating_rod_is_not_taken_for_a_pinned_one() {
        let run = |control: &ControlConfig| rod_run("swing", 94, control);
        let control = ControlConfig::default_control();
        let held = run(&control);
        assert!(held.failures().is_empty(), "{held:?}");
        assert!(held.mean_abs_m.is_some_and(|m| m < 0.01), "{held:?}");
        let mut blind = control.clone();
        if let Some(w) = &mut blind.resonance_watch {
            w.moving_trigger_m = 0.1;
        }
        let lost = run(&blind);
        assert!(!lost.failures().is_empty(), "{lost:?}");
    }

    /// Draw 152 of the default sweep: a soft rod (E x0.71) with slow valves (60 ms) and a 66 Hz
    /// camera 20 ms late. In the swing's fast moves it lags, its command saturates with the tip
    /// 20-30 mm off at 0.3-0.6 m/s, and by saturation and error alone the authority schedule
    /// took it for a pinned arm: under the soft lost-authority preset it lost the move (12.5 mm
    /// mean). A fast tip whose setpoint moves is not pinned: it tracks (shared/docs/model.md,
    /// section 9.9).
    #[test]
    fn a_soft_rod_lagging_the_swing_is_not_taken_for_a_pinned_one() {
        let run = |control: &ControlConfig| rod_run("swing", 152, control);
        let control = ControlConfig::default_control();
        let tracked = run(&control);
        assert!(tracked.failures().is_empty(), "{tracked:?}");
        assert!(tracked.mean_abs_m.is_some_and(|m| m < 0.005), "{tracked:?}");
        let mut speed_blind = control.clone();
        if let Some(a) = &mut speed_blind.authority_schedule {
            a.max_speed_m_s = None;
        }
        let lost = run(&speed_blind);
        assert!(lost.mean_abs_m.is_some_and(|m| m > 0.008), "{lost:?}");
    }

    /// Draw 75 of the default sweep: a 95 Hz camera with 0.87 mm of noise on a soft, lightly
    /// damped rod. Frames are gated in a fast move; by the count alone the tip filter
    /// re-initialised at the sixth, 63 ms after the last accepted one, past the estimator's
    /// 50 ms prediction across gaps, and the chain went to its safe state for 12 ticks; with
    /// the time bound it re-initialises at 32 ms and no tick is safe
    /// (shared/docs/model.md, section 9.8).
    #[test]
    fn a_slow_camera_reinitialises_the_tip_filter_before_the_estimate_goes_stale() {
        let run = |control: &ControlConfig| rod_run("reach", 75, control);
        let control = ControlConfig::default_control();
        let timed = run(&control);
        assert!(timed.failures().is_empty(), "{timed:?}");
        assert_eq!(timed.safe_ticks, 0, "{timed:?}");
        let mut counted = control.clone();
        counted.tip_filter.reinit_after_s = 10.0;
        let safe = run(&counted);
        assert!(safe.safe_episodes > 0, "{safe:?}");
    }
}
