//! Desired tip trajectories X_d(t) with their first two time derivatives (shared/docs/scenarios.md,
//! `[trajectory]`).
//!
//! A trajectory starts at a point at t = 0 s and runs through a sequence of [`Segment`]s: a
//! straight [`Segment::Move`] to a waypoint, a [`Segment::Hold`] in place, and a
//! [`Segment::Circle`]. Every segment is timed by the quintic (minimum-jerk) profile
//!
//! ```text
//! s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,   tau = (t - t_0) / T in [0, 1]
//! ```
//!
//! whose first and second derivatives vanish at both ends, so a segment starts and ends at rest
//! and the whole trajectory has continuous position, velocity and acceleration, across joins
//! included. A circle is timed the same way: its *angle* follows the quintic, so its tip speed
//! is zero at both ends and peaks at 15/8 of the mean at mid-turn (the alternative, constant speed
//! with blends, is not used). Before t = 0 the trajectory holds its start point and after its
//! end it holds its end point. Positions in the base frame {0} (z down along gravity), m; times,
//! s; velocities, m/s; accelerations, m/s^2.

use std::f64::consts::TAU;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Largest gap, m, allowed between the end of one segment and the first point of a following
/// [`Segment::Circle`] (whose first point is fixed by its centre, radius and start angle).
pub const JOIN_TOLERANCE_M: f64 = 1e-9;

/// Errors of building a trajectory: an invalid value, named by its key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A value is out of its allowed range, or a circle does not start where the trajectory is.
    #[error("key `{key}` = {value} is out of range: must be {allowed}")]
    OutOfRange {
        /// Key relative to the trajectory, e.g. `segments[2].radius_m`.
        key: String,
        /// The offending value, printed.
        value: String,
        /// The allowed range, in words.
        allowed: String,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, TrajectoryError>;

fn out_of_range(
    key: String,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> TrajectoryError {
    TrajectoryError::OutOfRange {
        key,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

fn fmt_vec(v: &Vector3<f64>) -> String {
    format!("[{}, {}, {}]", v.x, v.y, v.z)
}

/// One piece of a trajectory, as written in a scenario file (`kind = "move" | "hold" |
/// "circle"`). Every segment starts where the previous one ends and takes `duration_s` > 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// A straight line to `to_m` with quintic timing: `X = (1 - s) X_0 + s to_m`.
    Move {
        /// Waypoint reached at the end, base frame, m.
        to_m: Vector3<f64>,
        /// Duration T of the move, s (> 0).
        duration_s: f64,
    },
    /// Stay at the current point.
    Hold {
        /// Duration of the hold, s (> 0).
        duration_s: f64,
    },
    /// An arc of a circle with quintic timing of its angle.
    Circle(Circle),
}

impl Segment {
    /// Duration of the segment, s.
    pub fn duration_s(&self) -> f64 {
        match self {
            Segment::Move { duration_s, .. } | Segment::Hold { duration_s } => *duration_s,
            Segment::Circle(c) => c.duration_s,
        }
    }

    /// Whether the segment moves the tip (a move or a circle, not a hold).
    pub fn moves(&self) -> bool {
        !matches!(self, Segment::Hold { .. })
    }
}

/// A circle segment: `X = c + r (cos(phi) u + sin(phi) v)`, with the in-plane axes
///
/// ```text
/// u = normalise(d - (d . n) n),   v = n x u,    n = normal / |normal|,  d = zero_direction
/// phi(t) = phi_0 + 2 pi turns s(tau)
/// ```
///
/// so `(u, v, n)` is right-handed and positive `turns` run counter-clockwise as seen from the
/// side `normal` points to (right-handed about `normal`). The segment must start where the
/// trajectory is: its first point `c + r (cos(phi_0) u + sin(phi_0) v)` must lie within
/// [`JOIN_TOLERANCE_M`] of the previous segment's end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Circle {
    /// Centre c, base frame, m.
    pub centre_m: Vector3<f64>,
    /// Radius r, m (> 0).
    pub radius_m: f64,
    /// Normal n of the circle's plane (any non-zero length); sets the sense of rotation.
    pub normal: Vector3<f64>,
    /// Direction d of angle 0, projected into the plane (need not be unit or in the plane; must
    /// not be parallel to `normal`). Default: the base x axis, or the base y axis if
    /// `|n . x| > 0.9` (the normal within about 26 degrees of x).
    #[serde(default)]
    pub zero_direction: Option<Vector3<f64>>,
    /// Start angle phi_0 from `u` toward `v`, degrees (default 0).
    #[serde(default)]
    pub start_angle_deg: f64,
    /// Number of turns, positive right-handed about `normal`, negative the other way; need not
    /// be whole (a fraction gives an arc).
    pub turns: f64,
    /// Duration T, s (> 0).
    pub duration_s: f64,
}

impl Circle {
    /// The orthonormal in-plane axes `(u, v)` of the circle, or `None` if `normal` is zero or
    /// `zero_direction` is parallel to it.
    pub fn axes(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let n = self.normal.try_normalize(1e-12)?;
        let d = self.zero_direction.unwrap_or_else(|| {
            if n.x.abs() > 0.9 {
                Vector3::y()
            } else {
                Vector3::x()
            }
        });
        let u = (d - n * d.dot(&n)).try_normalize(1e-9 * d.norm().max(f64::MIN_POSITIVE))?;
        Some((u, n.cross(&u)))
    }

    /// The point of the circle at angle `phi_rad` from `u` toward `v`, m.
    pub fn point_at(&self, phi_rad: f64) -> Option<Vector3<f64>> {
        let (u, v) = self.axes()?;
        Some(self.centre_m + (u * phi_rad.cos() + v * phi_rad.sin()) * self.radius_m)
    }
}

/// The desired tip state at one time: X_d, X_d', X_d'' in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    /// Desired position X_d, m.
    pub position: Vector3<f64>,
    /// Desired velocity X_d', m/s.
    pub velocity: Vector3<f64>,
    /// Desired acceleration X_d'', m/s^2.
    pub acceleration: Vector3<f64>,
}

impl TrajectorySample {
    /// At rest at `position`.
    pub fn at_rest(position: Vector3<f64>) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
        }
    }
}

