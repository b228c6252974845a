//! The closed loop's stability margins, measured by a stepped-sine injection at the command
//! (`softarm margins`; shared/docs/model.md, "Stability margins").
//!
//! The loop is broken at the command: the plant receives `e = u + d`, where `u` is the smc
//! node's command and `d(t) = a sin(w t) v` is injected along a direction `v` of the six
//! chamber pressures ([`sim::CommandHook`]). With `u_v`, `e_v` the projections on `v` (minus
//! the command before the injection), the loop transfer of that direction, the others closed,
//! is `L(jw) = -U_v(jw) / E_v(jw)`: both measured, so the injection's amplitude cancels. One
//! frequency per run (stepped sine): the injection starts after the pose is held, settles,
//! and `U_v`, `E_v` are the Fourier coefficients at `w` over a whole number of periods. The
//! margins follow from the points ([`margins`]).

use std::f64::consts::TAU;
use std::ops::Range;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Complex, DVector, Vector3};
use serde::Serialize;

use crate::config::{Params, PlantModel};
use crate::control::{ControlConfig, PresetName};
use crate::model::arm::{ArmModel, Statics};
use crate::msg::{AppliedPressure, CHAMBERS, PressureCommand};
use crate::node::FeedforwardNode;
use crate::scenario::{ControllerMode, Scenario, ScenarioError};
use crate::sim::{self, CommandHook, RunSpec, Sensing, SimError};
use crate::time::TickPlan;

/// The required gain margin, dB (issue 14).
pub const REQUIRED_GAIN_MARGIN_DB: f64 = 6.0;
/// The required phase margin, deg (issue 14).
pub const REQUIRED_PHASE_MARGIN_DEG: f64 = 30.0;

/// Errors of a margin measurement.
#[derive(Debug, thiserror::Error)]
pub enum MarginsError {
    /// A setting out of its range.
    #[error("{0}")]
    BadInput(String),
    /// The pose's scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// The module's result.
pub type Result<T> = std::result::Result<T, MarginsError>;

/// The sweep: frequencies, amplitude and timing of every point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSettings {
    /// Lowest frequency, Hz (default 0.2).
    pub f_min_hz: f64,
    /// Highest frequency, Hz (default 20).
    pub f_max_hz: f64,
    /// Number of frequencies, log spaced from `f_min_hz` to `f_max_hz` (default 24, 2-200).
    pub points: usize,
    /// Injection amplitude along the unit direction, Pa (default 10 kPa: no chamber moves by
    /// more than that; 0 < a <= 50 kPa). Below 1 % of the pressure range; large enough to
    /// stand above the command's own noise along the direction with the camera (about 25 kPa
    /// RMS with today's default controller at the reach pose, spread over the band).
    pub amplitude_pa: f64,
    /// Closed-loop hold at the pose after the simulation's pre-roll, before the injection, s
    /// (default 1; the command's mean over its last half second is the operating point `u0`).
    pub hold_s: f64,
    /// The injection settles for the longer of this many periods and `settle_min_s` before
    /// the measurement window (default 1 period).
    pub settle_periods: f64,
    /// See `settle_periods`, s (default 1).
    pub settle_min_s: f64,
    /// The window holds the larger of this many whole periods and enough to last
    /// `measure_min_s` (default 3).
    pub measure_periods: u64,
    /// See `measure_periods`, s (default 6: the noise of the camera loop averages out).
    pub measure_min_s: f64,
}

impl Default for SweepSettings {
    fn default() -> Self {
        Self {
            f_min_hz: 0.2,
            f_max_hz: 20.0,
            points: 24,
            amplitude_pa: 1e4,
            hold_s: 1.0,
            settle_periods: 1.0,
            settle_min_s: 1.0,
            measure_periods: 3,
            measure_min_s: 6.0,
        }
    }
}

/// The length of the baseline before the injection whose mean command is `u0`, s.
pub const BASELINE_S: f64 = 0.5;

impl SweepSettings {
    /// Refuses settings out of range, naming the setting, for a loop ticking every `dt_s`.
    pub fn validate(&self, dt_s: f64) -> Result<()> {
        let bad = |m: String| Err(MarginsError::BadInput(m));
        let nyquist = 0.5 / dt_s;
        if !(self.f_min_hz.is_finite() && self.f_min_hz > 0.0) {
            return bad(format!(
                "the lowest frequency must be positive, not {} Hz",
                self.f_min_hz
            ));
        }
        if !(self.f_max_hz.is_finite() && self.f_max_hz > self.f_min_hz) {
            return bad(format!(
                "the highest frequency ({} Hz) must be above the lowest ({} Hz)",
                self.f_max_hz, self.f_min_hz
            ));
        }
        if self.f_max_hz > 0.25 * nyquist {
            return bad(format!(
                "the highest frequency ({} Hz) must be at most a quarter of the loop's Nyquist frequency ({} Hz)",
                self.f_max_hz,
                0.25 * nyquist
            ));
        }
        if !(2..=200).contains(&self.points) {
            return bad(format!(
                "the number of points must be 2-200, not {}",
                self.points
            ));
        }
        if !(self.amplitude_pa.is_finite() && self.amplitude_pa > 0.0 && self.amplitude_pa <= 5e4) {
            return bad(format!(
                "the amplitude must be above 0 and at most 50000 Pa, not {} Pa",
                self.amplitude_pa
            ));
        }
        let times = [
            ("hold_s", self.hold_s, BASELINE_S),
            ("settle_min_s", self.settle_min_s, 0.0),
            (
                "the measurement window (--window-s)",
                self.measure_min_s,
                0.1,
            ),
            ("settle_periods", self.settle_periods, 0.0),
        ];
        for (name, v, min) in times {
            if !(v.is_finite() && v >= min && v <= 1e3) {
                return bad(format!("{name} must be {min}-1000, not {v}"));
            }
        }
        if !(1..=1000).contains(&self.measure_periods) {
            return bad(format!(
                "measure_periods must be 1-1000, not {}",
                self.measure_periods
            ));
        }
        Ok(())
    }

