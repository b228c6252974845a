//! softarm: model, control and estimation of a two-section, six-chamber hydraulic soft arm.
//!
//! The library behind every softarm process: the piecewise-constant-curvature model of the
//! paper "Sliding Mode Control with Feedforward Compensation for a Soft Manipulator That
//! Considers Environment Contact Constraints" as fixed by `MODEL.md` (see `docs/model.md`), the
//! simulated plant, and (in later modules) the estimator, feedforward and sliding mode
//! controller. Every stage is a plain struct with a `step`: inputs and time in, outputs out.

pub mod config;
pub mod model;
pub mod msg;
pub mod services;
pub mod telemetry;
