//! The simulated tip camera: frames at a fixed rate, Gaussian noise, a transport delay and
//! dropped frames (shared/docs/model.md, section 2.10; paper 4.2: a camera tracks one marker at the
//! tip and sends its position and velocity).
//!
//! Timing. Frame `k` belongs to the capture instant `k / rate_hz`. [`Camera::observe`] is called
//! at every simulation step with the true tip; the first call at or after an instant (within
//! [`TIME_TOLERANCE_S`], so that a simulation clock summed from steps does not miss an instant
//! by rounding) captures the frame, with the true state and time `t` of that call: the frame's
//! `t_capture` is the time its data belongs to, at most one simulation step after the instant.
//! If several instants passed since the previous call (a simulation step longer than the frame
//! period), one frame is captured, numbered by the latest instant: the sequence numbers skip
//! the missed ones. A frame is delivered at exactly `t_delivered = t_capture + delay_s`: it is
//! returned by the first [`Camera::deliver`] call with `t >= t_delivered`.
//!
//! Noise and loss. Each axis gets independent Gaussian noise of standard deviation `noise_m`.
//! A captured frame is lost in transport with probability `drop_probability`; its sequence
//! number is not reused, so a consumer sees the loss as a gap. A non-finite true tip (the
//! marker is not visible) captures nothing. All randomness comes from a `ChaCha8Rng` seeded at
//! construction, and every capture draws the same numbers whatever happens to the frame: the
//! same seed and the same calls give the same frames.
//!
//! Velocity. The paper's camera also sends a velocity. This one, by default
//! ([`VelocityMode::FiniteDifference`]), sends the backward difference of its own noisy
//! positions, `(z_k - z_(k-1)) / (t_k - t_(k-1))`, flagged by
//! [`Frame::velocity_is_finite_difference`]: that is all a camera can measure, it is noisy
//! (about `sqrt(2) noise_m rate_hz`, 85 mm/s at the defaults) and correlated with the position
//! noise of this frame and the previous one, so it carries no information beyond the
//! positions and a filter should not fuse it as an independent measurement. It is `None` for
//! the first frame and when the previous instant captured nothing. For studies of an
//! independent velocity sensor, [`VelocityMode::Measured`] adds Gaussian noise to the true
//! velocity instead; [`VelocityMode::None`] sends no velocity.
//!
//! ```
//! # use nalgebra::Vector3;
//! # use softarm_core::{camera::Camera, config::Params};
//! let mut camera = Camera::new(&Params::default_arm().camera, 7).expect("a valid camera");
//! let (dt, tip) = (0.0005, Vector3::new(0.0, 0.0, 0.56));
//! let mut frames = Vec::new();
//! for k in 0..2000 {
//!     let t = k as f64 * dt; // 1 s
//!     camera.observe(t, tip, Vector3::zeros());
//!     frames.extend(camera.deliver_all(t));
//! }
//! // 120 frames captured in 1 s; the last one is still in transport for 8 ms.
//! assert_eq!(frames.len(), 119);
//! assert_eq!(camera.deliver_all(1.0 + 0.008).count(), 1);
//! assert!((frames[0].t_delivered - frames[0].t_capture - 0.008).abs() < 1e-12);
//! ```

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{CameraParams, RangeResult};

/// Tolerance of the camera's time comparisons, s: an instant or a delivery time counts as
/// reached when `t` is within this of it.
pub const TIME_TOLERANCE_S: f64 = 1e-9;

/// Frames held in transport beyond those the delay requires before the oldest is discarded
/// (if [`Camera::deliver`] is not called); each discarded frame is counted in
/// [`CameraStats::overflowed`].
const SPARE_IN_FLIGHT: usize = 1024;

/// What a frame's velocity is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocityMode {
    /// No velocity is sent.
    None,
    /// Backward finite difference of consecutive noisy positions (the default; see module docs).
    FiniteDifference,
    /// The true velocity plus independent Gaussian noise of this standard deviation per axis,
    /// m/s: a hypothetical velocity sensor.
    Measured {
        /// Standard deviation of the velocity noise per axis, m/s.
        noise_m_per_s: f64,
    },
}