    /// The nominal frequencies, Hz: `points` log spaced from `f_min_hz` to `f_max_hz`.
    pub fn frequencies(&self) -> Vec<f64> {
        let n = self.points.max(2);
        let r = (self.f_max_hz / self.f_min_hz).ln();
        (0..n)
            .map(|i| self.f_min_hz * (r * i as f64 / (n - 1) as f64).exp())
            .collect()
    }
}

/// One stepped-sine point's timing, in ticks of `dt_s`: the injection
/// `d_k = a sin(w (k - start) dt)` from tick `start`, a settling time, then a window of a whole
/// number of periods (the frequency is adjusted so that the window is a whole number of ticks).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SineSchedule {
    /// The injected frequency, Hz (the nominal one adjusted to the window, by < 0.1 %).
    pub freq_hz: f64,
    /// Tick length, s.
    pub dt_s: f64,
    /// First tick of the injection.
    pub start_tick: u64,
    /// Ticks from the start to the window.
    pub settle_ticks: u64,
    /// Whole periods in the window.
    pub cycles: u64,
    /// Ticks of the window.
    pub window_ticks: u64,
    /// Amplitude `a`.
    pub amplitude: f64,
}

impl SineSchedule {
    /// The schedule of nominal frequency `freq_hz` (positive, below a quarter of the tick rate)
    /// starting at tick `start_tick`.
    pub fn new(freq_hz: f64, dt_s: f64, start_tick: u64, s: &SweepSettings) -> Self {
        let period = 1.0 / freq_hz;
        let settle_s = (s.settle_periods * period).max(s.settle_min_s);
        let cycles = s
            .measure_periods
            .max((s.measure_min_s * freq_hz).ceil() as u64)
            .max(1);
        let window_ticks = ((cycles as f64 * period / dt_s).round() as u64).max(4 * cycles);
        Self {
            freq_hz: cycles as f64 / (window_ticks as f64 * dt_s),
            dt_s,
            start_tick,
            settle_ticks: (settle_s / dt_s).round() as u64,
            cycles,
            window_ticks,
            amplitude: s.amplitude_pa,
        }
    }

    /// The injection at tick `k` (0 before the start).
    pub fn signal(&self, k: u64) -> f64 {
        if k < self.start_tick {
            0.0
        } else {
            self.amplitude * (self.phase(k)).sin()
        }
    }

    fn phase(&self, k: u64) -> f64 {
        TAU * self.freq_hz * (k - self.start_tick) as f64 * self.dt_s
    }

    /// The ticks of the measurement window.
    pub fn window(&self) -> Range<u64> {
        let a = self.start_tick + self.settle_ticks;
        a..a + self.window_ticks
    }
}

/// Fourier sums of `u_v` and `e_v` at the schedule's frequency over its window.
#[derive(Debug, Clone, Copy, Default)]
struct Fourier {
    u: Complex<f64>,
    e: Complex<f64>,
    n: u64,
    u_sum: f64,
    u_sq: f64,
    e_sum: f64,
    e_sq: f64,
}

impl Fourier {
    fn add(&mut self, phase: f64, u: f64, e: f64) {
        let c = Complex::from_polar(1.0, -phase);
        self.u += c * u;
        self.e += c * e;
        self.n += 1;
        self.u_sum += u;
        self.u_sq += u * u;
        self.e_sum += e;
        self.e_sq += e * e;
    }

    /// The fraction of a signal's variance in the window that is at the frequency.
    fn fundamental_fraction(coef: Complex<f64>, sum: f64, sq: f64, n: u64) -> f64 {
        let n = n as f64;
        let var = sq / n - (sum / n).powi(2);
        let p1 = 2.0 * coef.norm_sqr() / (n * n);
        if var > 0.0 { (p1 / var).min(1.0) } else { 0.0 }
    }
}

/// One measured point of `L(jw)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrequencyPoint {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Re L.
    pub re: f64,
    /// Im L.
    pub im: f64,
    /// |L|, dB.
    pub gain_db: f64,
    /// arg L, deg, in (-180, 180].
    pub phase_deg: f64,
    /// The fraction of `u_v`'s variance over the window at the injected frequency (1: all
    /// of the response is the linear loop's; low: noise, a limit cycle or nonlinearity).
    pub u_fundamental_fraction: f64,
    /// The same for `e_v`.
    pub e_fundamental_fraction: f64,
}

impl FrequencyPoint {
    /// L as a complex number.
    pub fn l(&self) -> Complex<f64> {
        Complex::new(self.re, self.im)
    }

    fn from_l(freq_hz: f64, l: Complex<f64>, u_frac: f64, e_frac: f64) -> Self {
        Self {
            freq_hz,
            re: l.re,
            im: l.im,
            gain_db: 20.0 * l.norm().log10(),
            phase_deg: l.arg().to_degrees(),
            u_fundamental_fraction: u_frac,
            e_fundamental_fraction: e_frac,
        }
    }
}

/// The injection and measurement of one point along one direction, tick by tick: what the
/// simulation's hook ([`sim::CommandHook`]) and the tests' synthetic loops both run.
#[derive(Debug, Clone)]
pub struct Probe {
    /// The schedule.
    pub schedule: SineSchedule,
    v: Vec<f64>,
    baseline_ticks: u64,
    base_sum: Vec<f64>,
    base_n: u64,
    u0: Option<Vec<f64>>,
    fourier: Fourier,
}

