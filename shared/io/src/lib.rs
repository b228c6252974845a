//! softarm: model, control and estimation of a two-section, six-chamber hydraulic soft arm.
//!
//! The library behind every softarm process: the piecewise-constant-curvature model of the
//! paper "Sliding Mode Control with Feedforward Compensation for a Soft Manipulator That
//! Considers Environment Contact Constraints" as implemented here (see `shared/docs/model.md`):
//! kinematics, statics, dynamics and contact ([`model`]), the simulated plant ([`plant`]) with
//! its pressure actuator ([`actuator`]) and camera ([`camera`]), the estimator ([`estimate`]),
//! the feedforward and the sliding mode controller ([`control`]), trajectories and scenarios,
//! the shared-memory pipeline's samples ([`msg`]) and services ([`services`]), and the
//! plumbing of its processes ([`pipeline`]).
//! Every stage of the pipeline is a node ([`node`]): messages and time in, messages out; the
//! processes and the in-process simulation ([`sim`]) run the same nodes.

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
pub mod pipeline;
pub mod plant;
pub mod record;
pub mod rig;
pub mod scenario;
pub mod services;
pub mod sim;
pub mod telemetry;
pub mod time;
pub mod topics;
pub mod trajectory;
