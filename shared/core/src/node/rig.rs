//! The simulated rig as a node: the plant stepped under the applied pressures, its truth
//! published as rig states. In lockstep it is the clock of the run: the driver publishes the
//! state of tick k and steps only when the applied pressures of tick k have come.

use super::{Result, convert};
use crate::msg::{AppliedPressure, RigState};
use crate::plant::{Plant, PlantState};

/// The rig node (see the module docs).
#[derive(Debug)]
pub struct RigNode {
    plant: Box<dyn Plant>,
    state: PlantState,
    /// The pressures the next step holds: the latest written ones (the start pressures before
    /// the first).
    pressures_pa: Vec<f64>,
    dt_s: f64,
    lockstep: bool,
    seq: u64,
}

impl RigNode {
    /// The rig of `plant` (at its start), stepping `dt_s` at a time.
    pub fn new(mut plant: Box<dyn Plant>, dt_s: f64, lockstep: bool) -> Self {
        let state = plant.state();
        let pressures_pa = plant.commanded_pa().to_vec();
        Self {
            plant,
            state,
            pressures_pa,
            dt_s,
            lockstep,
            seq: 0,
        }
    }

    /// The plant's truth now, as the next rig state sample stamped `t_ns`.
    pub fn sample(&mut self, t_ns: u64) -> Result<RigState> {
        let r = convert::rig_state(
            self.seq,
            t_ns,
            &self.state,
            self.plant.commanded_pa(),
            self.lockstep,
        )?;
        self.seq += 1;
        Ok(r)
    }

    /// Takes the pressures written by pressure-io (a sample that wrote nothing leaves the
    /// pressures as they are).
    pub fn on_applied(&mut self, a: &AppliedPressure) {
        if a.was_written() {
            self.pressures_pa.copy_from_slice(&a.pressures_pa);
        }
    }

    /// Steps the plant `dt_s` under the latest pressures.
    pub fn step(&mut self) -> Result<()> {
        self.state = self.plant.step(&self.pressures_pa, self.dt_s)?;
        Ok(())
    }

    /// The plant's state now.
    pub fn state(&self) -> &PlantState {
        &self.state
    }
}