impl Probe {
    /// A probe injecting along `v` (normalised here; not zero) with `schedule`; the operating
    /// point `u0` is the mean command over the `baseline_ticks` before the injection.
    pub fn new(schedule: SineSchedule, v: &[f64], baseline_ticks: u64) -> Self {
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm > 0.0, "the injection direction must not be zero");
        Self {
            schedule,
            v: v.iter().map(|x| x / norm).collect(),
            baseline_ticks,
            base_sum: vec![0.0; v.len()],
            base_n: 0,
            u0: None,
            fourier: Fourier::default(),
        }
    }

    /// The plant's input `e = u + d v` at tick `k` for the controller's command `u`, and the
    /// command's record (baseline before the injection, Fourier sums in the window).
    pub fn inject(&mut self, k: u64, u: &[f64]) -> Vec<f64> {
        let s = &self.schedule;
        if k < s.start_tick {
            if k + self.baseline_ticks >= s.start_tick {
                for (b, x) in self.base_sum.iter_mut().zip(u) {
                    *b += x;
                }
                self.base_n += 1;
            }
            return u.to_vec();
        }
        let u0 = self.u0.get_or_insert_with(|| {
            if self.base_n > 0 {
                self.base_sum
                    .iter()
                    .map(|b| b / self.base_n as f64)
                    .collect()
            } else {
                u.to_vec()
            }
        });
        let d = s.signal(k);
        let e: Vec<f64> = u.iter().zip(&self.v).map(|(x, v)| x + d * v).collect();
        if s.window().contains(&k) {
            let proj = |x: &[f64]| -> f64 {
                x.iter()
                    .zip(u0.iter())
                    .zip(&self.v)
                    .map(|((x, o), v)| (x - o) * v)
                    .sum()
            };
            self.fourier.add(s.phase(k), proj(u), proj(&e));
        }
        e
    }

    /// The direction (unit).
    pub fn direction(&self) -> &[f64] {
        &self.v
    }

    /// Whether the window is complete.
    pub fn complete(&self) -> bool {
        self.fourier.n == self.schedule.window_ticks
    }

    /// The measured point `L = -U_v / E_v`; `None` before the window is complete.
    pub fn point(&self) -> Option<FrequencyPoint> {
        if !self.complete() {
            return None;
        }
        let f = &self.fourier;
        let l = -f.u / f.e;
        Some(FrequencyPoint::from_l(
            self.schedule.freq_hz,
            l,
            Fourier::fundamental_fraction(f.u, f.u_sum, f.u_sq, f.n),
            Fourier::fundamental_fraction(f.e, f.e_sum, f.e_sq, f.n),
        ))
    }
}

/// A margin at one crossover.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Crossover {
    /// The crossover frequency, Hz.
    pub freq_hz: f64,
    /// The margin there: dB for a gain margin (positive: the gain may rise by this much; negative:
    /// it may fall by this much, at a phase crossover where |L| > 1), deg for a phase margin.
    pub margin: f64,
}

/// The margins of a measured `L(jw)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Margins {
    /// The gain margin at every phase crossover (arg L = -180 deg mod 360) in range, by frequency.
    pub gain: Vec<Crossover>,
    /// The phase margin `180 + arg L` (in (-180, 180]) at every gain crossover (|L| = 1) in
    /// range, by frequency.
    pub phase: Vec<Crossover>,
}

impl Margins {
    /// The smallest gain margin in magnitude (`None`: no phase crossover in range).
    pub fn worst_gain(&self) -> Option<Crossover> {
        self.gain
            .iter()
            .copied()
            .min_by(|a, b| a.margin.abs().total_cmp(&b.margin.abs()))
    }

    /// The smallest phase margin (`None`: no gain crossover in range).
    pub fn worst_phase(&self) -> Option<Crossover> {
        self.phase
            .iter()
            .copied()
            .min_by(|a, b| a.margin.total_cmp(&b.margin))
    }

    /// Whether every margin in range holds the requirement (|gain margin| >= 6 dB, phase margin
    /// >= 30 deg); a margin without a crossover in range holds.
    pub fn pass(&self) -> bool {
        self.worst_gain()
            .is_none_or(|g| g.margin.abs() >= REQUIRED_GAIN_MARGIN_DB)
            && self
                .worst_phase()
                .is_none_or(|p| p.margin >= REQUIRED_PHASE_MARGIN_DEG)
    }
}

/// Wraps an angle to (-180, 180], deg.
fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// The phase of `points` (sorted by frequency), unwrapped from the first point's in
/// (-180, 180]: each step taken as the smallest turn.
pub fn unwrapped_phase_deg(points: &[(f64, Complex<f64>)]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(points.len());
    for (_, l) in points {
        let p = l.arg().to_degrees();
        let v = match out.last() {
            None => p,
            Some(prev) => prev + wrap_deg(p - prev),
        };
        out.push(v);
    }
    out
}

/// The gain and phase margins of `L` at the frequencies of `points` (Hz, increasing): the
/// crossovers between neighbouring points, interpolated linearly in log frequency (gain in dB,
/// unwrapped phase in deg). A gain crossover is where |L| passes 1; a phase crossover where the
/// unwrapped phase passes an odd multiple of 180 deg.
pub fn margins(points: &[(f64, Complex<f64>)]) -> Margins {
    let phase = unwrapped_phase_deg(points);
    let gain: Vec<f64> = points
        .iter()
        .map(|(_, l)| 20.0 * l.norm().log10())
        .collect();
    let lf: Vec<f64> = points.iter().map(|(f, _)| f.ln()).collect();
    let mut out = Margins {
        gain: Vec::new(),
        phase: Vec::new(),
    };
    let at = |i: usize, t: f64| (lf[i] + t * (lf[i + 1] - lf[i])).exp();
    for i in 0..points.len().saturating_sub(1) {
        let (g0, g1) = (gain[i], gain[i + 1]);
        let (p0, p1) = (phase[i], phase[i + 1]);
        if !(g0.is_finite() && g1.is_finite() && p0.is_finite() && p1.is_finite()) {
            continue;
        }
        // Gain crossovers: g passes 0 dB.
        if (g0 >= 0.0) != (g1 >= 0.0) {
            let t = if g0 == g1 { 0.0 } else { g0 / (g0 - g1) };
            out.phase.push(Crossover {
                freq_hz: at(i, t),
                margin: wrap_deg(p0 + t * (p1 - p0) + 180.0),
            });
        }
        // Phase crossovers: every odd multiple of 180 deg in [min, max) of the interval's phase.
        let (lo, hi) = (p0.min(p1), p0.max(p1));
        let mut m = ((lo - 180.0) / 360.0).ceil();
        while 360.0 * m + 180.0 < hi || (360.0 * m + 180.0 == hi && p0 == p1) {
            let c = 360.0 * m + 180.0;
            let t = if p0 == p1 { 0.0 } else { (c - p0) / (p1 - p0) };
            out.gain.push(Crossover {
                freq_hz: at(i, t),
                margin: -(g0 + t * (g1 - g0)),
            });
            m += 1.0;
        }
    }
    out
}

