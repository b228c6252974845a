//! The pipeline's stages as nodes: messages and the current time in, messages out.
//!
//! Each node owns everything its stage decides: the math, the input guard, the watchdog, the
//! flags, the sequence numbers and the safe state. It holds no port, no clock and no file:
//! whoever drives it passes the time (`now_ns`, a lockstep tick time or `CLOCK_MONOTONIC`)
//! and moves the samples. Two drivers run the same nodes:
//!
//! - the processes, over iceoryx2, in lockstep or real time
//!   ([`crate::pipeline::driver`]);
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
//! | [`EstimatorNode`] | `MarkerSample` | `StateEstimate` |
//! | [`FeedforwardNode`] | the tick | `Setpoint` |
//! | [`SmcNode`] | `StateEstimate`, `Setpoint` | `PressureCommand` |
//! | [`PressureIoNode`] | `PressureCommand` | `AppliedPressure` (through its [`Valves`]) |

pub mod camera;
pub mod convert;
pub mod estimator;
pub mod feedforward;
pub mod pressure_io;
pub mod rig;
pub mod smc;
pub mod start;
pub mod watchdog;

pub use camera::CameraNode;
pub use estimator::EstimatorNode;
pub use feedforward::FeedforwardNode;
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
}

/// Result alias of the nodes.
pub type Result<T> = std::result::Result<T, NodeError>;
