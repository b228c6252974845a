//! softarm: the shared-memory pipeline of a two-section, six-chamber hydraulic soft arm.
//!
//! The library behind every softarm process, in two crates. The pure core, `softarm-core`
//! (`shared/core`), holds the model of the paper "Sliding Mode Control with Feedforward
//! Compensation for a Soft Manipulator That Considers Environment Contact Constraints" as
//! implemented here (see `shared/docs/model.md`): kinematics, statics, dynamics and contact
//! ([`model`]), the simulated plant ([`plant`]) with its pressure actuator ([`actuator`]) and
//! camera ([`camera`]), the estimator ([`estimate`]), the feedforward and the sliding mode
//! controller ([`control`]), trajectories and scenarios, the pipeline's samples ([`msg`]) and
//! its nodes ([`node`]). Every stage of the pipeline is a node: messages and time in, messages
//! out; the processes and the in-process simulation ([`sim`]) run the same nodes. This crate
//! re-exports every module of the core, so `softarm::control::Controller` and the like resolve
//! here too.
//!
//! This crate (`shared/io`) adds what touches the operating system: the shared-memory
//! services ([`services`], [`topics`]), the plumbing of the processes and the driver that runs
//! a node over iceoryx2 ([`pipeline`]), the process's clock ([`clock`]), logging and span traces ([`telemetry`]), the
//! recordings ([`record`]) and the adapters of the real rig ([`rig`]).

pub use softarm_core::{
    actuator, camera, config, control, estimate, goal, identify, margins, model, msg, node, plant,
    scenario, sim, time, trajectory,
};

pub mod clock;
pub mod pipeline;
pub mod record;
pub mod rig;
pub mod services;
pub mod telemetry;
pub mod topics;