/// A direction of tip force in the controller's model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// A tip force along x.
    X,
    /// A tip force along y.
    Y,
    /// A tip force along z.
    Z,
}

impl Direction {
    /// Every direction.
    pub const ALL: [Direction; 3] = [Direction::X, Direction::Y, Direction::Z];

    /// The name in tables and files.
    pub fn name(self) -> &'static str {
        match self {
            Direction::X => "x",
            Direction::Y => "y",
            Direction::Z => "z",
        }
    }

    fn axis(self) -> usize {
        self as usize
    }
}

/// The pressure pattern of a unit tip force along `dir` at the pose the feedforward holds at
/// the start of `scenario` (its `q_ff`), in the controller's model: `tau = J^T f` mapped to
/// pressures as the controller's feedback maps it (`(A_d B^T)^-1` per section,
/// [`ArmModel::holding_pressures`]), normalised to unit length.
pub fn direction_vector(params: &Params, scenario: &Scenario, dir: Direction) -> Result<[f64; 6]> {
    let sp = FeedforwardNode::start_of(params, scenario);
    let model = ArmModel::controller(&params.arm);
    if model.chambers() != CHAMBERS || sp.q_ff.len() != model.coords() {
        return Err(MarginsError::BadInput(format!(
            "the controller's model has {} chambers; the margins need {CHAMBERS}",
            model.chambers()
        )));
    }
    let mut st = Statics::new(model);
    st.update(&sp.q_ff);
    let mut f = Vector3::zeros();
    f[dir.axis()] = 1.0;
    let tau: DVector<f64> = st.tip_jacobian().transpose() * f;
    let p = st.model.holding_pressures(&tau);
    let norm = p.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(MarginsError::BadInput(format!(
            "no pressure pattern pushes the tip along {} at this pose",
            dir.name()
        )));
    }
    Ok(std::array::from_fn(|i| p[i] / norm))
}

/// The scenario of a margin measurement at the pose where `source` ends (the end of its
/// last move, its final hold): a constant setpoint there from the start (the plant starts at
/// rest under its feedforward and the loop holds it through the pre-roll), with `source`'s seed,
/// controller, camera and actuator. Refuses a scenario without feedback (feedforward alone),
/// or with obstacles or a disturbance (the loop would not be at rest).
pub fn hold_scenario(source: &Scenario, params: &Params) -> Result<Scenario> {
    if source.controller.mode != ControllerMode::Smc {
        return Err(MarginsError::BadInput(format!(
            "scenario `{}` runs the feedforward alone: there is no loop to measure",
            source.name
        )));
    }
    if !source.obstacles.is_empty() || source.disturbance.is_some() {
        return Err(MarginsError::BadInput(format!(
            "scenario `{}` has obstacles or a disturbance: measure the margins at a free pose",
            source.name
        )));
    }
    let x = source.trajectory().end_position();
    let text = format!(
        "name = \"{name}-hold\"\n\
         description = \"The final pose of {name}, held.\"\n\
         paper_figure = \"-\"\n\
         seed = {seed}\n\
         [controller]\nmode = \"smc\"\nfeedforward = \"static\"\n\
         [trajectory]\nstart_m = [{x:?}, {y:?}, {z:?}]\n\
         [[trajectory.segments]]\nkind = \"hold\"\nduration_s = 1.0\n\
         [paper]\ncondition = \"sim\"\n\
         x = {{ mean_abs = 1.0, peak_abs = 1.0 }}\nz = {{ mean_abs = 1.0, peak_abs = 1.0 }}\n",
        name = source.name,
        seed = source.seed,
        x = x.x,
        y = x.y,
        z = x.z,
    );
    let origin = PathBuf::from(format!(
        "{} (its final pose, held)",
        source.source.display()
    ));
    let mut sc = Scenario::from_toml_str(&text, &origin)?;
    sc.source = source.source.clone();
    sc.controller = source.controller;
    sc.camera = source.camera.clone();
    sc.actuator = source.actuator.clone();
    sc.paper = source.paper;
    sc.check_reachable(&sc.params(params))?;
    Ok(sc)
}

/// One SISO loop to measure: a run (its scenario a [`hold_scenario`]) and a direction.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    /// The plant's name (for reports).
    pub plant: PlantModel,
    /// The pose's name (for reports).
    pub pose: String,
    /// The direction.
    pub direction: Direction,
    /// Its pressure pattern (unit).
    pub vector: [f64; 6],
    /// The run (its duration is set per point).
    pub spec: RunSpec,
}

impl LoopSetup {
    /// The loop of `direction` on `plant` at the pose where scenario `pose` ends, with the
    /// controller settings `control` and `preset`, `sensing` and `seed` (default: the scenario's).
    /// The resonance watch (`[resonance_watch]`) is off: the injected sine is an oscillation
    /// in a hold, which it would take for the arm's and answer by moving the notch, so the
    /// loop is measured as it runs on an arm that does not oscillate (shared/docs/model.md,
    /// section 9.8).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        params: &Params,
        plant: PlantModel,
        pose: &Scenario,
        direction: Direction,
        control: &ControlConfig,
        preset: &PresetName,
        sensing: Sensing,
        seed: Option<u64>,
    ) -> Result<Self> {
        let params = params.clone().with_plant(None, Some(plant));
        let scenario = hold_scenario(pose, &params)?;
        let vector = direction_vector(&scenario.params(&params), &scenario, direction)?;
        Ok(Self {
            plant,
            pose: pose.name.clone(),
            direction,
            vector,
            spec: RunSpec {
                seed: seed.unwrap_or(scenario.seed),
                scenario,
                params,
                control: ControlConfig {
                    resonance_watch: None,
                    ..control.clone()
                },
                preset: preset.clone(),
                sensing,
                vented_start: false,
            },
        })
    }
}