/// One delivered camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Number of the capture instant `seq / rate_hz`; dropped frames leave gaps.
    pub seq: u64,
    /// Time of the true state the frame shows, s.
    pub t_capture: f64,
    /// Time the frame reaches the consumer, `t_capture + delay`, s.
    pub t_delivered: f64,
    /// Measured (noisy) tip position in the base frame {0}, m.
    pub position: Vector3<f64>,
    /// Tip velocity in {0}, m/s, if the camera sends one (see [`VelocityMode`]).
    pub velocity: Option<Vector3<f64>>,
    /// True if `velocity` is a finite difference of the noisy positions (not an independent
    /// measurement).
    pub velocity_is_finite_difference: bool,
}

/// Counters of what the camera did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraStats {
    /// Frames captured (including those dropped afterwards).
    pub captured: u64,
    /// Captured frames lost in transport (the drop probability).
    pub dropped: u64,
    /// Capture instants at which the true tip was not finite: no frame.
    pub lost: u64,
    /// Frames discarded because too many were in transport (deliver not called).
    pub overflowed: u64,
}

/// The last captured frame, for the finite-difference velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Previous {
    seq: u64,
    t: f64,
    position: Vector3<f64>,
}

/// The simulated camera (see module docs).
#[derive(Debug, Clone)]
pub struct Camera {
    /// Frame rate, Hz.
    rate_hz: f64,
    /// Position noise per axis, m.
    noise_m: f64,
    /// Transport delay, s.
    delay_s: f64,
    /// Probability of losing a captured frame.
    drop_probability: f64,
    /// Injected transport faults.
    faults: crate::config::CameraFaults,
    velocity_mode: VelocityMode,
    rng: ChaCha8Rng,
    /// Index of the first capture instant not yet taken.
    next_instant: u64,
    previous: Option<Previous>,
    in_flight: VecDeque<Frame>,
    capacity: usize,
    stats: CameraStats,
}

impl Camera {
    /// A camera with the rate, noise, delay and drop probability of `params`, its randomness
    /// seeded by `seed`, sending finite-difference velocities.
    ///
    /// `params` must pass [`CameraParams::validate`] (the ranges of the `[camera]` table, the
    /// same check as the file loader's), else the error names the key.
    pub fn new(params: &CameraParams, seed: u64) -> RangeResult<Self> {
        params.validate()?;
        // Frames in transport at once: delay * rate, plus one being captured.
        let needed = (params.delay_s * params.rate_hz).ceil() as usize + 1;
        Ok(Self {
            rate_hz: params.rate_hz,
            noise_m: params.noise_m,
            delay_s: params.delay_s,
            drop_probability: params.drop_probability,
            faults: params.faults.clone(),
            velocity_mode: VelocityMode::FiniteDifference,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_instant: 0,
            previous: None,
            in_flight: VecDeque::with_capacity(needed),
            capacity: needed + SPARE_IN_FLIGHT,
            stats: CameraStats::default(),
        })
    }

    /// The same camera sending velocities of the given kind.
    ///
    /// Panics if a [`VelocityMode::Measured`] noise is negative or not finite.
    pub fn with_velocity_mode(mut self, mode: VelocityMode) -> Self {
        if let VelocityMode::Measured { noise_m_per_s } = mode {
            assert!(
                noise_m_per_s.is_finite() && noise_m_per_s >= 0.0,
                "velocity noise must be finite and >= 0, got {noise_m_per_s}"
            );
        }
        self.velocity_mode = mode;
        self
    }