/// The quintic timing law and its derivatives: `(s, ds/dt, d2s/dt2)` at `tau` in [0, 1] of a
/// segment of duration `duration_s`.
///
/// ```
/// # use softarm_core::trajectory::quintic;
/// assert_eq!(quintic(0.0, 2.0), (0.0, 0.0, 0.0));
/// assert_eq!(quintic(1.0, 2.0), (1.0, 0.0, 0.0));
/// let (s, sd, _) = quintic(0.5, 2.0);
/// assert!((s - 0.5).abs() < 1e-15 && (sd - 15.0 / 16.0).abs() < 1e-15);
/// ```
pub fn quintic(tau: f64, duration_s: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let s = t2 * t * (10.0 + t * (-15.0 + 6.0 * t));
    let one_minus = 1.0 - t;
    let sd = 30.0 * t2 * one_minus * one_minus / duration_s;
    let sdd = 60.0 * t * one_minus * (1.0 - 2.0 * t) / (duration_s * duration_s);
    (s, sd, sdd)
}

/// The geometry of one timed piece.
#[derive(Debug, Clone, PartialEq)]
enum Geometry {
    Line {
        from: Vector3<f64>,
        to: Vector3<f64>,
    },
    Still,
    Arc {
        centre: Vector3<f64>,
        radius: f64,
        u: Vector3<f64>,
        v: Vector3<f64>,
        phi0: f64,
        sweep: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Piece {
    t0: f64,
    t1: f64,
    start: Vector3<f64>,
    end: Vector3<f64>,
    path: Geometry,
}

impl Piece {
    fn sample(&self, t: f64) -> TrajectorySample {
        let duration = self.t1 - self.t0;
        let tau = (t - self.t0) / duration;
        // The ends are exact: at rest at the stored start and end points.
        if tau <= 0.0 {
            return TrajectorySample::at_rest(self.start);
        }
        if tau >= 1.0 {
            return TrajectorySample::at_rest(self.end);
        }
        let (s, sd, sdd) = quintic(tau, duration);
        match &self.path {
            Geometry::Still => TrajectorySample::at_rest(self.start),
            Geometry::Line { from, to } => {
                let d = to - from;
                TrajectorySample {
                    position: from * (1.0 - s) + to * s,
                    velocity: d * sd,
                    acceleration: d * sdd,
                }
            }
            Geometry::Arc {
                centre,
                radius,
                u,
                v,
                phi0,
                sweep,
            } => {
                let phi = phi0 + sweep * s;
                let phid = sweep * sd;
                let phidd = sweep * sdd;
                let (sin, cos) = phi.sin_cos();
                let radial = (u * cos + v * sin) * *radius;
                let tangent = (v * cos - u * sin) * *radius;
                TrajectorySample {
                    position: centre + radial,
                    velocity: tangent * phid,
                    acceleration: tangent * phidd - radial * (phid * phid),
                }
            }
        }
    }
}

/// A scenario's `[trajectory]` table: a start point and the segments that follow it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// Start point X_d(0), base frame, m.
    pub start_m: Vector3<f64>,
    /// Segments in order.
    #[serde(default)]
    pub segments: Vec<Segment>,
}

impl TrajectorySpec {
    /// Validates the spec and builds its [`Trajectory`].
    pub fn build(&self) -> Result<Trajectory> {
        Trajectory::from_spec(self.start_m, &self.segments)
    }
}

/// A desired tip trajectory over t in [0, duration], holding its ends outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    start: Vector3<f64>,
    segments: Vec<Segment>,
    pieces: Vec<Piece>,
}

