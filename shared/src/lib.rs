//! softarm: model, control and estimation of a two-section, six-chamber hydraulic soft arm.
//!
//! The library behind every softarm process: the piecewise-constant-curvature model of the
//! paper "Sliding Mode Control with Feedforward Compensation for a Soft Manipulator That
//! Considers Environment Contact Constraints" as fixed by `MODEL.md` (see `docs/model.md`), the
//! simulated rig's pressure actuator ([`actuator`]) and camera ([`camera`]), the tip estimator
//! ([`estimate`]), and (in later modules) the simulated plant, feedforward and sliding mode
//! controller. Every stage is a plain struct with a `step`: inputs and time in, outputs out.

pub mod actuator;
pub mod camera;
pub mod config;
pub mod estimate;
pub mod model;