    /// Shows the camera the true tip position (m) and velocity (m/s) in {0} at simulation time
    /// `t` (s); captures a frame if a capture instant has been reached since the last capture.
    /// Call it at every simulation step. A non-finite or negative `t` is ignored.
    pub fn observe(&mut self, t: f64, true_tip: Vector3<f64>, true_tip_velocity: Vector3<f64>) {
        if !t.is_finite() || t < 0.0 {
            return;
        }
        // Latest instant reached; the cast saturates for absurd times, it cannot wrap.
        let latest = ((t + TIME_TOLERANCE_S) * self.rate_hz).floor();
        if latest < self.next_instant as f64 {
            return;
        }
        let seq = latest as u64;
        self.next_instant = seq.saturating_add(1);

        // Draw the same numbers for every capture, whatever becomes of the frame.
        let position_noise = self.gaussian(self.noise_m);
        let velocity_noise = match self.velocity_mode {
            VelocityMode::Measured { noise_m_per_s } => self.gaussian(noise_m_per_s),
            _ => Vector3::zeros(),
        };
        let dropped = self.rng.random_bool(self.drop_probability);

        if !true_tip.iter().all(|x| x.is_finite()) {
            self.stats.lost += 1;
            self.previous = None;
            return;
        }
        let position = true_tip + position_noise;
        let velocity = match self.velocity_mode {
            VelocityMode::None => None,
            VelocityMode::FiniteDifference => self
                .previous
                .filter(|p| p.seq + 1 == seq && t > p.t)
                .map(|p| (position - p.position) / (t - p.t)),
            VelocityMode::Measured { .. } => true_tip_velocity
                .iter()
                .all(|x| x.is_finite())
                .then(|| true_tip_velocity + velocity_noise),
        };
        self.previous = Some(Previous { seq, t, position });
        self.stats.captured += 1;
        if dropped || self.faults.lost_frames.contains(&seq) {
            self.stats.dropped += 1;
            return;
        }
        let late_s = if self.faults.late_frames.contains(&seq) {
            self.faults.late_by_s
        } else {
            0.0
        };
        if self.in_flight.len() >= self.capacity {
            self.in_flight.pop_front();
            self.stats.overflowed += 1;
        }
        self.in_flight.push_back(Frame {
            seq,
            t_capture: t,
            t_delivered: t + self.delay_s + late_s,
            position,
            velocity,
            velocity_is_finite_difference: matches!(
                self.velocity_mode,
                VelocityMode::FiniteDifference
            ) && velocity.is_some(),
        });
    }

    /// The oldest frame in transport whose delivery time is `<= t` (s), if any. Call it until it
    /// returns `None`, or use [`Camera::deliver_all`].
    pub fn deliver(&mut self, t: f64) -> Option<Frame> {
        let due = self
            .in_flight
            .front()
            .is_some_and(|f| f.t_delivered <= t + TIME_TOLERANCE_S);
        if due {
            self.in_flight.pop_front()
        } else {
            None
        }
    }

    /// The delivery time of the oldest frame in transport (s), if any: when a consumer woken
    /// by a clock should look next.
    pub fn next_delivery_time(&self) -> Option<f64> {
        self.in_flight.front().map(|f| f.t_delivered)
    }

    /// The next capture instant not yet taken, s: the first [`Camera::observe`] at or after it
    /// captures a frame.
    pub fn next_capture_time(&self) -> f64 {
        self.next_instant as f64 / self.rate_hz
    }