/// The hook of one point: the probe, plus the command's saturation and pressure-io's clamps
/// and safe state over the window.
struct SimProbe {
    probe: Probe,
    p_min: f64,
    p_max: f64,
    saturated: u64,
    clipped: u64,
    safe: u64,
    pre: (f64, f64, u64),
}

impl CommandHook for SimProbe {
    fn on_command(&mut self, k: u64, cmd: &PressureCommand) -> PressureCommand {
        let s = self.probe.schedule;
        let e = self.probe.inject(k, &cmd.pressures_pa);
        if k < s.start_tick && k + self.probe.baseline_ticks >= s.start_tick {
            let uv: f64 = cmd
                .pressures_pa
                .iter()
                .zip(self.probe.direction())
                .map(|(a, b)| a * b)
                .sum();
            self.pre.0 += uv;
            self.pre.1 += uv * uv;
            self.pre.2 += 1;
        }
        let mut out = *cmd;
        for (o, e) in out.pressures_pa.iter_mut().zip(&e) {
            *o = *e;
        }
        if s.window().contains(&k) {
            if cmd.flags & PressureCommand::FLAG_SATURATED != 0 {
                self.saturated += 1;
            }
            if e.iter().any(|p| *p < self.p_min || *p > self.p_max) {
                self.clipped += 1;
            }
        }
        out
    }

    fn on_applied(&mut self, k: u64, a: &AppliedPressure) {
        let bad = AppliedPressure::FLAG_SAFE_STATE
            | AppliedPressure::FLAG_HELD
            | AppliedPressure::FLAG_STALE_COMMAND;
        if self.probe.schedule.window().contains(&k) && a.flags & bad != 0 {
            self.safe += 1;
        }
    }
}

/// One measured point with the state of the loop during its window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PointMeasurement {
    /// `L(jw)` there.
    pub point: FrequencyPoint,
    /// Fraction of the window's ticks whose command was saturated (the allocation shifted or
    /// clamped it).
    pub saturated_fraction: f64,
    /// Fraction of the window's ticks where `u + d` left the pressure limits.
    pub clipped_fraction: f64,
    /// Fraction of the window's ticks where pressure-io was in its safe state or held.
    pub safe_fraction: f64,
    /// RMS of `u_v` around its mean over the baseline before the injection, Pa (the loop's
    /// own motion: noise, or a limit cycle).
    pub pre_rms_pa: f64,
}

/// Measures one point: a run of `setup` with the injection of nominal frequency `freq_hz`.
pub fn measure_point(
    setup: &LoopSetup,
    freq_hz: f64,
    settings: &SweepSettings,
) -> Result<PointMeasurement> {
    let dt = 1.0 / setup.spec.control.rate_hz;
    let plan0 = TickPlan::new(setup.spec.control.rate_hz, 0.0);
    let start = plan0.preroll + (settings.hold_s / dt).round() as u64;
    let schedule = SineSchedule::new(freq_hz, dt, start, settings);
    let end = schedule.window().end;
    let mut spec = setup.spec.clone();
    spec.scenario.duration_s = (end - plan0.preroll + 2) as f64 * dt;
    let mut hook = SimProbe {
        probe: Probe::new(schedule, &setup.vector, (BASELINE_S / dt).round() as u64),
        p_min: spec.params.arm.p_min_pa,
        p_max: spec.params.arm.p_max_pa,
        saturated: 0,
        clipped: 0,
        safe: 0,
        pre: (0.0, 0.0, 0),
    };
    sim::run_hooked(&spec, false, Some(&mut hook))?;
    let point = hook.probe.point().ok_or_else(|| {
        MarginsError::BadInput(format!(
            "the run ended before the measurement window of {freq_hz} Hz did"
        ))
    })?;
    let n = schedule.window_ticks as f64;
    let (s, sq, m) = hook.pre;
    let m = m.max(1) as f64;
    Ok(PointMeasurement {
        point,
        saturated_fraction: hook.saturated as f64 / n,
        clipped_fraction: hook.clipped as f64 / n,
        safe_fraction: hook.safe as f64 / n,
        pre_rms_pa: (sq / m - (s / m).powi(2)).max(0.0).sqrt(),
    })
}

/// The measured response and margins of one loop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopResult {
    /// The plant.
    pub plant: PlantModel,
    /// The pose (the scenario it ends).
    pub pose: String,
    /// The direction.
    pub direction: Direction,
    /// Its pressure pattern (unit).
    pub vector: [f64; 6],
    /// The points, by frequency.
    pub points: Vec<PointMeasurement>,
    /// The margins.
    pub margins: Margins,
    /// Whether the margins hold the requirement.
    pub pass: bool,
    /// The largest saturated fraction over the points.
    pub max_saturated_fraction: f64,
    /// The largest fraction of ticks beyond the pressure limits or in safe state over the points.
    pub max_clipped_fraction: f64,
    /// The smallest fundamental fraction of `u_v` over the points within 10 dB of |L| = 1
    /// (where the margins are read; 1 without such a point): low means the response there is
    /// buried in the loop's own noise or is not linear.
    pub min_u_fundamental_fraction: f64,
    /// The largest RMS of `u_v` before the injection over the points, Pa.
    pub pre_rms_pa: f64,
}

/// Runs `f` on every job on `threads` threads (at least 1); the results are in job order
/// whatever the thread count.
pub fn parallel_map<J: Sync, R: Send>(
    jobs: &[J],
    threads: usize,
    f: impl Fn(&J) -> R + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let r = f(job);
                    if let Ok(mut o) = out.lock() {
                        o[i] = Some(r);
                    }
                }
            });
        }
    });
    out.into_inner()
        .map(|v| v.into_iter().flatten().collect())
        .unwrap_or_default()
}

