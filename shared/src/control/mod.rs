//! Control stages: the sliding mode controller (and, as they land, the feedforward).

pub mod smc;