    /// Every frame whose delivery time is `<= t` (s), oldest first.
    pub fn deliver_all(&mut self, t: f64) -> impl Iterator<Item = Frame> + '_ {
        std::iter::from_fn(move || self.deliver(t))
    }

    /// What the camera has done so far.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// Frame rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// Transport delay, s.
    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }

    /// Independent zero-mean Gaussian noise of standard deviation `sigma` on each axis.
    fn gaussian(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| sigma * self.rng.sample::<f64, _>(StandardNormal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(noise_m: f64, drop_probability: f64) -> CameraParams {
        CameraParams {
            noise_m,
            drop_probability,
            ..crate::config::Params::default_arm().camera
        }
    }

    /// The camera's ranges are one: the parameter file's loader and the constructor give the
    /// same answer for every value. They once differed: a 0.5 Hz rate, a delay of 2 s or a
    /// drop probability of 0.995 built a camera that no parameter file could name, and a
    /// late-frame delay of 5 s was never checked by the constructor.
    #[test]
    fn constructor_and_file_loader_accept_the_same_camera_parameters() {
        use std::path::Path;
        let base = crate::config::DEFAULT_ARM_TOML;
        for (line, value, key) in [
            ("rate_hz = 120.0", "rate_hz = 0.5", Some("camera.rate_hz")),
            ("rate_hz = 120.0", "rate_hz = 10000.0", None),
            ("delay_s = 0.008", "delay_s = 2.0", Some("camera.delay_s")),
            ("delay_s = 0.008", "delay_s = 1.0", None),
            (
                "drop_probability = 0.0",
                "drop_probability = 0.995",
                Some("camera.drop_probability"),
            ),
            ("drop_probability = 0.0", "drop_probability = 0.99", None),
            (
                "noise_m = 0.5e-3",
                "noise_m = -1e-3",
                Some("camera.noise_m"),
            ),
            (
                "drop_probability = 0.0",
                "drop_probability = 0.0\n[camera.faults]\nlate_frames = [3]\nlate_by_s = 5.0",
                Some("camera.faults.late_by_s"),
            ),
        ] {
            assert!(base.contains(line), "fixture `{line}`");
            let text = base.replacen(line, value, 1);
            let loaded = crate::config::Params::from_toml_str(&text, Path::new("t.toml"));
            // The same table, parsed without the loader's validation, to the constructor.
            let table: crate::config::Params = toml::from_str(&text).expect("parses");
            let built = Camera::new(&table.camera, 1);
            match key {
                Some(key) => {
                    let file = loaded.expect_err(value).to_string();
                    let ctor = built.expect_err(value);
                    assert!(file.contains("t.toml") && file.contains(key), "{file}");
                    assert_eq!(ctor.key, key, "{value}");
                    assert!(file.ends_with(&ctor.to_string()), "{file} / {ctor}");
                }
                None => {
                    assert!(loaded.is_ok(), "{value}: {loaded:?}");
                    assert!(built.is_ok(), "{value}");
                }
            }
        }
    }

    fn tip_at(t: f64) -> Vector3<f64> {
        Vector3::new(0.1 * t, -0.05 * t, 0.56 + 0.02 * t)
    }

    const VELOCITY: Vector3<f64> = Vector3::new(0.1, -0.05, 0.02);

    /// Runs the camera at simulation step `dt` over `[0, duration)`, delivering at every step.
    fn run(camera: &mut Camera, dt: f64, duration: f64) -> Vec<Frame> {
        let mut frames = Vec::new();
        let steps = (duration / dt).ceil() as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            camera.observe(t, tip_at(t), VELOCITY);
            frames.extend(camera.deliver_all(t));
        }
        frames
    }

    /// Captures `n` frames at exactly the capture instants with a fixed true tip, delivering
    /// them all.
    fn frames_at_instants(camera: &mut Camera, n: u64, tip: Vector3<f64>) -> Vec<Frame> {
        let mut frames = Vec::new();
        for k in 0..n {
            let t = k as f64 / camera.rate_hz();
            camera.observe(t, tip, Vector3::zeros());
            frames.extend(camera.deliver_all(t + camera.delay_s()));
        }
        frames
    }

    #[test]
    fn frame_count_over_one_second_equals_rate() {
        for dt in [0.0005, 0.0007, 0.001, 1.0 / 120.0] {
            let mut camera = Camera::new(&params(0.5e-3, 0.0), 1).expect("a valid camera");
            let frames = run(&mut camera, dt, 1.2);
            let in_first_second: Vec<_> = frames.iter().filter(|f| f.t_capture < 1.0).collect();
            assert_eq!(in_first_second.len(), 120, "dt {dt}");
            for (k, f) in in_first_second.iter().enumerate() {
                assert_eq!(f.seq, k as u64);
                // Captured at the first step at or after the instant.
                let instant = k as f64 / 120.0;
                assert!(f.t_capture >= instant - TIME_TOLERANCE_S, "dt {dt} k {k}");
                assert!(f.t_capture < instant + dt, "dt {dt} k {k}");
            }
        }
    }

    #[test]
    fn slow_simulation_captures_one_frame_per_step_and_skips_numbers() {
        let mut camera = Camera::new(&params(0.0, 0.0), 1).expect("a valid camera");
        let frames = run(&mut camera, 0.02, 0.2); // 50 Hz steps, 120 Hz camera
        assert_eq!(frames.iter().filter(|f| f.t_capture < 0.1).count(), 5);
        let seqs: Vec<_> = frames.iter().map(|f| f.seq).collect();
        assert_eq!(seqs[..4], [0, 2, 4, 7]);
    }

    #[test]
    fn delay_is_exact() {
        let dt = 0.0005;
        let mut camera = Camera::new(&params(0.5e-3, 0.0), 2).expect("a valid camera");
        let mut delivered = 0;
        for k in 0..4000 {
            let t = k as f64 * dt;
            camera.observe(t, tip_at(t), VELOCITY);
            for f in camera.deliver_all(t) {
                assert_eq!(f.t_delivered, f.t_capture + 0.008);
                // Delivered at the first step at or after its delivery time.
                assert!(f.t_delivered <= t + TIME_TOLERANCE_S);
                assert!(f.t_delivered > t - dt);
                delivered += 1;
            }
        }
        assert!(delivered >= 239);
        // Not before its time.
        let mut camera = Camera::new(&params(0.5e-3, 0.0), 2).expect("a valid camera");
        camera.observe(0.0, tip_at(0.0), VELOCITY);
        assert_eq!(camera.deliver(0.008 - 1e-6), None);
        assert!(camera.deliver(0.008).is_some());
    }

    /// What a clock-driven consumer needs: the next capture instant after each capture, and
    /// the delivery time of the oldest frame in transport, which `deliver` honours exactly.
    #[test]
    fn next_times_tell_when_to_look() {
        let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-12);
        let mut camera = Camera::new(&params(0.0, 0.0), 4).expect("a valid camera");
        assert_eq!(camera.next_capture_time(), 0.0);
        assert_eq!(camera.next_delivery_time(), None);
        camera.observe(0.0004, tip_at(0.0), VELOCITY);
        assert_eq!(camera.next_capture_time(), 1.0 / 120.0);
        assert!(close(camera.next_delivery_time(), 0.0084));
        // Observed again before the next instant: nothing changes.
        camera.observe(0.005, tip_at(0.005), VELOCITY);
        assert!(close(camera.next_delivery_time(), 0.0084));
        camera.observe(1.0 / 120.0 + 0.0002, tip_at(0.01), VELOCITY);
        assert_eq!(camera.next_capture_time(), 2.0 / 120.0);
        let t = camera.next_delivery_time().expect("in transport");
        assert!(camera.deliver(t - 1e-6).is_none());
        assert_eq!(camera.deliver(t).map(|f| f.seq), Some(0));
        assert!(close(camera.next_delivery_time(), 1.0 / 120.0 + 0.0082));
    }

    #[test]
    fn noise_has_the_requested_standard_deviation() {
        let n = 10_000;
        let sigma = 0.5e-3;
        let tip = Vector3::new(0.1, 0.0, 0.5);
        let mut camera = Camera::new(&params(sigma, 0.0), 3).expect("a valid camera");
        let frames = frames_at_instants(&mut camera, n, tip);
        assert_eq!(frames.len(), n as usize);
        for axis in 0..3 {
            let e: Vec<f64> = frames
                .iter()
                .map(|f| f.position[axis] - tip[axis])
                .collect();
            let mean = e.iter().sum::<f64>() / n as f64;
            let std = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            // Standard errors: sigma / sqrt(n) for the mean, sigma / sqrt(2n) for the std.
            assert!(
                mean.abs() < 4.0 * sigma / (n as f64).sqrt(),
                "axis {axis}: {mean}"
            );
            assert!(
                (std - sigma).abs() < 4.0 * sigma / (2.0 * n as f64).sqrt(),
                "axis {axis}: {std}"
            );
        }
    }

    #[test]
    fn same_seed_gives_same_frames() {
        let p = params(0.5e-3, 0.1);
        let a = run(
            &mut Camera::new(&p, 42).expect("a valid camera"),
            0.0005,
            2.0,
        );
        let b = run(
            &mut Camera::new(&p, 42).expect("a valid camera"),
            0.0005,
            2.0,
        );
        let c = run(
            &mut Camera::new(&p, 43).expect("a valid camera"),
            0.0005,
            2.0,
        );
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn drops_happen_at_the_requested_rate_and_leave_sequence_gaps() {
        let n = 10_000;
        let p_drop = 0.2;
        let mut camera = Camera::new(&params(0.5e-3, p_drop), 4).expect("a valid camera");
        let frames = frames_at_instants(&mut camera, n, Vector3::zeros());
        let stats = camera.stats();
        assert_eq!(stats.captured, n);
        assert_eq!(stats.dropped + frames.len() as u64, n);
        let rate = stats.dropped as f64 / n as f64;
        let bound = 4.0 * (p_drop * (1.0 - p_drop) / n as f64).sqrt();
        assert!((rate - p_drop).abs() < bound, "drop rate {rate}");
        let gaps: u64 = frames.windows(2).map(|w| w[1].seq - w[0].seq - 1).sum();
        assert_eq!(gaps + frames[0].seq, stats.dropped);
    }

    #[test]
    fn finite_difference_velocity_of_a_noiseless_track_is_the_velocity() {
        let mut camera = Camera::new(&params(0.0, 0.3), 5).expect("a valid camera");
        let frames = run(&mut camera, 0.0005, 1.0);
        assert_eq!(frames[0].seq, 0);
        assert_eq!(frames[0].velocity, None);
        assert!(!frames[0].velocity_is_finite_difference);
        for f in &frames[1..] {
            // The previous instant was captured (a transport drop does not matter).
            let v = f
                .velocity
                .expect("finite difference after a captured frame");
            assert!(f.velocity_is_finite_difference);
            assert!((v - VELOCITY).norm() < 1e-9, "{v:?}");
        }
    }

    #[test]
    fn velocity_modes() {
        let p = params(0.5e-3, 0.0);
        let mut none = Camera::new(&p, 6)
            .expect("a valid camera")
            .with_velocity_mode(VelocityMode::None);
        assert!(
            run(&mut none, 0.0005, 0.1)
                .iter()
                .all(|f| f.velocity.is_none())
        );
        let mode = VelocityMode::Measured {
            noise_m_per_s: 0.01,
        };
        let mut measured = Camera::new(&p, 6)
            .expect("a valid camera")
            .with_velocity_mode(mode);
        let frames = run(&mut measured, 0.0005, 1.0);
        for f in &frames {
            let v = f.velocity.expect("measured velocity");
            assert!(!f.velocity_is_finite_difference);
            assert!((v - VELOCITY).norm() < 0.06);
        }
    }

    #[test]
    fn invisible_marker_gives_no_frame_and_no_velocity_across_the_gap() {
        let mut camera = Camera::new(&params(0.5e-3, 0.0), 7).expect("a valid camera");
        let nan = Vector3::new(f64::NAN, 0.0, 0.5);
        let mut frames = Vec::new();
        for k in 0..12u32 {
            let t = f64::from(k) / 120.0;
            let tip = if k == 5 { nan } else { tip_at(t) };
            camera.observe(t, tip, Vector3::repeat(f64::INFINITY));
            camera.observe(f64::NAN, tip, VELOCITY);
            frames.extend(camera.deliver_all(t + 0.008));
        }
        assert_eq!(camera.stats().lost, 1);
        assert_eq!(frames.len(), 11);
        assert!(
            frames
                .iter()
                .all(|f| f.position.iter().all(|x| x.is_finite()))
        );
        let after_gap = frames.iter().find(|f| f.seq == 6).expect("frame 6");
        assert_eq!(after_gap.velocity, None);
        assert!(
            frames
                .iter()
                .find(|f| f.seq == 7)
                .and_then(|f| f.velocity)
                .is_some()
        );
    }

    #[test]
    fn undelivered_frames_are_bounded_and_counted() {
        let mut camera = Camera::new(&params(0.5e-3, 0.0), 8).expect("a valid camera");
        for k in 0..3000u32 {
            camera.observe(f64::from(k) / 120.0, Vector3::zeros(), Vector3::zeros());
        }
        let held = camera.deliver_all(1.0e9).count() as u64;
        assert_eq!(held + camera.stats().overflowed, 3000);
        assert!(held < 3000);
    }
}
