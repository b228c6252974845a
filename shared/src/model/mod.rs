//! The arm's model: kinematics, actuation, statics, dynamics and contact (MODEL.md sections 2-6).

pub mod actuation;
pub mod kinematics;
pub mod obstacle;
