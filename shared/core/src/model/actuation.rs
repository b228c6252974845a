//! Chamber geometry, the generalised force of the pressures, and pressure allocation within
//! limits (paper eq. 6; shared/docs/model.md, section 2.2).
//!
//! Chamber `j` of a segment has length `l_j = l - r_d (ux cos beta_j + uy sin beta_j)`, i.e.
//! `l_j = B_j . q_i` with rows `B_j = [1, -r_d cos beta_j, -r_d sin beta_j]`. By virtual work the
//! chamber pressures `p_i` of the segment's section give the generalised force
//! `tau_i = A_d B^T p_i`: the paper's driving force and moment of eq. 6 in generalised
//! coordinates.

use nalgebra::{Matrix3, Vector3};

/// The chamber matrix `B` (rows `[1, -r_d cos beta_j, -r_d sin beta_j]`), m per row entry.
pub fn chamber_matrix(chamber_radius_m: f64, beta_rad: [f64; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|j, c| match c {
        0 => 1.0,
        1 => -chamber_radius_m * beta_rad[j].cos(),
        _ => -chamber_radius_m * beta_rad[j].sin(),
    })
}

/// Chamber actuation of one section: `B`, `A_d` and the inverse map from generalised force to
/// pressures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberActuation {
    /// The chamber matrix `B`.
    pub b: Matrix3<f64>,
    /// Effective chamber area `A_d`, m^2.
    pub area_m2: f64,
    /// `(A_d B^T)^-1`, Pa per unit generalised force.
    inverse: Matrix3<f64>,
}

impl ChamberActuation {
    /// Actuation with chambers at `beta_rad`, radius `chamber_radius_m`, area `area_m2`.
    /// Returns `None` if the chambers do not span the cross-section (B singular).
    pub fn new(chamber_radius_m: f64, beta_rad: [f64; 3], area_m2: f64) -> Option<Self> {
        let b = chamber_matrix(chamber_radius_m, beta_rad);
        let inverse = (area_m2 * b.transpose()).try_inverse()?;
        Some(Self {
            b,
            area_m2,
            inverse,
        })
    }

    /// Chamber lengths `l_j = B_j . q_i` of a segment with coordinates `q_i`, m.
    pub fn chamber_lengths(&self, q_i: &Vector3<f64>) -> Vector3<f64> {
        self.b * q_i
    }

    /// Generalised force `tau_i = A_d B^T p_i` of chamber pressures `p_i` (Pa):
    /// `[N, N m/rad, N m/rad]` on `(l, ux, uy)`.
    pub fn generalised_force(&self, p_i: &Vector3<f64>) -> Vector3<f64> {
        self.area_m2 * (self.b.transpose() * p_i)
    }

    /// The pressures `p_i = (A_d B^T)^-1 tau_i` that produce the generalised force `tau_i`
    /// (unconstrained: may be negative).
    pub fn pressures_for(&self, tau_i: &Vector3<f64>) -> Vector3<f64> {
        self.inverse * tau_i
    }
}

/// Outcome of allocating one section's pressures within limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Allocated pressures, each in `[p_min, p_max]`, Pa.
    pub pressures_pa: Vector3<f64>,
    /// Common-mode offset added to all three chambers, Pa (positive: lifted to `p_min`).
    pub common_shift_pa: f64,
    /// True if the request could not be met exactly in its bending part (a chamber was clamped).
    pub clamped: bool,
}

impl Allocation {
    /// True if the allocated pressures differ from the request at all.
    pub fn saturated(&self) -> bool {
        self.clamped || self.common_shift_pa != 0.0
    }
}

