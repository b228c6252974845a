//! The cameras outside the simulation as nodes: a marker seen by a real source in, marker
//! samples out. The source itself (a UDP socket of a motion-capture system, a V4L device, a
//! recorded log) is the process's; the node numbers and stamps the samples and counts what
//! was not published.
//!
//! - [`ExternalCameraNode`]: a live source (`camera-udp`, `camera-v4l`); every observation
//!   is published at once, stamped with the time it was taken in.
//! - [`ReplayNode`]: the samples of a recorded run (`camera-replay`), at their recorded
//!   timing: per rig state in lockstep, when due in real time (skipping the ones already too
//!   late).

use std::time::Duration;

use crate::msg::{MarkerSample, RigState};
use crate::time::TickPlan;

/// One sighting of the marker by a real camera: what its source hands the node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The camera's own frame number.
    pub frame_seq: u64,
    /// Capture time, `CLOCK_MONOTONIC` ns.
    pub t_capture_ns: u64,
    /// Position in the base frame, m.
    pub position_m: [f64; 3],
    /// Velocity in the base frame, m/s, if the camera measured one.
    pub velocity_m_s: Option<[f64; 3]>,
}

impl Observation {
    /// The sample number `seq` of this sighting, published at `t_ns`.
    fn sample(&self, seq: u64, t_ns: u64) -> MarkerSample {
        let mut m = MarkerSample::new(
            seq,
            t_ns,
            self.frame_seq,
            self.t_capture_ns,
            self.position_m,
        );
        if let Some(v) = self.velocity_m_s {
            m.velocity_m_s = v;
            m.flags |= MarkerSample::FLAG_HAS_VELOCITY;
        }
        m
    }
}

/// A live camera as a node: each observation becomes the next marker sample, stamped with the
/// time the driver took it in; frames in which the source found no marker are counted.
#[derive(Debug, Clone, Default)]
pub struct ExternalCameraNode {
    seq: u64,
    missed: u64,
}

impl ExternalCameraNode {
    /// A node that has published nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The observation `o`, taken in at `now_ns`: the marker sample to publish (numbered in
    /// publish order, from 0).
    ///
    /// ```
    /// # use softarm_core::node::marker_source::{ExternalCameraNode, Observation};
    /// let mut node = ExternalCameraNode::new();
    /// let o = Observation {
    ///     frame_seq: 41,
    ///     t_capture_ns: 900,
    ///     position_m: [0.0, 0.0, 0.56],
    ///     velocity_m_s: None,
    /// };
    /// let m = node.on_observation(&o, 1000);
    /// assert_eq!((m.seq, m.t_ns, m.frame_seq, m.t_capture_ns), (0, 1000, 41, 900));
    /// assert_eq!(node.on_observation(&o, 2000).seq, 1);
    /// ```
    pub fn on_observation(&mut self, o: &Observation, now_ns: u64) -> MarkerSample {
        let m = o.sample(self.seq, now_ns);
        self.seq += 1;
        m
    }

    /// A frame in which the source found no marker: counted, nothing published. True for the
    /// first such frame (for a driver that reports it once).
    pub fn on_missed(&mut self) -> bool {
        self.missed += 1;
        self.missed == 1
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// Frames without a marker so far.
    pub fn missed(&self) -> u64 {
        self.missed
    }
}

/// One recorded marker to replay, its times relative to the recorded run's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    /// Publish time since the recorded run's start, ns.
    pub t_publish_ns: u64,
    /// The sighting; its capture time is since the recorded run's start, ns.
    pub observation: Observation,
}

/// How late a real-time replay may publish a sample, ns: one due longer ago is skipped
/// (counted), as when a replay starts behind its recording.
pub const REPLAY_LATE_LIMIT_NS: u64 = 50_000_000;

/// How early a real-time replay publishes a sample that is nearly due, ns.
pub const REPLAY_EARLY_NS: u64 = 1_000_000;

/// A recorded run's markers as a node, at their recorded timing.
#[derive(Debug, Clone)]
pub struct ReplayNode {
    samples: Vec<Replayed>,
    next: usize,
    seq: u64,
    skipped: u64,
}

impl ReplayNode {
    /// The replay of `samples`, in publish order (sorted here).
    pub fn new(mut samples: Vec<Replayed>) -> Self {
        samples.sort_by_key(|r| r.t_publish_ns);
        Self {
            samples,
            next: 0,
            seq: 0,
            skipped: 0,
        }
    }

    /// Lockstep: the rig state of tick k of `plan`. Returns the samples recorded for that tick
    /// (publish time in (t_(k-1), t_k]), all stamped with the rig state's time and the last
    /// flagged "tick complete", or one "no frame" sample: a lockstep log replayed in lockstep
    /// gives the recorded run's markers exactly.
    pub fn on_rig_tick(&mut self, r: &RigState, plan: &TickPlan) -> Vec<MarkerSample> {
        let t_k = plan.t_ns(plan.tick_of_ns(r.t_ns));
        let first = self.next;
        while self.next < self.samples.len() && self.samples[self.next].t_publish_ns <= t_k {
            self.next += 1;
        }
        if first == self.next {
            let m = MarkerSample::no_frame(self.seq, r.t_ns);
            self.seq += 1;
            return vec![m];
        }
        let last = self.next - 1;
        let mut out = Vec::with_capacity(self.next - first);
        for i in first..self.next {
            let mut m = self.samples[i].observation.sample(self.seq, r.t_ns);
            if i == last {
                m.flags |= MarkerSample::FLAG_TICK_COMPLETE;
            }
            self.seq += 1;
            out.push(m);
        }
        out
    }