impl Trajectory {
    /// Validates the segments and builds the trajectory that starts at `start` (m) at t = 0 s.
    ///
    /// Errors name the offending key relative to the trajectory (`start_m`,
    /// `segments[i].duration_s`, ...) with its allowed range: every value must be finite,
    /// durations and radii > 0, a circle's `normal` non-zero and its `zero_direction` not
    /// parallel to it, and a circle must start within [`JOIN_TOLERANCE_M`] of where the previous
    /// segment ends.
    ///
    /// ```
    /// # use nalgebra::Vector3;
    /// # use softarm_core::trajectory::{Segment, Trajectory};
    /// let start = Vector3::new(0.0, 0.0, 0.56);
    /// let to_m = Vector3::new(0.16, 0.0, 0.53);
    /// let traj = Trajectory::from_spec(
    ///     start,
    ///     &[Segment::Move { to_m, duration_s: 2.0 }, Segment::Hold { duration_s: 2.0 }],
    /// )
    /// .expect("a valid trajectory");
    /// assert_eq!(traj.duration(), 4.0);
    /// assert_eq!(traj.sample(2.0).position, to_m);
    /// assert_eq!(traj.sample(-1.0).position, start);
    /// ```
    pub fn from_spec(start: Vector3<f64>, segments: &[Segment]) -> Result<Self> {
        if !start.iter().all(|c| c.is_finite()) {
            return Err(out_of_range(
                "start_m".into(),
                fmt_vec(&start),
                "three finite coordinates, m",
            ));
        }
        let mut pieces = Vec::with_capacity(segments.len());
        let mut t = 0.0_f64;
        let mut here = start;
        for (i, seg) in segments.iter().enumerate() {
            let key = |k: &str| format!("segments[{i}].{k}");
            let duration = seg.duration_s();
            if !(duration.is_finite() && duration > 0.0) {
                return Err(out_of_range(
                    key("duration_s"),
                    duration,
                    "a finite number > 0, s",
                ));
            }
            let (path, end) = match seg {
                Segment::Hold { .. } => (Geometry::Still, here),
                Segment::Move { to_m, .. } => {
                    if !to_m.iter().all(|c| c.is_finite()) {
                        return Err(out_of_range(
                            key("to_m"),
                            fmt_vec(to_m),
                            "three finite coordinates, m",
                        ));
                    }
                    (
                        Geometry::Line {
                            from: here,
                            to: *to_m,
                        },
                        *to_m,
                    )
                }
                Segment::Circle(c) => {
                    let (path, first, end) = Self::arc(c, &key)?;
                    let gap = (first - here).norm();
                    if gap > JOIN_TOLERANCE_M {
                        return Err(out_of_range(
                            format!("segments[{i}]"),
                            format!("a circle whose first point is {} m", fmt_vec(&first)),
                            format!(
                                "a circle that starts where the trajectory is before it, {} m \
                                 (within {JOIN_TOLERANCE_M} m; the gap is {gap:.3e} m): \
                                 adjust centre_m, radius_m, zero_direction or start_angle_deg, \
                                 or move there first",
                                fmt_vec(&here)
                            ),
                        ));
                    }
                    (path, end)
                }
            };
            let t1 = t + duration;
            pieces.push(Piece {
                t0: t,
                t1,
                start: here,
                end,
                path,
            });
            t = t1;
            here = end;
        }
        Ok(Self {
            start,
            segments: segments.to_vec(),
            pieces,
        })
    }