/// Allocates requested pressures of one section within `[p_min, p_max]` (shared/docs/model.md,
/// section 2.2).
///
/// The bending part (the differences between chambers) is kept exact and the common mode is
/// shifted: if the lowest chamber is below `p_min`, all three are raised by the smallest common
/// offset that lifts it to `p_min`; if instead the highest is above `p_max`, all three are lowered
/// as far as needed but never below `p_min`. Whatever is still above `p_max` is then clamped.
/// A non-finite request is treated as unsafe and allocated as `p_min` everywhere, clamped.
///
/// ```
/// # use nalgebra::Vector3;
/// # use softarm_core::model::actuation::allocate;
/// let a = allocate(&Vector3::new(-1e4, 2e4, 5e4), 0.0, 1.2e6);
/// assert_eq!(a.pressures_pa, Vector3::new(0.0, 3e4, 6e4));
/// assert_eq!(a.common_shift_pa, 1e4);
/// ```
pub fn allocate(request_pa: &Vector3<f64>, p_min: f64, p_max: f64) -> Allocation {
    assert!(p_min < p_max, "allocation needs p_min < p_max");
    if request_pa.iter().any(|p| !p.is_finite()) {
        return Allocation {
            pressures_pa: Vector3::repeat(p_min),
            common_shift_pa: 0.0,
            clamped: true,
        };
    }
    let lo = request_pa.min();
    let hi = request_pa.max();
    let shift = if lo < p_min {
        p_min - lo
    } else if hi > p_max {
        -(hi - p_max).min(lo - p_min)
    } else {
        0.0
    };
    let shifted = request_pa.add_scalar(shift);
    let clamped = shifted.iter().any(|&p| p > p_max);
    Allocation {
        pressures_pa: shifted.map(|p| p.clamp(p_min, p_max)),
        common_shift_pa: shift,
        clamped,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn default_actuation() -> ChamberActuation {
        let p = crate::config::Params::default_arm();
        ChamberActuation::new(
            p.arm.chamber_radius_m,
            p.arm.beta_rad(),
            p.arm.chamber_area_m2,
        )
        .expect("default chambers span the section")
    }

    /// Virtual work: the power of the pressures on the chamber volumes equals tau . q'.
    #[test]
    fn generalised_force_is_virtual_work_of_pressures() {
        let act = default_actuation();
        let p = Vector3::new(3e5, 1e5, 2e5);
        let q = Vector3::new(0.25, 0.3, -0.2);
        let qd = Vector3::new(0.01, -0.4, 0.7);
        let h = 1e-7;
        let dv = (act.chamber_lengths(&(q + qd * h)) - act.chamber_lengths(&(q - qd * h)))
            * (act.area_m2 / (2.0 * h));
        let power_chambers = p.dot(&dv);
        let power_generalised = act.generalised_force(&p).dot(&qd);
        assert!((power_chambers - power_generalised).abs() < 1e-6 * power_chambers.abs());
    }

    #[test]
    fn pressures_for_inverts_generalised_force() {
        let act = default_actuation();
        let p = Vector3::new(3e5, -1e5, 2e5);
        let back = act.pressures_for(&act.generalised_force(&p));
        assert!((back - p).norm() < 1e-6);
    }

    /// Chamber 1 (on +y) pressurised alone bends the segment toward -y (away from it).
    #[test]
    fn pressurising_a_chamber_pushes_away_from_it() {
        let act = default_actuation();
        let tau = act.generalised_force(&Vector3::new(1e5, 0.0, 0.0));
        assert!(tau[0] > 0.0, "lengthens");
        assert!(tau[2] < 0.0, "drives uy negative: bends toward -y");
        assert!(tau[1].abs() < 1e-9);
    }

    proptest! {
        /// Allocation never leaves [p_min, p_max], and keeps the bending part exact unless it
        /// reports a clamp.
        #[test]
        fn allocation_stays_within_limits(
            a in -3e6..3e6f64, b in -3e6..3e6f64, c in -3e6..3e6f64,
            p_min in 0.0..2e5f64, span in 1e5..2e6f64,
        ) {
            let p_max = p_min + span;
            let req = Vector3::new(a, b, c);
            let out = allocate(&req, p_min, p_max);
            for p in out.pressures_pa.iter() {
                prop_assert!(*p >= p_min && *p <= p_max);
            }
            if !out.clamped {
                let d = out.pressures_pa - req;
                prop_assert!((d.max() - d.min()).abs() < 1e-6, "bending part kept");
            }
            if req.min() >= p_min && req.max() <= p_max {
                prop_assert_eq!(out.pressures_pa, req);
                prop_assert!(!out.saturated());
            }
        }
    }

    #[test]
    fn non_finite_request_goes_to_p_min() {
        let out = allocate(&Vector3::new(f64::NAN, 1e5, 1e5), 0.0, 1.2e6);
        assert_eq!(out.pressures_pa, Vector3::zeros());
        assert!(out.clamped);
    }
}