    /// Real time, the replay started at `epoch_ns`: the samples due at `now_ns` (recorded
    /// publish time since the recorded start passed since `epoch_ns`, less
    /// [`REPLAY_EARLY_NS`]), stamped `now_ns`, their capture times shifted to this run. Samples
    /// later than [`REPLAY_LATE_LIMIT_NS`] are skipped and counted.
    pub fn on_deadline(&mut self, now_ns: u64, epoch_ns: u64) -> Vec<MarkerSample> {
        let mut out = Vec::new();
        while let Some(s) = self.samples.get(self.next) {
            let due = epoch_ns.saturating_add(s.t_publish_ns);
            if now_ns.saturating_add(REPLAY_EARLY_NS) < due {
                break;
            }
            self.next += 1;
            if now_ns > due.saturating_add(REPLAY_LATE_LIMIT_NS) {
                self.skipped += 1;
                continue;
            }
            let mut o = s.observation;
            o.t_capture_ns = epoch_ns.saturating_add(o.t_capture_ns);
            out.push(o.sample(self.seq, now_ns));
            self.seq += 1;
        }
        out
    }

    /// Real time: how long after `now_ns` the next sample is due (zero if it is), or `None`
    /// when every sample has been replayed.
    pub fn next_wait(&self, now_ns: u64, epoch_ns: u64) -> Option<Duration> {
        let s = self.samples.get(self.next)?;
        let due = epoch_ns.saturating_add(s.t_publish_ns);
        Some(Duration::from_nanos(due.saturating_sub(now_ns)))
    }

    /// Samples to replay in all.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there is nothing to replay.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Samples published so far ("no frame" samples included).
    pub fn published(&self) -> u64 {
        self.seq
    }

    /// Samples skipped as too late so far (real time).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::NO_FRAME;

    const MS: u64 = 1_000_000;

    fn replayed(t_ms: u64, frame_seq: u64) -> Replayed {
        Replayed {
            t_publish_ns: t_ms * MS,
            observation: Observation {
                frame_seq,
                t_capture_ns: t_ms * MS - MS,
                position_m: [0.0, 0.0, 0.56],
                velocity_m_s: (frame_seq == 1).then_some([0.1, 0.0, 0.0]),
            },
        }
    }

    fn rig_at(t_ns: u64) -> RigState {
        RigState {
            t_ns,
            ..RigState::default()
        }
    }

    /// Lockstep: each tick gets the samples recorded in (t_(k-1), t_k], the last one
    /// completing the tick, or one "no frame" sample; sequence numbers run over both.
    #[test]
    fn lockstep_replay_gives_each_tick_its_recorded_samples() {
        let plan = TickPlan::new(1000.0, 0.01);
        let mut node = ReplayNode::new(vec![replayed(3, 1), replayed(2, 0), replayed(3, 2)]);
        let mut per_tick = Vec::new();
        for k in 0..5 {
            per_tick.push(node.on_rig_tick(&rig_at(plan.t_ns(k)), &plan));
        }
        let frames: Vec<Vec<u64>> = per_tick
            .iter()
            .map(|t| t.iter().map(|m| m.frame_seq).collect())
            .collect();
        assert_eq!(
            frames,
            [
                vec![NO_FRAME],
                vec![NO_FRAME],
                vec![0],
                vec![1, 2],
                vec![NO_FRAME]
            ]
        );
        let seqs: Vec<u64> = per_tick.iter().flatten().map(|m| m.seq).collect();
        assert_eq!(seqs, [0, 1, 2, 3, 4, 5]);
        for tick in &per_tick {
            let complete: Vec<bool> = tick.iter().map(MarkerSample::completes_tick).collect();
            assert_eq!(complete.last(), Some(&true));
            assert!(complete[..complete.len() - 1].iter().all(|c| !c));
        }
        let with_velocity = &per_tick[3][0];
        assert_ne!(with_velocity.flags & MarkerSample::FLAG_HAS_VELOCITY, 0);
        assert_eq!(with_velocity.velocity_m_s, [0.1, 0.0, 0.0]);
        assert_eq!(with_velocity.t_ns, plan.t_ns(3));
    }

    /// Real time: a sample is published once due (1 ms early at most), stamped with the time
    /// and its capture time moved to this run; one more than 50 ms late is skipped, counted.
    #[test]
    fn realtime_replay_publishes_when_due_and_skips_the_late() {
        let epoch = 1_000 * MS;
        let mut node = ReplayNode::new(vec![replayed(10, 0), replayed(100, 1), replayed(200, 2)]);
        assert_eq!(
            node.next_wait(epoch, epoch),
            Some(Duration::from_millis(10))
        );
        assert!(node.on_deadline(epoch + 8 * MS, epoch).is_empty());
        let first = node.on_deadline(epoch + 9 * MS, epoch);
        assert_eq!(first.len(), 1);
        assert_eq!(
            (first[0].seq, first[0].t_ns, first[0].t_capture_ns),
            (0, epoch + 9 * MS, epoch + 9 * MS)
        );
        // 151 ms after the second one was due: it is skipped, the third is not due yet.
        assert!(node.on_deadline(epoch + 151 * MS, epoch).is_empty());
        assert_eq!(node.skipped(), 1);
        let third = node.on_deadline(epoch + 230 * MS, epoch);
        assert_eq!((third.len(), third[0].frame_seq, third[0].seq), (1, 2, 1));
        assert_eq!(node.next_wait(epoch + 230 * MS, epoch), None);
        assert_eq!(node.published(), 2);
    }

    #[test]
    fn missed_frames_are_counted_and_reported_once() {
        let mut node = ExternalCameraNode::new();
        assert!(node.on_missed());
        assert!(!node.on_missed());
        assert_eq!((node.missed(), node.published()), (2, 0));
    }
}
