//! The arm's model: kinematics, actuation, statics, dynamics and contact (shared/docs/model.md,
//! section 2).

pub mod actuation;
pub mod arm;
pub mod contact;
pub mod dynamics;
pub mod kinematics;
pub mod obstacle;
pub mod statics;
