//! The simulated camera as a node: the rig's truth in, marker samples out
//! ([`crate::camera::Camera`]: frame rate, noise, transport delay, drops, injected faults).

use std::time::Duration;

use nalgebra::Vector3;

use super::convert;
use crate::camera::{Camera, CameraStats};
use crate::config::{CameraParams, RangeResult};
use crate::msg::{MarkerSample, RigState};
use crate::time::Clock;

/// How long a real-time driver waits at least while no frame is in transport: the rig's step
/// (a frame's truth is the first rig state at or after its instant, up to one step later);
/// also the pace at which it looks while no rig state arrives.
pub const MIN_WAIT: Duration = Duration::from_millis(1);

/// The camera node: observes rig states, publishes the frames whose delivery time has come.
#[derive(Debug, Clone)]
pub struct CameraNode {
    camera: Camera,
    clock: Clock,
    seq: u64,
}

impl CameraNode {
    /// The camera of `params` seeded by `seed`, on `clock`; an error names a parameter out of
    /// its range ([`CameraParams::validate`]).
    pub fn new(params: &CameraParams, seed: u64, clock: Clock) -> RangeResult<Self> {
        Ok(Self {
            camera: Camera::new(params, seed)?,
            clock,
            seq: 0,
        })
    }

    /// Lockstep: the rig state of one tick. Observes the tip at the tick's time and returns
    /// exactly the samples of the tick: every frame delivered by then, the last flagged
    /// "tick complete", or one "no frame" sample (also tick complete). All stamped with the
    /// tick's time.
    pub fn on_rig_tick(&mut self, r: &RigState) -> Vec<MarkerSample> {
        let t = self.clock.secs(r.t_ns);
        self.observe(r, t);
        let frames: Vec<_> = self.camera.deliver_all(t).collect();
        if frames.is_empty() {
            let m = MarkerSample::no_frame(self.seq, r.t_ns);
            self.seq += 1;
            return vec![m];
        }
        let n = frames.len();
        let mut out = Vec::with_capacity(n);
        for (i, frame) in frames.iter().enumerate() {
            let mut m = convert::marker(self.seq, r.t_ns, frame, &self.clock);
            if i + 1 == n {
                m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
            }
            self.seq += 1;
            out.push(m);
        }
        out
    }

    /// Real time: shows the camera a rig state at its own time stamp (a capture instant
    /// reached since takes the truth of the first rig state at or after it).
    pub fn on_rig(&mut self, r: &RigState) {
        let t = self.clock.secs(r.t_ns);
        self.observe(r, t);
    }

    fn observe(&mut self, r: &RigState, t: f64) {
        self.camera.observe(
            t,
            Vector3::from(r.tip_position_m),
            Vector3::from(r.tip_velocity_m_s),
        );
    }

    /// Real time: the frames whose delivery time is at or before `now_ns`, stamped `now_ns`.
    pub fn on_deadline(&mut self, now_ns: u64) -> Vec<MarkerSample> {
        let frames: Vec<_> = self.camera.deliver_all(self.clock.secs(now_ns)).collect();
        frames
            .iter()
            .map(|frame| {
                let m = convert::marker(self.seq, now_ns, frame, &self.clock);
                self.seq += 1;
                m
            })
            .collect()
    }

    /// Real time: how long after `now_ns` the next frame is due: the oldest frame in
    /// transport when it is due (at least 10 us), else the next capture's delivery (at least
    /// [`MIN_WAIT`], looking again a rig step later while that capture's rig state has not
    /// come).
    pub fn next_wait(&self, now_ns: u64) -> Duration {
        let now_s = self.clock.secs(now_ns);
        let left = |due_s: f64| Duration::try_from_secs_f64(due_s - now_s).unwrap_or_default();
        match self.camera.next_delivery_time() {
            Some(due_s) => left(due_s).max(Duration::from_micros(10)),
            None => left(self.camera.next_capture_time() + self.camera.delay_s()).max(MIN_WAIT),
        }
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// What the camera has done so far.
    pub fn stats(&self) -> CameraStats {
        self.camera.stats()
    }
}