/// Measures every loop at every frequency of `settings`, the points run in parallel on
/// `threads` threads (the results do not depend on the count).
pub fn measure_loops(
    loops: &[LoopSetup],
    settings: &SweepSettings,
    threads: usize,
) -> Result<Vec<LoopResult>> {
    for l in loops {
        settings.validate(1.0 / l.spec.control.rate_hz)?;
    }
    let freqs = settings.frequencies();
    let jobs: Vec<(usize, f64)> = (0..loops.len())
        .flat_map(|i| freqs.iter().map(move |f| (i, *f)))
        .collect();
    let results = parallel_map(&jobs, threads, |(i, f)| {
        measure_point(&loops[*i], *f, settings)
    });
    if results.len() != jobs.len() {
        return Err(MarginsError::BadInput(
            "a measurement thread panicked".to_string(),
        ));
    }
    let mut it = results.into_iter();
    let mut out = Vec::with_capacity(loops.len());
    for l in loops {
        let points: Vec<PointMeasurement> =
            it.by_ref().take(freqs.len()).collect::<Result<Vec<_>>>()?;
        let curve: Vec<(f64, Complex<f64>)> = points
            .iter()
            .map(|p| (p.point.freq_hz, p.point.l()))
            .collect();
        let margins = margins(&curve);
        let fold = |f: fn(&PointMeasurement) -> f64, init: f64, g: fn(f64, f64) -> f64| {
            points.iter().map(f).fold(init, g)
        };
        out.push(LoopResult {
            plant: l.plant,
            pose: l.pose.clone(),
            direction: l.direction,
            vector: l.vector,
            pass: margins.pass(),
            margins,
            max_saturated_fraction: fold(|p| p.saturated_fraction, 0.0, f64::max),
            max_clipped_fraction: fold(|p| p.clipped_fraction.max(p.safe_fraction), 0.0, f64::max),
            min_u_fundamental_fraction: points
                .iter()
                .filter(|p| p.point.gain_db.abs() <= 10.0)
                .map(|p| p.point.u_fundamental_fraction)
                .fold(1.0, f64::min),
            pre_rms_pa: fold(|p| p.pre_rms_pa, 0.0, f64::max),
            points,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A discrete-time loop simulated tick by tick, `dt` = 1 ms: the plant
    /// `K z^-N ((1 - a) z^-1 / (1 - a z^-1))^2` (two first-order lags of `tau`, `a = e^-dt/tau`,
    /// a delay of N ticks: the sampled `K e^-sT / (tau s + 1)^2`) under the PI controller
    /// `u = -(kp y + ki dt sum y)`.
    struct SyntheticLoop {
        k: f64,
        a: f64,
        delay: usize,
        kp: f64,
        ki: f64,
        dt: f64,
    }

    impl SyntheticLoop {
        fn example() -> Self {
            let dt = 1e-3;
            Self {
                k: 1.0,
                a: (-dt / 0.05f64).exp(),
                delay: 10,
                kp: 2.0,
                ki: 20.0,
                dt,
            }
        }

        /// The analytic `L(e^{jw dt}) = C P`.
        fn l(&self, f_hz: f64) -> Complex<f64> {
            let zi = Complex::from_polar(1.0, -TAU * f_hz * self.dt);
            let lag = (1.0 - self.a) * zi / (1.0 - self.a * zi);
            let p = self.k * zi.powu(self.delay as u32) * lag * lag;
            let c = self.kp + self.ki * self.dt / (1.0 - zi);
            c * p
        }

        /// Runs the loop with `probe` injecting at the controller's output, to its window's end.
        fn run(&self, probe: &mut Probe) {
            let (mut x1, mut x2, mut integral) = (0.0, 0.0, 0.0);
            let mut line = std::collections::VecDeque::from(vec![0.0; self.delay]);
            for k in 0..probe.schedule.window().end {
                let y = x2;
                integral += y * self.dt;
                let u = -(self.kp * y + self.ki * integral);
                let e = probe.inject(k, &[u])[0];
                line.push_back(e);
                let delayed = line.pop_front().unwrap_or(0.0);
                x2 = self.a * x2 + (1.0 - self.a) * x1;
                x1 = self.a * x1 + (1.0 - self.a) * self.k * delayed;
            }
        }
    }

    /// The root of `g` in `[lo, hi]` by bisection (`g(lo)`, `g(hi)` of opposite signs).
    fn bisect(g: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
        let s = g(lo).signum();
        assert_ne!(s, g(hi).signum(), "no sign change in [{lo}, {hi}]");
        for _ in 0..200 {
            let m = 0.5 * (lo + hi);
            if g(m).signum() == s {
                lo = m;
            } else {
                hi = m;
            }
        }
        0.5 * (lo + hi)
    }

    /// The stepped-sine estimator on a loop whose L is known: every point within 1 % (0.1 dB,
    /// 0.6 deg) of the analytic L, and the margins within 0.5 dB and 2 deg of the analytic
    /// ones, found by bisection on the analytic L (independent of [`margins`]).
    #[test]
    fn stepped_sine_recovers_a_known_loop_and_its_margins() {
        let lp = SyntheticLoop::example();
        let settings = SweepSettings {
            points: 30,
            ..SweepSettings::default()
        };
        let mut curve = Vec::new();
        for f in settings.frequencies() {
            let sched = SineSchedule::new(f, lp.dt, 500, &settings);
            let mut probe = Probe::new(sched, &[1.0], 500);
            lp.run(&mut probe);
            let p = probe.point().expect("the window is complete");
            let exact = lp.l(p.freq_hz);
            let rel = ((p.l() - exact) / exact).norm();
            assert!(rel < 0.01, "{} Hz: {:?} vs {exact}", p.freq_hz, p.l());
            assert!(p.e_fundamental_fraction > 0.99, "{p:?}");
            curve.push((p.freq_hz, p.l()));
        }
        let m = margins(&curve);
        // Analytic: the gain crossover and the phase crossover (unique in range).
        let fc = bisect(|f| lp.l(f).norm() - 1.0, 0.2, 20.0);
        let pm = 180.0 + lp.l(fc).arg().to_degrees();
        let fp = bisect(|f| lp.l(f).im, 4.0, 20.0);
        assert!(lp.l(fp).re < 0.0, "a phase crossover");
        let gm = -20.0 * lp.l(fp).norm().log10();
        assert_eq!(m.phase.len(), 1, "{m:?}");
        assert_eq!(m.gain.len(), 1, "{m:?}");
        let (g, p) = (m.gain[0], m.phase[0]);
        assert!((p.margin - pm).abs() < 2.0, "PM {p:?} vs {pm} at {fc} Hz");
        assert!((g.margin - gm).abs() < 0.5, "GM {g:?} vs {gm} at {fp} Hz");
        assert!((p.freq_hz / fc - 1.0).abs() < 0.05, "{p:?} vs {fc}");
        assert!((g.freq_hz / fp - 1.0).abs() < 0.05, "{g:?} vs {fp}");
        assert!(
            gm > 6.0 && pm > 30.0,
            "the example loop is stable: {gm} dB, {pm} deg"
        );
        assert!(m.pass());
    }

    /// The estimate does not depend on the injection's amplitude (the loop is linear): L at
    /// 2 kPa and 8 kPa agree to 1e-9.
    #[test]
    fn loop_estimate_is_independent_of_the_amplitude() {
        let lp = SyntheticLoop::example();
        let l_at = |a: f64| {
            let s = SweepSettings {
                amplitude_pa: a,
                ..SweepSettings::default()
            };
            let mut probe = Probe::new(SineSchedule::new(3.0, lp.dt, 100, &s), &[1.0], 100);
            lp.run(&mut probe);
            probe.point().expect("complete").l()
        };
        assert!((l_at(2e3) - l_at(8e3)).norm() < 1e-9 * l_at(2e3).norm());
    }

    fn curve(
        l: impl Fn(f64) -> Complex<f64>,
        f0: f64,
        f1: f64,
        n: usize,
    ) -> Vec<(f64, Complex<f64>)> {
        let s = SweepSettings {
            f_min_hz: f0,
            f_max_hz: f1,
            points: n,
            ..SweepSettings::default()
        };
        s.frequencies().into_iter().map(|f| (f, l(f))).collect()
    }

    /// `L(s) = K / (s (s + 1) (s + 2))`: its phase crosses -180 deg at `w = sqrt 2` where
    /// `|L| = K / 6`, so the gain margin is `20 log10(6 / K)` dB; the phase margin
    /// `90 - atan w_c - atan(w_c / 2)` at `|L(w_c)| = 1`.
    #[test]
    fn margins_of_a_third_order_loop_match_the_textbook() {
        let k = 2.0;
        let l = |f: f64| {
            let s = Complex::new(0.0, TAU * f);
            k / (s * (s + 1.0) * (s + 2.0))
        };
        let m = margins(&curve(l, 0.01, 2.0, 200));
        assert_eq!(m.gain.len(), 1, "{m:?}");
        let g = m.gain[0];
        assert!((g.margin - 20.0 * (6.0 / k).log10()).abs() < 0.05, "{g:?}");
        assert!((g.freq_hz - 2f64.sqrt() / TAU).abs() < 1e-3, "{g:?}");
        let wc = bisect(
            |w| w * (w * w + 1.0).sqrt() * (w * w + 4.0).sqrt() - k,
            0.1,
            2.0,
        );
        let pm = 90.0 - wc.atan().to_degrees() - (wc / 2.0).atan().to_degrees();
        assert_eq!(m.phase.len(), 1, "{m:?}");
        assert!(
            (m.phase[0].margin - pm).abs() < 0.2,
            "{:?} vs {pm}",
            m.phase[0]
        );
        assert!((m.phase[0].freq_hz - wc / TAU).abs() < 1e-3);
    }

    /// `L(s) = (w_c / s) e^{-sT}`: gain crossover at `w_c` with PM `90 - w_c T` deg; phase
    /// crossovers where `90 + w T = (2m + 1) 180 deg`, at `w = (4m + 1) pi / (2T)`, each with GM
    /// `20 log10(w / w_c)`; found through the unwrapping of the delay's phase (several turns in
    /// range).
    #[test]
    fn margins_of_a_delayed_integrator_match_the_analytic_ones() {
        let (wc, t) = (TAU * 2.0, 0.05);
        let l = |f: f64| {
            let w = TAU * f;
            Complex::new(0.0, -wc / w) * Complex::from_polar(1.0, -w * t)
        };
        let m = margins(&curve(l, 0.1, 40.0, 400));
        assert_eq!(m.phase.len(), 1, "{m:?}");
        let p = m.phase[0];
        assert!((p.freq_hz - 2.0).abs() < 1e-3, "{p:?}");
        assert!(
            (p.margin - (90.0 - (wc * t).to_degrees())).abs() < 0.1,
            "{p:?}"
        );
        let expected: Vec<f64> = (0..2)
            .map(|m| (4 * m + 1) as f64 * PI / (2.0 * t) / TAU)
            .collect();
        assert_eq!(m.gain.len(), 2, "{m:?}");
        for (g, f) in m.gain.iter().zip(&expected) {
            assert!((g.freq_hz / f - 1.0).abs() < 1e-3, "{g:?} vs {f}");
            assert!(
                (g.margin - 20.0 * (TAU * f / wc).log10()).abs() < 0.01,
                "{g:?}"
            );
        }
        let worst = m.worst_gain().expect("a phase crossover");
        assert!((worst.freq_hz / expected[0] - 1.0).abs() < 1e-3);
        assert!(m.pass(), "{m:?}");
    }

    /// A loop below 0 dB everywhere with less than 180 deg of lag has no crossover: both
    /// margins are absent, not numbers.
    #[test]
    fn no_crossover_gives_no_margin() {
        let l = |f: f64| 0.5 / Complex::new(1.0, TAU * f);
        let m = margins(&curve(l, 0.2, 20.0, 24));
        assert!(m.gain.is_empty() && m.phase.is_empty(), "{m:?}");
        assert_eq!(m.worst_gain(), None);
        assert_eq!(m.worst_phase(), None);
    }

    /// The requirement: a loop with 4 dB of gain margin fails, a loop with 25 deg of phase
    /// margin fails.
    #[test]
    fn small_margins_fail() {
        let gm = Margins {
            gain: vec![Crossover {
                freq_hz: 1.0,
                margin: 4.0,
            }],
            phase: vec![],
        };
        assert!(!gm.pass());
        let pm = Margins {
            gain: vec![],
            phase: vec![
                Crossover {
                    freq_hz: 1.0,
                    margin: 60.0,
                },
                Crossover {
                    freq_hz: 2.0,
                    margin: 25.0,
                },
            ],
        };
        assert!(!pm.pass());
        assert_eq!(pm.worst_phase().map(|c| c.freq_hz), Some(2.0));
    }

    /// The window is a whole number of periods of the adjusted frequency, close to the nominal.
    #[test]
    fn schedule_windows_hold_whole_periods() {
        let s = SweepSettings::default();
        for f in s.frequencies() {
            let sc = SineSchedule::new(f, 1e-3, 0, &s);
            let periods = sc.freq_hz * sc.window_ticks as f64 * 1e-3;
            assert!((periods - sc.cycles as f64).abs() < 1e-9);
            assert!((sc.freq_hz / f - 1.0).abs() < 1e-3, "{f} -> {}", sc.freq_hz);
            assert!(sc.window_ticks as f64 * 1e-3 >= s.measure_min_s - 1e-3);
        }
    }

    /// Threads change nothing: the same results in the same order.
    #[test]
    fn parallel_map_keeps_the_job_order() {
        let jobs: Vec<u64> = (0..50).collect();
        let one = parallel_map(&jobs, 1, |j| j * j);
        let four = parallel_map(&jobs, 4, |j| j * j);
        assert_eq!(one, four);
        assert_eq!(one[7], 49);
    }

    /// Bad settings are refused with the setting named.
    #[test]
    fn bad_settings_are_refused() {
        let ok = SweepSettings::default();
        assert!(ok.validate(1e-3).is_ok());
        let cases = [
            (
                SweepSettings {
                    points: 1,
                    ..ok.clone()
                },
                "points",
            ),
            (
                SweepSettings {
                    amplitude_pa: -1.0,
                    ..ok.clone()
                },
                "amplitude",
            ),
            (
                SweepSettings {
                    amplitude_pa: f64::NAN,
                    ..ok.clone()
                },
                "amplitude",
            ),
            (
                SweepSettings {
                    f_min_hz: 0.0,
                    ..ok.clone()
                },
                "lowest frequency",
            ),
            (
                SweepSettings {
                    f_max_hz: 0.1,
                    ..ok.clone()
                },
                "highest frequency",
            ),
            (
                SweepSettings {
                    f_max_hz: 400.0,
                    ..ok.clone()
                },
                "Nyquist",
            ),
        ];
        for (s, word) in cases {
            let e = s.validate(1e-3).expect_err("refused").to_string();
            assert!(e.contains(word), "{e}");
        }
    }

    /// The default controller at the reach pose with ideal sensing, on the PCC plant, one
    /// direction (x), a few points: the command stays inside its limits and the response is
    /// the linear loop's (most of `e_v` at the injected frequency).
    #[test]
    fn reach_pose_loop_is_measured_without_saturation() {
        let params = Params::default_arm();
        let control = ControlConfig::default_control();
        let reach = Scenario::load_named("reach").expect("reach");
        let setup = LoopSetup::new(
            &params,
            PlantModel::Pcc,
            &reach,
            Direction::X,
            &control,
            &PresetName::default(),
            Sensing::Ideal,
            None,
        )
        .expect("setup");
        let settings = SweepSettings {
            f_min_hz: 0.5,
            f_max_hz: 8.0,
            points: 3,
            measure_min_s: 2.0,
            ..SweepSettings::default()
        };
        let r = measure_loops(std::slice::from_ref(&setup), &settings, 2).expect("measured");
        let r = &r[0];
        assert_eq!(r.points.len(), 3);
        assert_eq!(r.max_clipped_fraction, 0.0, "{r:?}");
        for p in &r.points {
            // Where the loop gain is high the plant input e = d / (1 + L) is small at the
            // injected frequency and the controller's output u = -L e carries it instead.
            assert!(
                p.point
                    .e_fundamental_fraction
                    .max(p.point.u_fundamental_fraction)
                    > 0.5,
                "{p:?}"
            );
            assert!(p.point.gain_db.is_finite());
        }
    }

    /// Issue 14's margins target on an arm that is not the controller's model: the default
    /// controller (its loop shaping included) with the camera, on the Cosserat rod at the
    /// track pose, along y and z, the two loops with the least margins of `softarm margins`
    /// (7.1 dB / 31.5 deg and 11.1 dB / 31.1 deg; before the loop shaping 4.8 dB / 7.7 deg and
    /// 1.9 dB / 7.0 deg): the same sweep as the command's (24 points, 0.2-20 Hz, 10 kPa, 6 s
    /// windows) holds >= 6 dB and >= 30 deg.
    #[test]
    fn the_default_controller_holds_the_margins_on_the_rod() {
        let params = Params::default_arm();
        let control = ControlConfig::default_control();
        let track = Scenario::load_named("track").expect("track");
        let loops: Vec<LoopSetup> = [Direction::Y, Direction::Z]
            .into_iter()
            .map(|d| {
                LoopSetup::new(
                    &params,
                    PlantModel::Cosserat,
                    &track,
                    d,
                    &control,
                    &PresetName::default(),
                    Sensing::Camera,
                    None,
                )
                .expect("setup")
            })
            .collect();
        let r = measure_loops(&loops, &SweepSettings::default(), 2).expect("measured");
        for l in &r {
            assert!(l.pass, "{:?}: {:?}", l.direction, l.margins);
            assert_eq!(l.max_clipped_fraction, 0.0, "{:?}", l.direction);
        }
    }
}
