//! The pipeline's stages as nodes: messages and the current time in, messages out.
//!
//! Each node owns everything its stage decides: the math, the input guard, the watchdog, the
//! flags, the sequence numbers and the safe state. It holds no port, no clock and no file:
//! whoever drives it passes the time (`now_ns`, a lockstep tick time or `CLOCK_MONOTONIC`)
//! and moves the samples. Two drivers run the same nodes:
//!
//! - the processes, over iceoryx2, in lockstep or real time
//!   (`softarm::pipeline::driver`, in the io crate);
//! - the in-process simulation ([`crate::sim::run`]), through in-memory queues in simulated
//!   time, in the lockstep order.
//!
//! So a lost or late camera frame plays out the same in both: the estimator's frame watchdog,
//! the smc's state watchdog and pressure-io's command watchdog and safe pressures run in the
//! simulation too.
//!
//! | node | in | out |
//! |---|---|---|
//! | [`RigNode`] | `AppliedPressure` | `RigState` (the plant's truth; the lockstep clock) |
//! | [`CameraNode`] | `RigState` | `MarkerSample` |
//! | [`ExternalCameraNode`] | an [`Observation`] of a real camera | `MarkerSample` |
//! | [`ReplayNode`] | `RigState` (lockstep) or the time | `MarkerSample` (a recorded run's) |
//! | [`EstimatorNode`] | `MarkerSample` | `StateEstimate` |
//! | [`FeedforwardNode`] | the tick | `Setpoint` |
//! | [`SmcNode`] | `StateEstimate`, `Setpoint` | `PressureCommand` |
//! | [`PressureIoNode`] | `PressureCommand` | `AppliedPressure` (through its [`Valves`]) |

pub mod camera;
pub mod convert;
pub mod estimator;
pub mod feedforward;
pub mod marker_source;
pub mod pressure_io;
pub mod rig;
pub mod smc;
pub mod start;
pub mod watchdog;

pub use camera::CameraNode;
pub use estimator::EstimatorNode;
pub use feedforward::FeedforwardNode;
pub use marker_source::{ExternalCameraNode, Observation, ReplayNode};
pub use pressure_io::{PressureIoNode, SafePressure, SimValves, ValveReport, Valves};
pub use rig::RigNode;
pub use smc::SmcNode;

/// Errors of a node.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// A stage produced a vector that does not fit its fixed-size payload.
    #[error("{what} has {len} values, the payload holds {holds}")]
    Layout {
        /// What was converted.
        what: String,
        /// Its length.
        len: usize,
        /// The payload's length.
        holds: usize,
    },
    /// The plant diverged.
    #[error(transparent)]
    Plant(#[from] crate::plant::PlantError),
    /// The controller settings are unusable (an unknown preset).
    #[error(transparent)]
    Control(#[from] crate::control::ControlError),
    /// A parameter is out of its range.
    #[error(transparent)]
    Range(#[from] crate::config::RangeError),
}

/// Result alias of the nodes.
pub type Result<T> = std::result::Result<T, NodeError>;

/// The "no frame" sentinel through the chain: what a client reads in `frame_seq` of a sample
/// with no camera frame behind it (`msg::NO_FRAME`, never 0, which is a real frame's number).
#[cfg(test)]
mod sentinel_tests {
    use nalgebra::Vector3;

    use super::estimator::DEFAULT_FRAME_TIMEOUT;
    use super::*;
    use crate::config::Params;
    use crate::control::ControlConfig;
    use crate::control::controller::TipState;
    use crate::msg::{MarkerSample, NO_FRAME, PressureCommand};
    use crate::time::{Clock, TickPlan};

    const MS: u64 = 1_000_000;

    /// The lockstep "no frame" marker, the estimates before the first accepted frame and the
    /// smc's safe command carry `NO_FRAME`; the estimate fusing frame 0 carries 0.
    #[test]
    fn samples_without_a_frame_carry_the_no_frame_sentinel() {
        assert_eq!(NO_FRAME, u64::MAX);
        let none = MarkerSample::no_frame(0, 0);
        assert_eq!(none.frame_seq, NO_FRAME);
        let clock = Clock::Lockstep(TickPlan::new(1000.0, 1.0));
        let start = TipState {
            t_s: 0.0,
            position_m: Vector3::new(0.0, 0.0, 0.56),
            velocity_m_s: Vector3::zeros(),
        };
        let mut est = EstimatorNode::new(
            &Params::default_arm(),
            &ControlConfig::default_control(),
            start,
            DEFAULT_FRAME_TIMEOUT,
            clock,
        );
        let before = est.on_marker(&none, 0).expect("one estimate per tick");
        assert!(before.is_stale());
        assert_eq!(before.frame_seq, NO_FRAME);
        assert_eq!(
            (
                before.t_capture_ns,
                before.t_camera_publish_ns,
                before.t_estimator_receive_ns
            ),
            (0, 0, 0),
            "no frame, no frame stamps"
        );
        let mut frame0 = MarkerSample::new(1, 10 * MS, 0, 2 * MS, [0.0, 0.0, 0.56]);
        frame0.flags |= MarkerSample::FLAG_TICK_COMPLETE;
        let after = est.on_marker(&frame0, 10 * MS).expect("estimate");
        assert_eq!(after.frame_seq, 0, "frame 0 is a real frame");
        let safe = smc::safe_command(0, 20 * MS, None);
        assert_ne!(safe.flags & PressureCommand::FLAG_SAFE, 0);
        assert_eq!(safe.frame_seq, NO_FRAME);
    }
}
