//! Known obstacle primitives and their geometry against the arm's backbone spheres
//! (shared/docs/model.md, sections 2.5 and 2.10).
//!
//! The arm is treated as spheres of radius r_s along its backbone; an obstacle is a sphere, a
//! capsule (the set of points within a radius of a segment) or a half-space. Each gives the
//! signed distance of a point to its surface (negative inside), the closest surface point, the
//! outward unit normal (the gradient of the signed distance), and the penetration of a sphere.
//! Positions in the base frame {0}, m.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Normal used where the signed distance has no gradient (a sphere's centre, a capsule's axis):
/// up, against gravity, toward the mount (-z of the base frame). On a capsule's axis its
/// component perpendicular to the axis is used, or +x if the axis is within about 26 degrees
/// of z.
pub const FALLBACK_NORMAL: Vector3<f64> = Vector3::new(0.0, 0.0, -1.0);

/// Distance below which a point counts as on a sphere's centre or a capsule's axis, m.
const AXIS_EPS_M: f64 = 1e-12;

/// Errors of validating an obstacle: a value out of range, named by its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObstacleError {
    /// A value is out of its allowed range.
    #[error("key `{key}` = {value} is out of range: must be {allowed}")]
    OutOfRange {
        /// Key of the obstacle's table, e.g. `radius_m`.
        key: String,
        /// The offending value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, ObstacleError>;

/// A known obstacle (shared/docs/model.md, section 2.5). In a scenario file it is a table tagged
/// `kind = "sphere" | "capsule" | "half_space"` whose keys carry their unit (`centre_m`, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    /// A solid ball.
    Sphere {
        /// Centre, base frame, m (key `centre_m`).
        #[serde(rename = "centre_m")]
        centre: Vector3<f64>,
        /// Radius, m (> 0; key `radius_m`).
        #[serde(rename = "radius_m")]
        radius: f64,
    },
    /// The points within `radius` of the segment from `a` to `b` (a cylinder with hemispherical
    /// caps).
    Capsule {
        /// One end of the axis segment, base frame, m (key `a_m`).
        #[serde(rename = "a_m")]
        a: Vector3<f64>,
        /// The other end of the axis segment, base frame, m (key `b_m`; != `a`).
        #[serde(rename = "b_m")]
        b: Vector3<f64>,
        /// Radius, m (> 0; key `radius_m`).
        #[serde(rename = "radius_m")]
        radius: f64,
    },
    /// The solid half-space on the side of the plane opposite `normal`:
    /// `{x : (x - point) . normal <= 0}`.
    HalfSpace {
        /// A point of the boundary plane, base frame, m (key `point_m`).
        #[serde(rename = "point_m")]
        point: Vector3<f64>,
        /// Outward normal of the boundary plane, pointing out of the solid (any non-zero length;
        /// normalised on use).
        normal: Vector3<f64>,
    },
}

/// The overlap of a sphere with an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penetration {
    /// Penetration depth delta = r - signed distance of the centre, m (> 0).
    pub depth: f64,
    /// Outward unit normal of the obstacle at `surface_point`: the direction that pushes the
    /// sphere out.
    pub normal: Vector3<f64>,
    /// The obstacle surface point closest to the sphere's centre (the contact point X_j1 of
    /// shared/docs/model.md, section 2.5), base frame, m.
    pub surface_point: Vector3<f64>,
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

fn fmt_vec(v: &Vector3<f64>) -> String {
    format!("[{}, {}, {}]", v.x, v.y, v.z)
}

