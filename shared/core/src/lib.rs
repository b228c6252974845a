//! softarm-core: model, control and estimation of a two-section, six-chamber hydraulic soft arm,
//! with no IPC, no clock and no OS plumbing.
//!
//! The pure part of softarm: the piecewise-constant-curvature model of the paper "Sliding Mode
//! Control with Feedforward Compensation for a Soft Manipulator That Considers Environment
//! Contact Constraints" as implemented here (see `shared/docs/model.md`): kinematics, statics,
//! dynamics and contact ([`model`]), the simulated plants ([`plant`]) with their pressure
//! actuator ([`actuator`]) and camera ([`camera`]), the estimator ([`estimate`]), the
//! feedforward and the sliding mode controller ([`control`]), trajectories, goals and
//! scenarios, the parameters ([`config`]), the identification of the statics ([`identify`]),
//! the stability margins ([`margins`]), the time math of a run ([`time`]) and the samples the
//! stages exchange ([`msg`]).
//!
//! Every stage of the pipeline is a node ([`node`]): messages and time in, messages out, no
//! port, no clock, no file. The in-process simulation ([`sim`]) wires the nodes through
//! in-memory queues; the io crate `softarm` runs the same nodes as processes over iceoryx2 and
//! re-exports every module of this crate. This crate's dependency tree holds no iceoryx2 (only
//! its building blocks for the samples' `ZeroCopySend`), no clap (unless its feature `clap` is
//! on), no nix and no tracing-subscriber.

pub mod actuator;
pub mod camera;
pub mod config;
pub mod control;
pub mod estimate;
pub mod goal;
pub mod identify;
pub mod margins;
pub mod model;
pub mod msg;
pub mod node;
pub mod plant;
pub mod scenario;
pub mod sim;
pub mod time;
pub mod trajectory;