    /// Validates a circle; returns its path, its first point and its end point.
    fn arc(
        c: &Circle,
        key: &dyn Fn(&str) -> String,
    ) -> Result<(Geometry, Vector3<f64>, Vector3<f64>)> {
        let finite3 = |name: &str, v: &Vector3<f64>| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(out_of_range(key(name), fmt_vec(v), "three finite numbers"))
            }
        };
        finite3("centre_m", &c.centre_m)?;
        finite3("normal", &c.normal)?;
        if let Some(d) = &c.zero_direction {
            finite3("zero_direction", d)?;
        }
        if !(c.radius_m.is_finite() && c.radius_m > 0.0) {
            return Err(out_of_range(
                key("radius_m"),
                c.radius_m,
                "a finite number > 0, m",
            ));
        }
        if !c.start_angle_deg.is_finite() {
            return Err(out_of_range(
                key("start_angle_deg"),
                c.start_angle_deg,
                "a finite angle, degrees",
            ));
        }
        if !c.turns.is_finite() {
            return Err(out_of_range(
                key("turns"),
                c.turns,
                "a finite number of turns",
            ));
        }
        if c.normal.norm() < 1e-12 {
            return Err(out_of_range(
                key("normal"),
                fmt_vec(&c.normal),
                "a non-zero vector",
            ));
        }
        let Some((u, v)) = c.axes() else {
            return Err(out_of_range(
                key("zero_direction"),
                c.zero_direction.map_or("default".into(), |d| fmt_vec(&d)),
                "a non-zero direction not parallel to `normal`",
            ));
        };
        let phi0 = c.start_angle_deg.to_radians();
        let sweep = TAU * c.turns;
        let at = |phi: f64| c.centre_m + (u * phi.cos() + v * phi.sin()) * c.radius_m;
        let path = Geometry::Arc {
            centre: c.centre_m,
            radius: c.radius_m,
            u,
            v,
            phi0,
            sweep,
        };
        Ok((path, at(phi0), at(phi0 + sweep)))
    }

    /// The desired position, velocity and acceleration at time `t`, s.
    ///
    /// Before t = 0 (and for a NaN time) it is the start point at rest; after
    /// [`Trajectory::duration`] it is the end point at rest. At a segment's end time the sample
    /// is exactly that segment's end point.
    pub fn sample(&self, t: f64) -> TrajectorySample {
        if t.is_nan() || t <= 0.0 {
            return TrajectorySample::at_rest(self.start);
        }
        let i = self.pieces.partition_point(|p| p.t1 <= t);
        match self.pieces.get(i) {
            Some(piece) => piece.sample(t),
            None => TrajectorySample::at_rest(self.end_position()),
        }
    }

    /// Total duration of the segments, s (0 for a trajectory without segments).
    pub fn duration(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.t1)
    }

    /// End time of the last segment that moves (a move or a circle, not a hold), s; 0 if none.
    /// After it the trajectory rests at its end point.
    pub fn motion_end(&self) -> f64 {
        self.segments
            .iter()
            .zip(&self.pieces)
            .rev()
            .find(|(s, _)| s.moves())
            .map_or(0.0, |(_, p)| p.t1)
    }

    /// Start point X_d(0), m.
    pub fn start_position(&self) -> Vector3<f64> {
        self.start
    }

    /// End point, held after the end, m.
    pub fn end_position(&self) -> Vector3<f64> {
        self.pieces.last().map_or(self.start, |p| p.end)
    }

    /// The segments the trajectory was built from.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Start time of every segment, s, in order (the first is 0).
    pub fn segment_start_times(&self) -> Vec<f64> {
        self.pieces.iter().map(|p| p.t0).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// One turn in 8 s of the 12 cm circle about (0, 0, 0.53) m, facing down, starting at
    /// (0.12, 0, 0.53) m.
    fn turn_about_axis() -> Circle {
        Circle {
            centre_m: v(0.0, 0.0, 0.53),
            radius_m: 0.12,
            normal: v(0.0, 0.0, -1.0),
            zero_direction: None,
            start_angle_deg: 0.0,
            turns: 1.0,
            duration_s: 8.0,
        }
    }

    /// Start, move, hold, move to a circle, one turn, move back, hold: every kind and join.
    fn mixed() -> Trajectory {
        let circle = turn_about_axis();
        Trajectory::from_spec(
            v(0.0, 0.0, 0.56),
            &[
                Segment::Move {
                    to_m: v(0.16, 0.0, 0.53),
                    duration_s: 2.0,
                },
                Segment::Hold { duration_s: 1.0 },
                Segment::Move {
                    to_m: v(0.12, 0.0, 0.53),
                    duration_s: 1.5,
                },
                Segment::Circle(circle),
                Segment::Move {
                    to_m: v(-0.2, 0.05, 0.5),
                    duration_s: 2.0,
                },
                Segment::Hold { duration_s: 2.0 },
            ],
        )
        .expect("valid trajectory")
    }

    /// Central differences of the position match the velocity, and of the velocity match the
    /// acceleration, everywhere, joins and the holds before and after included.
    fn assert_derivatives_consistent(traj: &Trajectory) {
        let h = 1e-5;
        let n = 4000;
        let (t_lo, t_hi) = (-0.5, traj.duration() + 0.5);
        // At a join the jerk may jump, and a central difference straddling it is off by
        // h |jump| / 4, which short, fast random moves make large: skip samples that close.
        let mut joins = traj.segment_start_times();
        joins.push(traj.duration());
        for k in 0..=n {
            let t = t_lo + (t_hi - t_lo) * k as f64 / n as f64;
            if joins.iter().any(|j| (t - j).abs() < 2.0 * h) {
                continue;
            }
            let s = traj.sample(t);
            let (a, b) = (traj.sample(t - h), traj.sample(t + h));
            let vel_fd = (b.position - a.position) / (2.0 * h);
            let acc_fd = (b.velocity - a.velocity) / (2.0 * h);
            // Truncation h^2 x'''/6 and, where the jerk jumps at a join, h |jump| / 4.
            assert!(
                (vel_fd - s.velocity).norm() < 1e-6,
                "t = {t}: velocity {:?} vs differences {:?}",
                s.velocity,
                vel_fd
            );
            assert!(
                (acc_fd - s.acceleration).norm() < 1e-4,
                "t = {t}: acceleration {:?} vs differences {:?}",
                s.acceleration,
                acc_fd
            );
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        assert_derivatives_consistent(&mixed());
    }

    #[test]
    fn state_is_continuous_at_every_join() {
        let traj = mixed();
        let eps = 1e-9;
        for t in traj
            .segment_start_times()
            .into_iter()
            .chain([traj.duration()])
        {
            let (a, b) = (traj.sample(t - eps), traj.sample(t + eps));
            assert!((a.position - b.position).norm() < 1e-9, "position at {t}");
            assert!((a.velocity - b.velocity).norm() < 1e-7, "velocity at {t}");
            assert!(
                a.velocity.norm() < 1e-7 && b.velocity.norm() < 1e-7,
                "at rest at {t}"
            );
            assert!(
                (a.acceleration - b.acceleration).norm() < 1e-6,
                "acceleration at {t}"
            );
        }
    }

    #[test]
    fn waypoints_and_ends_are_hit_exactly() {
        let traj = mixed();
        let times = traj.segment_start_times();
        assert_eq!(traj.sample(times[1]).position, v(0.16, 0.0, 0.53));
        assert_eq!(traj.sample(times[3]).position, v(0.12, 0.0, 0.53));
        let after_circle = traj.sample(times[4]);
        assert!((after_circle.position - v(0.12, 0.0, 0.53)).norm() < 1e-15);
        assert_eq!(after_circle.velocity, Vector3::zeros());
        assert_eq!(traj.sample(times[5]).position, v(-0.2, 0.05, 0.5));
        assert_eq!(traj.sample(traj.duration()).position, v(-0.2, 0.05, 0.5));
        assert_eq!(traj.sample(1e9).position, traj.end_position());
        assert_eq!(traj.sample(f64::INFINITY).position, traj.end_position());
        assert_eq!(
            traj.sample(0.0),
            TrajectorySample::at_rest(v(0.0, 0.0, 0.56))
        );
        assert_eq!(traj.sample(-3.0).position, v(0.0, 0.0, 0.56));
        assert_eq!(traj.sample(f64::NAN).position, v(0.0, 0.0, 0.56));
        assert_eq!(traj.duration(), 16.5);
        assert_eq!(traj.motion_end(), 14.5);
    }

    /// The circle stays on its circle in its plane and turns right-handed about its normal:
    /// with normal -z (up) that is counter-clockwise seen from above.
    #[test]
    fn circle_stays_on_its_circle_and_turns_about_its_normal() {
        let traj = mixed();
        let (t0, t1) = (4.5, 12.5);
        let c = v(0.0, 0.0, 0.53);
        let mut swept = 0.0;
        let mut last = traj.sample(t0).position - c;
        for k in 1..=800 {
            let t = t0 + (t1 - t0) * k as f64 / 800.0;
            let s = traj.sample(t);
            let r = s.position - c;
            assert!((r.norm() - 0.12).abs() < 1e-12, "radius at {t}");
            assert!(r.z.abs() < 1e-15, "in the plane z = 0.53");
            if k < 800 {
                assert!(r.cross(&s.velocity).z < 0.0, "turns about -z at {t}");
            }
            swept += last.cross(&r).z.atan2(last.dot(&r));
            last = r;
        }
        assert!(
            (swept + TAU).abs() < 1e-9,
            "one turn about +z negative: {swept}"
        );
        // Counter-clockwise seen from above (looking along +z): +x first heads toward -y.
        assert!(traj.sample(t0 + 0.5).position.y < 0.0);
    }

    #[test]
    fn every_segment_starts_and_ends_at_rest() {
        let traj = mixed();
        for t in traj.segment_start_times() {
            let s = traj.sample(t);
            assert_eq!(s.velocity, Vector3::zeros());
            assert_eq!(s.acceleration, Vector3::zeros());
        }
    }

    #[test]
    fn quintic_has_zero_rate_at_both_ends_and_derivatives_match() {
        let (t_total, h) = (3.0, 1e-6);
        for k in 1..100 {
            let tau = k as f64 / 100.0;
            let (_, sd, sdd) = quintic(tau, t_total);
            let fd = (quintic(tau + h / t_total, t_total).0
                - quintic(tau - h / t_total, t_total).0)
                / (2.0 * h);
            let fdd = (quintic(tau + h / t_total, t_total).1
                - quintic(tau - h / t_total, t_total).1)
                / (2.0 * h);
            assert!(
                (fd - sd).abs() < 1e-8 && (fdd - sdd).abs() < 1e-6,
                "tau {tau}"
            );
        }
        assert_eq!(quintic(0.0, t_total), (0.0, 0.0, 0.0));
        assert_eq!(quintic(1.0, t_total), (1.0, 0.0, 0.0));
    }

    #[test]
    fn empty_trajectory_holds_its_start() {
        let traj = Trajectory::from_spec(v(0.0, 0.0, 0.56), &[]).expect("valid");
        assert_eq!(traj.duration(), 0.0);
        assert_eq!(traj.sample(3.0).position, v(0.0, 0.0, 0.56));
    }

    fn err_key(r: Result<Trajectory>) -> String {
        match r {
            Err(TrajectoryError::OutOfRange { key, .. }) => key,
            Ok(_) => panic!("accepted an invalid trajectory"),
        }
    }

    #[test]
    fn invalid_segments_are_refused_by_key() {
        let s = v(0.0, 0.0, 0.56);
        let hold0 = [Segment::Hold { duration_s: 0.0 }];
        assert_eq!(
            err_key(Trajectory::from_spec(s, &hold0)),
            "segments[0].duration_s"
        );
        let nan = [
            Segment::Hold { duration_s: 1.0 },
            Segment::Move {
                to_m: v(f64::NAN, 0.0, 0.5),
                duration_s: 1.0,
            },
        ];
        assert_eq!(err_key(Trajectory::from_spec(s, &nan)), "segments[1].to_m");
        assert_eq!(
            err_key(Trajectory::from_spec(v(0.0, f64::INFINITY, 0.0), &[])),
            "start_m"
        );
        let circle = Circle {
            centre_m: v(0.0, 0.0, 0.44),
            radius_m: 0.12,
            normal: v(0.0, 0.0, 1.0),
            zero_direction: Some(v(0.0, 0.0, 1.0)),
            start_angle_deg: 0.0,
            turns: 1.0,
            duration_s: 8.0,
        };
        let parallel = [Segment::Circle(circle.clone())];
        assert_eq!(
            err_key(Trajectory::from_spec(s, &parallel)),
            "segments[0].zero_direction"
        );
        let mut zero_r = circle.clone();
        zero_r.radius_m = -0.1;
        assert_eq!(
            err_key(Trajectory::from_spec(s, &[Segment::Circle(zero_r)])),
            "segments[0].radius_m"
        );
    }

    #[test]
    fn circle_that_does_not_start_here_is_refused() {
        let circle = turn_about_axis();
        let e = Trajectory::from_spec(v(0.0, 0.0, 0.56), &[Segment::Circle(circle)])
            .expect_err("gap of 0.12 m");
        let msg = e.to_string();
        assert!(
            msg.contains("segments[0]") && msg.contains("starts where"),
            "{msg}"
        );
    }

    #[test]
    fn segments_parse_from_toml_and_refuse_unknown_keys() {
        let text = r#"
            start_m = [0.0, 0.0, 0.56]
            [[segments]]
            kind = "move"
            to_m = [0.12, 0.0, 0.53]
            duration_s = 2.0
            [[segments]]
            kind = "circle"
            centre_m = [0.0, 0.0, 0.53]
            radius_m = 0.12
            normal = [0.0, 0.0, -1.0]
            turns = 1.0
            duration_s = 8
            [[segments]]
            kind = "hold"
            duration_s = 2.0
        "#;
        let spec: TrajectorySpec = toml::from_str(text).expect("parses");
        let traj = spec.build().expect("valid");
        assert_eq!(traj.duration(), 12.0);
        assert!(matches!(&spec.segments[1], Segment::Circle(c) if c.start_angle_deg == 0.0));
        let bad = text.replace("radius_m = 0.12", "radius_m = 0.12\nradius = 1.0");
        let e = toml::from_str::<TrajectorySpec>(&bad).expect_err("unknown key");
        assert!(e.to_string().contains("radius"), "{e}");
        let bad = format!(
            "{text}\n[[segments]]\nkind = \"hold\"\nto_m = [0.0, 0.0, 0.5]\nduration_s = 1.0\n"
        );
        assert!(
            toml::from_str::<TrajectorySpec>(&bad).is_err(),
            "hold with to_m"
        );
        let good = format!("{text}\n[[segments]]\nkind = \"hold\"\nduration_s = 1.0\n");
        assert!(toml::from_str::<TrajectorySpec>(&good).is_ok(), "fixture");
    }

    fn arb_point() -> impl Strategy<Value = Vector3<f64>> {
        (-0.3..0.3f64, -0.3..0.3f64, 0.3..0.6f64).prop_map(|(x, y, z)| v(x, y, z))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Random chains of moves and holds: derivatives consistent, waypoints hit exactly.
        #[test]
        fn random_moves_are_smooth_and_hit_their_waypoints(
            start in arb_point(),
            legs in prop::collection::vec((arb_point(), 0.2..3.0f64, any::<bool>()), 1..5),
        ) {
            let segments: Vec<Segment> = legs
                .iter()
                .map(|(p, d, hold)| if *hold {
                    Segment::Hold { duration_s: *d }
                } else {
                    Segment::Move { to_m: *p, duration_s: *d }
                })
                .collect();
            let traj = Trajectory::from_spec(start, &segments).expect("valid");
            assert_derivatives_consistent(&traj);
            let mut here = start;
            for (seg, t0) in segments.iter().zip(traj.segment_start_times()) {
                prop_assert_eq!(traj.sample(t0).position, here);
                if let Segment::Move { to_m, .. } = seg {
                    here = *to_m;
                }
            }
            prop_assert_eq!(traj.sample(traj.duration()).position, here);
        }
    }
}