fn out_of_range(key: &str, value: impl std::fmt::Display, allowed: &str) -> ObstacleError {
    ObstacleError::OutOfRange {
        key: key.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// The closest point of the segment `[a, b]` to `p`.
fn closest_on_segment(a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    a + ab * s
}

/// A unit vector perpendicular to `axis` (unit), from [`FALLBACK_NORMAL`].
fn fallback_perpendicular(axis: &Vector3<f64>) -> Vector3<f64> {
    let pick = if axis.dot(&FALLBACK_NORMAL).abs() > 0.9 {
        Vector3::x()
    } else {
        FALLBACK_NORMAL
    };
    (pick - axis * pick.dot(axis))
        .try_normalize(0.0)
        .unwrap_or(Vector3::x())
}

impl Obstacle {
    /// Checks every value: finite coordinates, radius > 0, a capsule's ends at least 1e-9 m
    /// apart, a half-space normal of non-zero length. Errors name the key of the obstacle's
    /// table and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let point = |key: &str, v: &Vector3<f64>| {
            if finite(v) {
                Ok(())
            } else {
                Err(out_of_range(key, fmt_vec(v), "three finite coordinates, m"))
            }
        };
        let radius = |r: f64| {
            if r.is_finite() && r > 0.0 {
                Ok(())
            } else {
                Err(out_of_range("radius_m", r, "a finite number > 0, m"))
            }
        };
        match self {
            Obstacle::Sphere { centre, radius: r } => {
                point("centre_m", centre)?;
                radius(*r)
            }
            Obstacle::Capsule { a, b, radius: r } => {
                point("a_m", a)?;
                point("b_m", b)?;
                if (b - a).norm() < 1e-9 {
                    return Err(out_of_range(
                        "b_m",
                        fmt_vec(b),
                        "a point at least 1e-9 m from a_m (a capsule needs an axis)",
                    ));
                }
                radius(*r)
            }
            Obstacle::HalfSpace { point: x0, normal } => {
                point("point_m", x0)?;
                if !(finite(normal) && normal.norm() > 1e-12) {
                    return Err(out_of_range(
                        "normal",
                        fmt_vec(normal),
                        "a finite vector of non-zero length",
                    ));
                }
                Ok(())
            }
        }
    }

    /// Signed distance of `p` to the obstacle's surface, m: positive outside, negative inside.
    ///
    /// ```text
    /// sphere:     |p - c| - R
    /// capsule:    |p - q(p)| - R,   q(p) the closest point of the axis segment [a, b]
    /// half-space: (p - x0) . n / |n|
    /// ```
    ///
    /// ```
    /// # use nalgebra::Vector3;
    /// # use softarm_core::model::obstacle::Obstacle;
    /// let ball = Obstacle::Sphere { centre: Vector3::zeros(), radius: 0.1 };
    /// assert!((ball.signed_distance(&Vector3::new(0.3, 0.0, 0.0)) - 0.2).abs() < 1e-15);
    /// ```
    pub fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        match self {
            Obstacle::Sphere { centre, radius } => (p - centre).norm() - radius,
            Obstacle::Capsule { a, b, radius } => (p - closest_on_segment(a, b, p)).norm() - radius,
            Obstacle::HalfSpace { point, normal } => (p - point).dot(normal) / normal.norm(),
        }
    }

    /// Outward unit normal at the surface point closest to `p`: the gradient of
    /// [`Obstacle::signed_distance`] wherever it exists. At a sphere's centre it is
    /// [`FALLBACK_NORMAL`]; on a capsule's axis it is the part of [`FALLBACK_NORMAL`]
    /// perpendicular to the axis (see there). Always unit length for a valid obstacle.
    pub fn outward_normal(&self, p: &Vector3<f64>) -> Vector3<f64> {
        match self {
            Obstacle::Sphere { centre, .. } => (p - centre)
                .try_normalize(AXIS_EPS_M)
                .unwrap_or(FALLBACK_NORMAL),
            Obstacle::Capsule { a, b, .. } => {
                let q = closest_on_segment(a, b, p);
                (p - q).try_normalize(AXIS_EPS_M).unwrap_or_else(|| {
                    let axis = (b - a).try_normalize(0.0).unwrap_or(Vector3::z());
                    fallback_perpendicular(&axis)
                })
            }
            Obstacle::HalfSpace { normal, .. } => {
                normal.try_normalize(0.0).unwrap_or(FALLBACK_NORMAL)
            }
        }
    }

    /// The surface point closest to `p`, m: `p - d(p) n(p)` with d the signed distance and n
    /// the outward normal (for a point on a sphere's centre or a capsule's axis, the surface
    /// point along the fallback normal).
    pub fn closest_surface_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        p - self.outward_normal(p) * self.signed_distance(p)
    }

    /// The overlap of a sphere of radius `r` (m) centred at `centre` with the obstacle, or `None`
    /// if they do not overlap (touching counts as no overlap). The arm's backbone spheres have
    /// r = r_s (shared/docs/model.md, sections 2.5 and 2.10); a non-finite input gives `None`.
    ///
    /// ```
    /// # use nalgebra::Vector3;
    /// # use softarm_core::model::obstacle::Obstacle;
    /// let floor = Obstacle::HalfSpace {
    ///     point: Vector3::new(0.0, 0.0, 0.6),
    ///     normal: Vector3::new(0.0, 0.0, -1.0),
    /// };
    /// let pen = floor.sphere_penetration(&Vector3::new(0.1, 0.0, 0.58), 0.05).expect("overlaps");
    /// assert!((pen.depth - 0.03).abs() < 1e-12);
    /// assert_eq!(pen.normal, Vector3::new(0.0, 0.0, -1.0));
    /// assert!((pen.surface_point - Vector3::new(0.1, 0.0, 0.6)).norm() < 1e-12);
    /// assert!(floor.sphere_penetration(&Vector3::new(0.0, 0.0, 0.5), 0.05).is_none());
    /// ```
    pub fn sphere_penetration(&self, centre: &Vector3<f64>, r: f64) -> Option<Penetration> {
        let d = self.signed_distance(centre);
        let depth = r - d;
        if !(depth > 0.0 && depth.is_finite()) {
            return None;
        }
        let normal = self.outward_normal(centre);
        Some(Penetration {
            depth,
            normal,
            surface_point: centre - normal * d,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn sphere() -> Obstacle {
        Obstacle::Sphere {
            centre: v(0.1, -0.2, 0.4),
            radius: 0.05,
        }
    }

    /// The scenario capsule: along y through (x, z) = (-0.16, 0.40).
    fn capsule() -> Obstacle {
        Obstacle::Capsule {
            a: v(-0.16, -0.3, 0.40),
            b: v(-0.16, 0.3, 0.40),
            radius: 0.02,
        }
    }

    fn half_space() -> Obstacle {
        // A tilted wall; solid toward +x.
        Obstacle::HalfSpace {
            point: v(0.2, 0.0, 0.5),
            normal: v(-3.0, 0.0, 4.0),
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn distances_match_hand_values() {
        let s = sphere();
        assert!(close(s.signed_distance(&v(0.1, -0.2, 0.5)), 0.05));
        assert!(close(s.signed_distance(&v(0.1, -0.2, 0.4)), -0.05));
        // 3-4-5 triangle: |(0.03, 0, 0.04)| = 0.05, on the surface.
        assert!(close(s.signed_distance(&v(0.13, -0.2, 0.44)), 0.0));

        let c = capsule();
        // Beside the middle of the axis: distance in the xz plane only.
        assert!(close(c.signed_distance(&v(-0.16, 0.1, 0.50)), 0.08));
        assert!(close(c.signed_distance(&v(-0.13, 0.0, 0.44)), 0.03));
        // Beyond the end b: distance to b.
        assert!(close(c.signed_distance(&v(-0.16, 0.34, 0.43)), 0.03));
        // On the axis: minus the radius.
        assert!(close(c.signed_distance(&v(-0.16, 0.2, 0.40)), -0.02));

        let h = half_space();
        // normal (-0.6, 0, 0.8): (p - x0) = (-0.2, 0, 0.1) -> 0.12 + 0.08 = 0.2.
        assert!(close(h.signed_distance(&v(0.0, 5.0, 0.6)), 0.2));
        assert!(close(
            h.signed_distance(&v(0.2 + 0.6, 0.0, 0.5 - 0.8)),
            -1.0
        ));
    }

    #[test]
    fn normals_at_hand_points() {
        assert_eq!(
            sphere().outward_normal(&v(0.1, -0.2, 0.6)),
            v(0.0, 0.0, 1.0)
        );
        let n = capsule().outward_normal(&v(-0.1, 0.0, 0.40));
        assert!((n - v(1.0, 0.0, 0.0)).norm() < 1e-15);
        let n = half_space().outward_normal(&v(9.0, 9.0, 9.0));
        assert!((n - v(-0.6, 0.0, 0.8)).norm() < 1e-15);
    }

    /// Where the gradient does not exist the documented fallback is used, unit and (on a
    /// capsule's axis) perpendicular to the axis.
    #[test]
    fn fallback_normals_are_unit_and_documented() {
        let s = sphere();
        assert_eq!(s.outward_normal(&v(0.1, -0.2, 0.4)), FALLBACK_NORMAL);
        let c = capsule();
        let n = c.outward_normal(&v(-0.16, 0.1, 0.40));
        assert!(
            (n - FALLBACK_NORMAL).norm() < 1e-15,
            "axis along y: -z is perpendicular"
        );
        let vertical = Obstacle::Capsule {
            a: v(0.0, 0.0, 0.3),
            b: v(0.0, 0.0, 0.6),
            radius: 0.02,
        };
        let n = vertical.outward_normal(&v(0.0, 0.0, 0.4));
        assert!((n - v(1.0, 0.0, 0.0)).norm() < 1e-15, "axis along z: +x");
        let slanted = Obstacle::Capsule {
            a: v(0.0, 0.0, 0.3),
            b: v(0.1, 0.1, 0.35),
            radius: 0.02,
        };
        let p = v(0.05, 0.05, 0.325);
        let n = slanted.outward_normal(&p);
        assert!((n.norm() - 1.0).abs() < 1e-15);
        assert!(n.dot(&v(0.1, 0.1, 0.05)).abs() < 1e-15);
        let q = slanted.closest_surface_point(&p);
        assert!(slanted.signed_distance(&q).abs() < 1e-15);
    }

    #[test]
    fn sphere_penetration_reports_depth_normal_and_contact_point() {
        let c = capsule();
        // The arm's sphere of r_s = 0.05 centred 0.06 m to +x of the axis: overlaps by 0.01.
        let pen = c
            .sphere_penetration(&v(-0.10, 0.05, 0.40), 0.05)
            .expect("overlap");
        assert!(close(pen.depth, 0.01));
        assert!((pen.normal - v(1.0, 0.0, 0.0)).norm() < 1e-15);
        assert!((pen.surface_point - v(-0.14, 0.05, 0.40)).norm() < 1e-15);
        assert!(c.sphere_penetration(&v(-0.08, 0.05, 0.40), 0.05).is_none());
        assert!(c.sphere_penetration(&v(f64::NAN, 0.0, 0.4), 0.05).is_none());
        // Deep inside a sphere: depth r + R - |p - c| and the fallback at the centre.
        let pen = sphere()
            .sphere_penetration(&v(0.1, -0.2, 0.4), 0.05)
            .expect("overlap");
        assert!(close(pen.depth, 0.1));
        assert_eq!(pen.normal, FALLBACK_NORMAL);
    }

    #[test]
    fn validation_names_the_key() {
        let bad = |o: Obstacle| match o.validate() {
            Err(ObstacleError::OutOfRange { key, .. }) => key,
            Ok(()) => panic!("accepted {o:?}"),
        };
        assert_eq!(
            bad(Obstacle::Sphere {
                centre: Vector3::zeros(),
                radius: 0.0
            }),
            "radius_m"
        );
        assert_eq!(
            bad(Obstacle::Capsule {
                a: v(0.0, 0.1, 0.0),
                b: v(0.0, 0.1, 0.0),
                radius: 0.1
            }),
            "b_m"
        );
        assert_eq!(
            bad(Obstacle::HalfSpace {
                point: Vector3::zeros(),
                normal: Vector3::zeros()
            }),
            "normal"
        );
        assert_eq!(
            bad(Obstacle::Sphere {
                centre: v(f64::NAN, 0.0, 0.0),
                radius: 0.1
            }),
            "centre_m"
        );
        for o in [sphere(), capsule(), half_space()] {
            assert_eq!(o.validate(), Ok(()));
        }
    }

    #[test]
    fn parses_tagged_tables_and_refuses_unknown_keys() {
        #[derive(Deserialize)]
        struct File {
            obstacles: Vec<Obstacle>,
        }
        let text = r#"
            [[obstacles]]
            kind = "capsule"
            a_m = [-0.16, -0.3, 0.40]
            b_m = [-0.16, 0.3, 0.40]
            radius_m = 0.02
            [[obstacles]]
            kind = "sphere"
            centre_m = [0.1, -0.2, 0.4]
            radius_m = 0.05
            [[obstacles]]
            kind = "half_space"
            point_m = [0.2, 0.0, 0.5]
            normal = [-3.0, 0.0, 4.0]
        "#;
        let f: File = toml::from_str(text).expect("parses");
        assert_eq!(f.obstacles, vec![capsule(), sphere(), half_space()]);
        let bad = text.replace("radius_m = 0.05", "radius_m = 0.05\nradius = 0.05");
        assert!(toml::from_str::<File>(&bad).is_err());
        let bad = text.replace("\"sphere\"", "\"ball\"");
        let e = toml::from_str::<File>(&bad).err().map(|e| e.to_string());
        assert!(e.is_some_and(|m| m.contains("ball")));
    }

    fn arb_point() -> impl Strategy<Value = Vector3<f64>> {
        (-0.5..0.5f64, -0.5..0.5f64, 0.0..0.9f64).prop_map(|(x, y, z)| v(x, y, z))
    }

    proptest! {
        /// The outward normal is the gradient of the signed distance (central differences),
        /// away from the sphere centre and the capsule axis where the gradient does not exist.
        #[test]
        fn normal_is_gradient_of_signed_distance(p in arb_point()) {
            let h = 1e-6;
            for o in [sphere(), capsule(), half_space()] {
                let medial = match &o {
                    Obstacle::Sphere { centre, .. } => (p - centre).norm(),
                    Obstacle::Capsule { a, b, .. } => (p - closest_on_segment(a, b, &p)).norm(),
                    Obstacle::HalfSpace { .. } => f64::INFINITY,
                };
                prop_assume!(medial > 1e-3);
                let grad = Vector3::from_fn(|i, _| {
                    let e = Vector3::ith(i, h);
                    (o.signed_distance(&(p + e)) - o.signed_distance(&(p - e))) / (2.0 * h)
                });
                let n = o.outward_normal(&p);
                prop_assert!((n.norm() - 1.0).abs() < 1e-12);
                prop_assert!((grad - n).norm() < 1e-6, "{:?}: {:?} vs {:?}", o, grad, n);
            }
        }

        /// The closest surface point is on the surface, |p - x| = |d(p)|, and p lies along the
        /// normal from it.
        #[test]
        fn closest_point_lies_on_the_surface(p in arb_point()) {
            for o in [sphere(), capsule(), half_space()] {
                let x = o.closest_surface_point(&p);
                let d = o.signed_distance(&p);
                prop_assert!(o.signed_distance(&x).abs() < 1e-12);
                prop_assert!(((p - x).norm() - d.abs()).abs() < 1e-12);
                prop_assert!((x + o.outward_normal(&p) * d - p).norm() < 1e-12);
            }
        }

        /// Penetration depth is r minus the signed distance, and present exactly when positive.
        #[test]
        fn penetration_depth_is_radius_minus_distance(p in arb_point(), r in 0.001..0.2f64) {
            for o in [sphere(), capsule(), half_space()] {
                let d = o.signed_distance(&p);
                match o.sphere_penetration(&p, r) {
                    Some(pen) => {
                        prop_assert!(d < r);
                        prop_assert!((pen.depth - (r - d)).abs() < 1e-15);
                        prop_assert!((pen.surface_point - o.closest_surface_point(&p)).norm() < 1e-15);
                    }
                    None => prop_assert!(d >= r),
                }
            }
        }
    }
}
