//! Conversions between the stages' nalgebra types and the fixed-layout payloads of
//! [`crate::msg`], at the edge of each node. Every conversion copies `f64` values
//! unchanged, so a value survives a trip through shared memory bit for bit.

use nalgebra::{DVector, Vector3};

use super::{NodeError, Result};
use crate::camera::Frame;
use crate::control::controller::TipState;
use crate::control::feedforward::{ContactState, Setpoint as StageSetpoint};
use crate::msg::{
    CHAMBERS, CONTROLLER_COORDS, MarkerSample, PLANT_COORDS, RigState, Setpoint, StateEstimate,
};
use crate::plant::PlantState;
use crate::time::Clock;

fn arr3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn fixed<const N: usize>(v: &[f64], what: &str) -> Result<[f64; N]> {
    <[f64; N]>::try_from(v).map_err(|_| NodeError::Layout {
        what: what.to_string(),
        len: v.len(),
        holds: N,
    })
}

/// The rig's truth of `state` as the `RigState` sample `seq` stamped `t_ns`.
pub fn rig_state(
    seq: u64,
    t_ns: u64,
    state: &PlantState,
    commanded_pa: &[f64],
    lockstep: bool,
) -> Result<RigState> {
    let mut flags = if lockstep { RigState::FLAG_LOCKSTEP } else { 0 };
    if state.contact_force_n.norm() > 0.0 {
        flags |= RigState::FLAG_CONTACT;
    }
    Ok(RigState {
        seq,
        t_ns,
        tip_position_m: arr3(&state.tip_m),
        tip_velocity_m_s: arr3(&state.tip_velocity_m_s),
        q: fixed::<PLANT_COORDS>(state.q.as_slice(), "the plant configuration")?,
        chamber_pa: fixed::<CHAMBERS>(&state.chamber_pa, "the chamber pressures")?,
        commanded_pa: fixed::<CHAMBERS>(commanded_pa, "the commanded pressures")?,
        contact_force_n: arr3(&state.contact_force_n),
        flags,
        _pad: [0; 4],
    })
}

/// A camera frame as the marker sample `seq` published at `t_ns`.
pub fn marker(seq: u64, t_ns: u64, frame: &Frame, clock: &Clock) -> MarkerSample {
    let mut m = MarkerSample::new(
        seq,
        t_ns,
        frame.seq,
        clock.ns(frame.t_capture),
        arr3(&frame.position),
    );
    if let Some(v) = frame.velocity {
        m.velocity_m_s = arr3(&v);
        m.flags |= MarkerSample::FLAG_HAS_VELOCITY;
    }
    m
}

/// The feedforward's setpoint as the sample `seq` published at `t_ns`, for the tick at
/// `t_setpoint_ns`.
pub fn setpoint(seq: u64, t_ns: u64, t_setpoint_ns: u64, sp: &StageSetpoint) -> Result<Setpoint> {
    let (contact, contact_segment, contact_point_m) = match &sp.contact {
        Some(c) => (
            Setpoint::CONTACT,
            u32::try_from(c.segment).unwrap_or(u32::MAX),
            arr3(&c.point_m),
        ),
        None => (Setpoint::CONTACT_NONE, 0, [0.0; 3]),
    };
    let mut flags = 0;
    if sp.bound_active {
        flags |= Setpoint::FLAG_BOUND_ACTIVE;
    }
    if sp.unreachable {
        flags |= Setpoint::FLAG_UNREACHABLE;
    }
    Ok(Setpoint {
        seq,
        t_ns,
        t_setpoint_ns,
        x_d_m: arr3(&sp.position_m),
        xd_d_m_s: arr3(&sp.velocity_m_s),
        xdd_d_m_s2: arr3(&sp.acceleration_m_s2),
        q_ff: fixed::<CONTROLLER_COORDS>(sp.q_ff.as_slice(), "q_ff")?,
        p_ff_pa: fixed::<CHAMBERS>(sp.p_ff_pa.as_slice(), "p_ff")?,
        contact_point_m,
        residual_m: sp.residual_m,
        contact,
        contact_segment,
        flags,
        _pad: [0; 4],
    })
}

/// A received setpoint as the controller's stage type (the contact's arc fraction and normal
/// force are not on the wire; the controller does not use them).
pub fn stage_setpoint(sp: &Setpoint, clock: &Clock) -> StageSetpoint {
    StageSetpoint {
        t_s: clock.secs(sp.t_setpoint_ns),
        position_m: Vector3::from(sp.x_d_m),
        velocity_m_s: Vector3::from(sp.xd_d_m_s),
        acceleration_m_s2: Vector3::from(sp.xdd_d_m_s2),
        q_ff: DVector::from_column_slice(&sp.q_ff),
        p_ff_pa: DVector::from_column_slice(&sp.p_ff_pa),
        contact: sp.in_contact().then(|| ContactState {
            segment: sp.contact_segment as usize,
            fraction: 0.0,
            point_m: Vector3::from(sp.contact_point_m),
            normal_force_n: 0.0,
        }),
        residual_m: sp.residual_m,
        bound_active: sp.flags & Setpoint::FLAG_BOUND_ACTIVE != 0,
        unreachable: sp.flags & Setpoint::FLAG_UNREACHABLE != 0,
    }
}

/// The tip estimate carried by a state sample, valid at its `t_state_ns`.
pub fn tip_state(s: &StateEstimate, clock: &Clock) -> TipState {
    TipState {
        t_s: clock.secs(s.t_state_ns),
        position_m: Vector3::from(s.tip_position_m),
        velocity_m_s: Vector3::from(s.tip_velocity_m_s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::TickPlan;

    /// Lockstep times survive the trip through ns stamps exactly: `k * dt` in, `k * dt` out.
    #[test]
    fn lockstep_tick_times_round_trip_bit_for_bit() {
        let plan = TickPlan::new(1000.0, 4.0);
        let clock = Clock::Lockstep(plan);
        for k in (0..=plan.last_tick).step_by(7) {
            let t = k as f64 * (1.0 / 1000.0);
            assert_eq!(clock.secs(clock.ns(t)).to_bits(), t.to_bits(), "tick {k}");
        }
        assert_eq!(plan.preroll, 3000);
        assert_eq!(plan.last_tick, 7000);
    }

    #[test]
    fn setpoint_round_trips_through_the_payload() {
        let clock = Clock::Lockstep(TickPlan::new(1000.0, 1.0));
        let sp = StageSetpoint {
            t_s: 0.002,
            position_m: Vector3::new(0.1, 0.2, 0.5),
            velocity_m_s: Vector3::new(1e-3, 0.0, -2e-3),
            acceleration_m_s2: Vector3::new(0.0, 3.0, 0.0),
            q_ff: DVector::from_column_slice(&[0.23, 0.1, -0.1, 0.22, 0.0, 0.3]),
            p_ff_pa: DVector::from_column_slice(&[1e5, 2e5, 3e5, 4e5, 5e5, 6e5]),
            contact: None,
            residual_m: 1e-9,
            bound_active: true,
            unreachable: false,
        };
        let msg = setpoint(2, 0, clock.ns(sp.t_s), &sp).expect("fits");
        assert_eq!(stage_setpoint(&msg, &clock), sp);
    }
}
