//! Piecewise-constant-curvature kinematics in singularity-free coordinates (shared/docs/model.md,
//! sections 1 and 2.1).
//!
//! Segment `i` has coordinates `q_i = [l_i, ux_i, uy_i]` with `ux = theta cos(phi)`,
//! `uy = theta sin(phi)`: the paper's `(l, theta, phi)` of eq. 1 without the singularity of phi
//! at theta = 0. Its transform is the paper's eq. 2 with the undefined twist tau = 0: a rotation
//! by theta about `w/theta`, `w = [-uy, ux, 0]` (Rodrigues), and the chord
//!
//! ```text
//! R = Id + (sin t / t) [w]x + ((1 - cos t)/t^2) [w]x^2
//! p = l [ux (1 - cos t)/t^2, uy (1 - cos t)/t^2, sin t / t],   t = theta = |w|
//! ```
//!
//! The scalar functions are evaluated by their series near t = 0, so every quantity here is
//! smooth everywhere, straight configurations included. The local formulas are generic over
//! num-dual's dual numbers: first and second derivatives are exact (forward mode), and the
//! chain rule along the arm is applied analytically.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use num_dual::{Dual2_64, DualNum};

/// Number of coordinates of one segment (`l, ux, uy`).
pub const COORDS_PER_SEGMENT: usize = 3;

/// A real or dual scalar: `f64`, or a num-dual number over `f64` for exact derivatives.
pub trait Scalar: DualNum<Primitive = f64> + Copy {}
impl<T: DualNum<Primitive = f64> + Copy> Scalar for T {}

/// Below this theta^2 the series of sin(t)/t and (1 - cos t)/t^2 are used (truncation error
/// below 1e-20).
const SERIES_THETA2: f64 = 1e-2;

/// `(sin t / t, (1 - cos t) / t^2)` as functions of `t2 = t^2`, exact for dual numbers.
#[inline]
fn curvature_functions<D: Scalar>(t2: D) -> (D, D) {
    if t2.re() < SERIES_THETA2 {
        // Horner forms of the Taylor series in t2 up to t^10.
        let f1 = ((((t2 * (-1.0 / 39_916_800.0) + 1.0 / 362_880.0) * t2 - 1.0 / 5040.0) * t2
            + 1.0 / 120.0)
            * t2
            - 1.0 / 6.0)
            * t2
            + 1.0;
        let f2 = ((((t2 * (-1.0 / 479_001_600.0) + 1.0 / 3_628_800.0) * t2 - 1.0 / 40_320.0) * t2
            + 1.0 / 720.0)
            * t2
            - 1.0 / 24.0)
            * t2
            + 0.5;
        (f1, f2)
    } else {
        let t = t2.sqrt();
        let half = (t * 0.5).sin();
        (t.sin() / t, half * half * 2.0 / t2)
    }
}

/// `sin t / t` and `(1 - cos t)/t^2` with their first two derivatives with respect to t2, at
/// one real t2: evaluated once per arc, then lifted onto every dual number needed there.
#[derive(Debug, Clone, Copy)]
struct CurvatureScalars {
    f1: [f64; 3],
    f2: [f64; 3],
}

impl CurvatureScalars {
    /// The scalars at `t2`: the series of [`curvature_functions`] and its derivatives below
    /// [`SERIES_THETA2`], else the closed forms (one `sin_cos` of t/2) with
    ///
    /// ```text
    /// f1' = (cos t - f1) / (2 t2)        f1'' = (-f1/2 - 3 f1') / (2 t2)
    /// f2' = (f1 - 2 f2) / (2 t2)         f2'' = (f1' - 4 f2') / (2 t2)
    /// ```
    #[inline(always)]
    fn at(t2: f64) -> Self {
        if t2 < SERIES_THETA2 {
            // The Horner forms of `curvature_functions` (same values) and their derivatives.
            const A: [f64; 6] = [
                1.0,
                -1.0 / 6.0,
                1.0 / 120.0,
                -1.0 / 5040.0,
                1.0 / 362_880.0,
                -1.0 / 39_916_800.0,
            ];
            const B: [f64; 6] = [
                0.5,
                -1.0 / 24.0,
                1.0 / 720.0,
                -1.0 / 40_320.0,
                1.0 / 3_628_800.0,
                -1.0 / 479_001_600.0,
            ];
            Self {
                f1: series_with_derivatives(&A, t2),
                f2: series_with_derivatives(&B, t2),
            }
        } else {
            // One division: 1/t = t / t2.
            let t = t2.sqrt();
            let (half, half_cos) = (t * 0.5).sin_cos();
            let inv_t2 = 1.0 / t2;
            let f1 = 2.0 * half * half_cos * (t * inv_t2);
            let f2 = half * half * 2.0 * inv_t2;
            let cos = 1.0 - 2.0 * half * half;
            let inv = 0.5 * inv_t2;
            let d1 = (cos - f1) * inv;
            let d2 = (f1 - 2.0 * f2) * inv;
            Self {
                f1: [f1, d1, (-0.5 * f1 - 3.0 * d1) * inv],
                f2: [f2, d2, (d1 - 4.0 * d2) * inv],
            }
        }
    }
}

/// `p(x) = sum c_i x^i` and its first two derivatives, each by its own Horner scheme (three
/// independent chains; the value as `curvature_functions` evaluates it).
#[inline(always)]
fn series_with_derivatives(c: &[f64; 6], x: f64) -> [f64; 3] {
    let horner = |coefficients: &[f64]| match coefficients.split_last() {
        Some((&last, rest)) => rest.iter().rev().fold(last, |acc, &ci| acc * x + ci),
        None => 0.0,
    };
    let d: [f64; 5] = std::array::from_fn(|i| (i + 1) as f64 * c[i + 1]);
    let dd: [f64; 4] = std::array::from_fn(|i| ((i + 2) * (i + 1)) as f64 * c[i + 2]);
    [horner(c), horner(&d), horner(&dd)]
}

/// A scalar onto which a real function's value and derivatives can be lifted (chain rule).
trait Lift: Scalar {
    /// `f(x)` from `f, f', f''` at `x.re()`.
    fn lift(x: Self, f: [f64; 3]) -> Self;
}

impl Lift for f64 {
    #[inline]
    fn lift(_: Self, f: [f64; 3]) -> Self {
        f[0]
    }
}

impl Lift for Dual2_64 {
    #[inline]
    fn lift(x: Self, f: [f64; 3]) -> Self {
        Dual2_64::new(f[0], f[1] * x.v1, f[2] * x.v1 * x.v1 + f[1] * x.v2)
    }
}

/// [`arc_pose`] with precomputed curvature scalars (same value, cheaper).
#[inline]
fn arc_pose_with<D: Lift>(cs: &CurvatureScalars, l: D, ux: D, uy: D) -> Pose<D> {
    let t2 = ux * ux + uy * uy;
    pose_from(D::lift(t2, cs.f1), D::lift(t2, cs.f2), t2, l, ux, uy)
}

/// Rodrigues' rotation and the chord from `f1 = sin t / t`, `f2 = (1 - cos t)/t^2`, `t2`.
#[inline]
fn pose_from<D: Scalar>(f1: D, f2: D, t2: D, l: D, ux: D, uy: D) -> Pose<D> {
    let one = D::one();
    let xy = -(f2 * ux * uy);
    Pose {
        r: [
            [one - f2 * ux * ux, xy, f1 * ux],
            [xy, one - f2 * uy * uy, f1 * uy],
            [-(f1 * ux), -(f1 * uy), one - f2 * t2],
        ],
        p: [l * f2 * ux, l * f2 * uy, l * f1],
    }
}

/// [`arc_point`] with precomputed curvature scalars.
#[inline]
fn arc_point_with<D: Lift>(cs: &CurvatureScalars, l: D, ux: D, uy: D) -> [D; 3] {
    let t2 = ux * ux + uy * uy;
    let (f1, f2) = (D::lift(t2, cs.f1), D::lift(t2, cs.f2));
    [l * f2 * ux, l * f2 * uy, l * f1]
}

/// A rigid transform over a generic scalar: rotation `r` (row-major) and translation `p`.
#[derive(Debug, Clone, Copy)]
pub struct Pose<D> {
    /// Rotation matrix, `r[row][col]`.
    pub r: [[D; 3]; 3],
    /// Translation.
    pub p: [D; 3],
}

/// The transform of a constant-curvature arc with coordinates `(l, ux, uy)`: the paper's eq. 2
/// with tau = 0, from the arc's base frame to its distal frame.
#[inline]
pub fn arc_pose<D: Scalar>(l: D, ux: D, uy: D) -> Pose<D> {
    let t2 = ux * ux + uy * uy;
    let (f1, f2) = curvature_functions(t2);
    pose_from(f1, f2, t2, l, ux, uy)
}

/// The chord of the arc `(l, ux, uy)` only (the translation of [`arc_pose`]).
#[inline]
pub fn arc_point<D: Scalar>(l: D, ux: D, uy: D) -> [D; 3] {
    let (f1, f2) = curvature_functions(ux * ux + uy * uy);
    [l * f2 * ux, l * f2 * uy, l * f1]
}

/// Converts the paper's `(l, theta, phi)` (eq. 1) to the coordinates `(l, ux, uy)`.
pub fn from_paper(l: f64, theta: f64, phi: f64) -> [f64; 3] {
    [l, theta * phi.cos(), theta * phi.sin()]
}

/// Converts `(l, ux, uy)` to the paper's `(l, theta, phi)`, with `theta >= 0` and
/// `phi in (-pi, pi]` (phi = 0 for a straight segment, where the paper leaves it undefined).
pub fn to_paper(l: f64, ux: f64, uy: f64) -> [f64; 3] {
    let theta = ux.hypot(uy);
    let phi = if theta > 0.0 { uy.atan2(ux) } else { 0.0 };
    [l, theta, phi]
}

/// Curvature components `(kx, ky) = (ux / l, uy / l)` of a segment (paper eq. 27), 1/m.
pub fn curvature(l: f64, ux: f64, uy: f64) -> [f64; 2] {
    [ux / l, uy / l]
}

/// A point on the backbone: the arc fraction `fraction` in [0, 1] of segment `segment`
/// (0-based from the base).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackbonePoint {
    /// Segment index, 0-based from the base.
    pub segment: usize,
    /// Arc fraction along the segment, 0 at its base, 1 at its tip.
    pub fraction: f64,
}

impl BackbonePoint {
    /// The tip of segment `segment`.
    pub fn segment_tip(segment: usize) -> Self {
        Self {
            segment,
            fraction: 1.0,
        }
    }
}

fn mat3<D: Copy>(r: &[[D; 3]; 3], f: impl Fn(D) -> f64) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| f(r[i][j]))
}

fn vec3<D: Copy>(p: &[D; 3], f: impl Fn(D) -> f64) -> Vector3<f64> {
    Vector3::new(f(p[0]), f(p[1]), f(p[2]))
}

/// `vee(A B^T)` of a row-major `A` and a rotation `B`: the entries `(2,1), (0,2), (1,0)` of the
/// product only.
#[inline]
fn vee_of_product_transposed(a: &[[f64; 3]; 3], b: &Matrix3<f64>) -> Vector3<f64> {
    let entry =
        |i: usize, j: usize| a[i][0] * b[(j, 0)] + a[i][1] * b[(j, 1)] + a[i][2] * b[(j, 2)];
    Vector3::new(entry(2, 1), entry(0, 2), entry(1, 0))
}

/// The derivatives `dR/dux` and `dR/duy` (row-major) of the rotation of [`arc_pose`], from the
/// curvature scalars at `ux^2 + uy^2`.
#[inline]
fn rotation_derivatives(cs: &CurvatureScalars, ux: f64, uy: f64) -> [[[f64; 3]; 3]; 2] {
    let (f1, f2) = (cs.f1[0], cs.f2[0]);
    let t2 = ux * ux + uy * uy;
    // d f1/du and d f2/du, with d t2/du = 2u.
    let (g1x, g2x) = (cs.f1[1] * (2.0 * ux), cs.f2[1] * (2.0 * ux));
    let (g1y, g2y) = (cs.f1[1] * (2.0 * uy), cs.f2[1] * (2.0 * uy));
    // R = [[1 - f2 ux^2, -f2 ux uy, f1 ux], [-f2 ux uy, 1 - f2 uy^2, f1 uy],
    //      [-f1 ux, -f1 uy, 1 - f2 t2]].
    let xy_x = -(g2x * ux * uy + f2 * uy);
    let xy_y = -(g2y * ux * uy + f2 * ux);
    [
        [
            [-(g2x * ux * ux + 2.0 * f2 * ux), xy_x, g1x * ux + f1],
            [xy_x, -(g2x * uy * uy), g1x * uy],
            [-(g1x * ux + f1), -(g1x * uy), -(g2x * t2 + 2.0 * f2 * ux)],
        ],
        [
            [-(g2y * ux * ux), xy_y, g1y * ux],
            [xy_y, -(g2y * uy * uy + 2.0 * f2 * uy), g1y * uy + f1],
            [-(g1y * ux), -(g1y * uy + f1), -(g2y * t2 + 2.0 * f2 * uy)],
        ],
    ]
}

/// The derivatives `dp/d(l, ux, uy)` (one vector per coordinate) of the chord `p(s l, s ux, s uy)`
/// of [`arc_point`] at arc fraction `s`, from the curvature scalars at `s^2 (ux^2 + uy^2)`: the
/// forward-mode dual-number derivative written out (the same operations, so the same values).
#[inline]
fn chord_jacobian(cs: &CurvatureScalars, l: f64, ux: f64, uy: f64, s: f64) -> [Vector3<f64>; 3] {
    let (sl, sx, sy) = (s * l, s * ux, s * uy);
    let (f1, f2) = (cs.f1[0], cs.f2[0]);
    let lf2 = sl * f2;
    // d t2 / d u = 2 s u, lifted onto f1 and f2 (times l).
    let bend = |u: f64| {
        let t2_eps = s * u + s * u;
        (sl * (cs.f1[1] * t2_eps), sl * (cs.f2[1] * t2_eps))
    };
    let (lf1_x, lf2_x) = bend(sx);
    let (lf1_y, lf2_y) = bend(sy);
    [
        Vector3::new(s * f2 * sx, s * f2 * sy, s * f1),
        Vector3::new(s * lf2 + lf2_x * sx, lf2_x * sy, lf1_x),
        Vector3::new(lf2_y * sx, s * lf2 + lf2_y * sy, lf1_y),
    ]
}

/// The chord `p(s q_i)` of [`arc_point`] at arc fraction `s` of a segment with coordinates
/// `q = (l, ux, uy)` moving with velocity `v`, and its first two time derivatives (at constant
/// `v`), from the curvature scalars at `s^2 (ux^2 + uy^2)`: the second-order dual-number
/// evaluation written out, without the terms that vanish.
#[inline]
fn chord_motion(cs: &CurvatureScalars, q: [f64; 3], v: [f64; 3], s: f64) -> [Vector3<f64>; 3] {
    let [l, x, y] = q.map(|c| c * s);
    let [ld, xd, yd] = v.map(|c| c * s);
    // t2 = x^2 + y^2 and its derivatives (x'' = y'' = 0).
    let t1 = 2.0 * (x * xd + y * yd);
    let t2 = 2.0 * (xd * xd + yd * yd);
    let lift = |f: &[f64; 3]| [f[0], f[1] * t1, f[2] * t1 * t1 + f[1] * t2];
    let (g, h) = (lift(&cs.f2), lift(&cs.f1));
    // a = l f2, then a x, a y and l f1, by the product rule (l'' = 0).
    let a = [l * g[0], ld * g[0] + l * g[1], l * g[2] + 2.0 * ld * g[1]];
    let times = |u: f64, ud: f64| [a[0] * u, a[1] * u + a[0] * ud, a[2] * u + 2.0 * a[1] * ud];
    let (px, py) = (times(x, xd), times(y, yd));
    let pz = [l * h[0], ld * h[0] + l * h[1], l * h[2] + 2.0 * ld * h[1]];
    [0, 1, 2].map(|d| Vector3::new(px[d], py[d], pz[d]))
}

/// Global frame of a segment end and its first two time derivatives along a velocity.
#[derive(Debug, Clone, Copy)]
struct FrameMotion {
    r: Matrix3<f64>,
    o: Vector3<f64>,
    rd: Matrix3<f64>,
    od: Vector3<f64>,
    rdd: Matrix3<f64>,
    odd: Vector3<f64>,
}

impl FrameMotion {
    fn base() -> Self {
        Self {
            r: Matrix3::identity(),
            o: Vector3::zeros(),
            rd: Matrix3::zeros(),
            od: Vector3::zeros(),
            rdd: Matrix3::zeros(),
            odd: Vector3::zeros(),
        }
    }
}

/// Forward kinematics of an `n`-segment chain at a set of backbone points: positions, exact
/// Jacobians `J_k = dx_k/dq` (eq. 5) and, on request, velocities `J_k q'` and the velocity-product
/// accelerations `dJ_k/dt q'` (shared/docs/model.md, sections 2.1 and 2.6). Allocates once;
/// [`Kinematics::update`] reuses its buffers.
#[derive(Debug, Clone)]
pub struct Kinematics {
    segments: usize,
    points: Vec<BackbonePoint>,
    /// Position of each point in the base frame, m.
    pub positions: Vec<Vector3<f64>>,
    /// Stacked Jacobians: rows `3k..3k+3` are `J_k`, 3 x 3n each.
    pub jacobians: DMatrix<f64>,
    /// Velocity `J_k q'` of each point (valid after an update with a velocity), m/s.
    pub velocities: Vec<Vector3<f64>>,
    /// Velocity-product acceleration `dJ_k/dt q'` of each point (valid after an update with a
    /// velocity), m/s^2.
    pub bias_accelerations: Vec<Vector3<f64>>,
    // Per segment: end frame and its twist columns.
    frames: Vec<FrameMotion>,
    twists: Vec<[(Vector3<f64>, Vector3<f64>); 3]>,
    // Per point: the curvature scalars of its arc.
    point_scalars: Vec<CurvatureScalars>,
}

impl Kinematics {
    /// A kinematics evaluator for `segments` segments at the given backbone points.
    pub fn new(segments: usize, points: Vec<BackbonePoint>) -> Self {
        assert!(segments > 0, "a chain needs at least one segment");
        for p in &points {
            assert!(
                p.segment < segments && (0.0..=1.0).contains(&p.fraction),
                "backbone point {p:?} is not on a {segments}-segment chain"
            );
        }
        let k = points.len();
        Self {
            segments,
            positions: vec![Vector3::zeros(); k],
            jacobians: DMatrix::zeros(3 * k, COORDS_PER_SEGMENT * segments),
            velocities: vec![Vector3::zeros(); k],
            bias_accelerations: vec![Vector3::zeros(); k],
            frames: vec![FrameMotion::base(); segments + 1],
            twists: vec![[(Vector3::zeros(), Vector3::zeros()); 3]; segments],
            point_scalars: vec![CurvatureScalars::at(0.0); k],
            points,
        }
    }

    /// Moves evaluated point `k` to `point` (takes effect at the next update).
    pub fn set_point(&mut self, k: usize, point: BackbonePoint) {
        assert!(
            point.segment < self.segments && (0.0..=1.0).contains(&point.fraction),
            "backbone point {point:?} is not on a {}-segment chain",
            self.segments
        );
        let old = std::mem::replace(&mut self.points[k], point);
        // The updates write the columns up to the point's segment only: clear those beyond it.
        if point.segment < old.segment {
            let rows = self.jacobians.nrows();
            let jac = self.jacobians.as_mut_slice();
            for c in COORDS_PER_SEGMENT * (point.segment + 1)..COORDS_PER_SEGMENT * self.segments {
                jac[c * rows + 3 * k..c * rows + 3 * k + 3].fill(0.0);
            }
        }
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.segments
    }

    /// The backbone points evaluated.
    pub fn points(&self) -> &[BackbonePoint] {
        &self.points
    }

    /// The Jacobian `J_k` (3 x 3n) of point `k` after an update.
    pub fn jacobian(&self, k: usize) -> nalgebra::DMatrixView<'_, f64> {
        self.jacobians.rows(3 * k, 3)
    }

    /// Evaluates positions and Jacobians at `q` (length 3n); with `qd`, also velocities and the
    /// accelerations `dJ/dt q'`.
    pub fn update(&mut self, q: &DVector<f64>, qd: Option<&DVector<f64>>) {
        self.update_first(self.points.len(), q, qd);
    }

    /// As [`Kinematics::update`], for the first `count` points only (the others keep stale
    /// values).
    pub fn update_first(&mut self, count: usize, q: &DVector<f64>, qd: Option<&DVector<f64>>) {
        let n = self.segments;
        assert_eq!(q.len(), COORDS_PER_SEGMENT * n, "q must have 3n entries");
        if let Some(v) = qd {
            assert_eq!(v.len(), q.len(), "q' must have 3n entries");
        }
        let q = q.as_slice();
        let qd = qd.map(|v| v.as_slice());
        // The points' curvature scalars first: independent of each other and of the frames, so
        // that their latency (square root, sine, division) overlaps.
        for (cs, bp) in self.point_scalars.iter_mut().zip(&self.points).take(count) {
            let (ux, uy) = (q[3 * bp.segment + 1], q[3 * bp.segment + 2]);
            let s = bp.fraction;
            *cs = CurvatureScalars::at(s * s * (ux * ux + uy * uy));
        }
        // Forward pass over the segments: global frames (with time derivatives along q') and the
        // twists (omega, v) of each coordinate, so that dx/dq_ja = v + omega x (x - o_j).
        for j in 0..n {
            let prev = self.frames[j];
            let (l, ux, uy) = (q[3 * j], q[3 * j + 1], q[3 * j + 2]);
            let cs = CurvatureScalars::at(ux * ux + uy * uy);
            let mut next = FrameMotion::base();
            let (r_loc, p_loc) = match qd {
                // The local pose with its first two time derivatives along q'.
                Some(v) => {
                    let t = |x: f64, xd: f64| Dual2_64::new(x, xd, 0.0);
                    let pt = arc_pose_with(
                        &cs,
                        t(l, v[3 * j]),
                        t(ux, v[3 * j + 1]),
                        t(uy, v[3 * j + 2]),
                    );
                    let (r_loc, r1, r2) = (
                        mat3(&pt.r, |x| x.re),
                        mat3(&pt.r, |x| x.v1),
                        mat3(&pt.r, |x| x.v2),
                    );
                    let (p_loc, p1, p2) = (
                        vec3(&pt.p, |x| x.re),
                        vec3(&pt.p, |x| x.v1),
                        vec3(&pt.p, |x| x.v2),
                    );
                    next.rd = prev.rd * r_loc + prev.r * r1;
                    // (2 R') X as R' (2 X): the same products, scaling by 2 being exact.
                    next.rdd = prev.rdd * r_loc + prev.rd * (r1 * 2.0) + prev.r * r2;
                    next.od = prev.od + prev.rd * p_loc + prev.r * p1;
                    next.odd = prev.odd + prev.rdd * p_loc + prev.rd * (p1 * 2.0) + prev.r * p2;
                    (r_loc, p_loc)
                }
                None => {
                    let pose = arc_pose_with(&cs, l, ux, uy);
                    (mat3(&pose.r, |x| x), vec3(&pose.p, |x| x))
                }
            };
            // Twists: the length does not rotate the arc (omega = 0); the bending coordinates
            // rotate it by vee(dR/du R^T).
            let dp = chord_jacobian(&cs, l, ux, uy, 1.0);
            let [dr_x, dr_y] = rotation_derivatives(&cs, ux, uy);
            self.twists[j] = [
                (Vector3::zeros(), prev.r * dp[0]),
                (
                    prev.r * vee_of_product_transposed(&dr_x, &r_loc),
                    prev.r * dp[1],
                ),
                (
                    prev.r * vee_of_product_transposed(&dr_y, &r_loc),
                    prev.r * dp[2],
                ),
            ];
            next.r = prev.r * r_loc;
            next.o = prev.o + prev.r * p_loc;
            self.frames[j + 1] = next;
        }
        // Points. Columns beyond a point's segment are zero and stay so (see `set_point`).
        let rows = self.jacobians.nrows();
        let jac = self.jacobians.as_mut_slice();
        for (k, bp) in self.points.iter().enumerate().take(count) {
            let i = bp.segment;
            let s = bp.fraction;
            let base = &self.frames[i];
            let (l, ux, uy) = (q[3 * i], q[3 * i + 1], q[3 * i + 2]);
            let cs = self.point_scalars[k];
            let p_loc = match qd {
                Some(v) => {
                    let [p_loc, p1, p2] =
                        chord_motion(&cs, [l, ux, uy], [v[3 * i], v[3 * i + 1], v[3 * i + 2]], s);
                    self.velocities[k] = base.od + base.rd * p_loc + base.r * p1;
                    // (2 R') p1 as R' (2 p1): the same products, scaling by 2 being exact.
                    self.bias_accelerations[k] =
                        base.odd + base.rdd * p_loc + base.rd * (p1 * 2.0) + base.r * p2;
                    p_loc
                }
                None => vec3(&arc_point_with(&cs, s * l, s * ux, s * uy), |x| x),
            };
            let x = base.o + base.r * p_loc;
            self.positions[k] = x;
            // Column c of J_k is at jac[c * rows + 3k..][..3].
            let mut put = |c: usize, col: &Vector3<f64>| {
                jac[c * rows + 3 * k..c * rows + 3 * k + 3].copy_from_slice(col.as_slice());
            };
            for j in 0..i {
                let d = x - self.frames[j + 1].o;
                let [(_, v_l), (w_x, v_x), (w_y, v_y)] = &self.twists[j];
                put(3 * j, v_l);
                put(3 * j + 1, &(v_x + w_x.cross(&d)));
                put(3 * j + 2, &(v_y + w_y.cross(&d)));
            }
            let dp = chord_jacobian(&cs, l, ux, uy, s);
            for (a, dpa) in dp.iter().enumerate() {
                put(3 * i + a, &(base.r * dpa));
            }
        }
    }
}

/// Global frame (rotation, origin) at the base of segment `segment` of configuration `q`: the
/// product `0H_1 ... H_segment` of the poses of the whole segments before it (paper eq. 2).
fn frame_at_base(q: &DVector<f64>, segment: usize) -> (Matrix3<f64>, Vector3<f64>) {
    let mut r = Matrix3::identity();
    let mut o = Vector3::zeros();
    for j in 0..segment {
        let pose = arc_pose(q[3 * j], q[3 * j + 1], q[3 * j + 2]);
        o += r * vec3(&pose.p, |x| x);
        r *= mat3(&pose.r, |x| x);
    }
    (r, o)
}

/// Position of backbone point `point` at configuration `q` (3n entries), m.
pub fn backbone_position(q: &DVector<f64>, point: BackbonePoint) -> Vector3<f64> {
    let n = q.len() / COORDS_PER_SEGMENT;
    assert!(
        point.segment < n,
        "segment {} beyond a {n}-segment chain",
        point.segment
    );
    let (r, o) = frame_at_base(q, point.segment);
    let i = point.segment;
    let s = point.fraction;
    let p = arc_point(s * q[3 * i], s * q[3 * i + 1], s * q[3 * i + 2]);
    o + r * vec3(&p, |x| x)
}

/// Tip position `X = f_gx(q)` (paper eq. 3), m.
pub fn tip_position(q: &DVector<f64>) -> Vector3<f64> {
    let n = q.len() / COORDS_PER_SEGMENT;
    backbone_position(q, BackbonePoint::segment_tip(n - 1))
}

/// Global frame (rotation, origin) at backbone point `point`: the frame of the paper's
/// `0H_i` products, evaluated part-way along a segment.
pub fn backbone_frame(q: &DVector<f64>, point: BackbonePoint) -> (Matrix3<f64>, Vector3<f64>) {
    let (r, o) = frame_at_base(q, point.segment);
    let i = point.segment;
    let s = point.fraction;
    let pose = arc_pose(s * q[3 * i], s * q[3 * i + 1], s * q[3 * i + 2]);
    (r * mat3(&pose.r, |x| x), o + r * vec3(&pose.p, |x| x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The paper's eq. 2 with tau = 0, in (l, theta, phi), for theta != 0.
    fn paper_transform(l: f64, th: f64, ph: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let (ct, st, cp, sp) = (th.cos(), th.sin(), ph.cos(), ph.sin());
        let r = Matrix3::new(
            cp * cp * (ct - 1.0) + 1.0,
            cp * sp * (ct - 1.0),
            cp * st,
            cp * sp * (ct - 1.0),
            ct - cp * cp * (ct - 1.0),
            sp * st,
            -cp * st,
            -sp * st,
            ct,
        );
        let p = Vector3::new(
            -l * cp * (ct - 1.0) / th,
            -l * sp * (ct - 1.0) / th,
            l * st / th,
        );
        (r, p)
    }

    fn random_q(n: usize, seed: u64, straight: bool) -> DVector<f64> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        DVector::from_fn(3 * n, |i, _| {
            if i % 3 == 0 {
                rng.random_range(0.15..0.35)
            } else if straight {
                0.0
            } else {
                rng.random_range(-1.2..1.2)
            }
        })
    }

    fn all_points(n: usize) -> Vec<BackbonePoint> {
        let mut pts = Vec::new();
        for segment in 0..n {
            for fraction in [0.0, 0.3, 0.5, 1.0] {
                pts.push(BackbonePoint { segment, fraction });
            }
        }
        pts
    }

    proptest! {
        /// Eq. 2 with tau = 0 is reproduced at random non-straight configurations.
        #[test]
        fn arc_pose_reproduces_paper_eq2(l in 0.1..0.4f64, th in 0.01..2.5f64, ph in -3.1..3.1f64) {
            let [_, ux, uy] = from_paper(l, th, ph);
            let pose = arc_pose(l, ux, uy);
            let (r, p) = paper_transform(l, th, ph);
            let rm = mat3(&pose.r, |x| x);
            let pm = vec3(&pose.p, |x| x);
            prop_assert!((rm - r).abs().max() < 1e-12, "R {rm} vs {r}");
            prop_assert!((pm - p).abs().max() < 1e-12, "p {pm} vs {p}");
            prop_assert!((rm.transpose() * rm - Matrix3::identity()).abs().max() < 1e-12);
        }

        /// Converting to the paper's coordinates and back is the identity.
        #[test]
        fn paper_coordinates_round_trip(l in 0.1..0.4f64, ux in -2.0..2.0f64, uy in -2.0..2.0f64) {
            let [l2, th, ph] = to_paper(l, ux, uy);
            let [l3, ux3, uy3] = from_paper(l2, th, ph);
            prop_assert!((l3 - l).abs() < 1e-15 && (ux3 - ux).abs() < 1e-12 && (uy3 - uy).abs() < 1e-12);
        }
    }

    /// The transform is continuous (and smooth) through theta = 0 and across the switch from the
    /// series to the closed form.
    #[test]
    fn transform_is_continuous_across_theta_zero() {
        let l = 0.23;
        let straight = arc_pose(l, 0.0, 0.0);
        assert_eq!(vec3(&straight.p, |x| x), Vector3::new(0.0, 0.0, l));
        for phi in [0.0, 0.7, 2.0, -2.5] {
            for eps in [1e-9, 1e-6, 1e-4] {
                let [_, ux, uy] = from_paper(l, eps, phi);
                let pose = arc_pose(l, ux, uy);
                let dp = (vec3(&pose.p, |x| x) - vec3(&straight.p, |x| x)).norm();
                let dr = (mat3(&pose.r, |x| x) - Matrix3::identity()).abs().max();
                assert!(dp <= l * eps, "phi {phi} eps {eps}: |dp| = {dp}");
                assert!(dr <= 1.01 * eps, "phi {phi} eps {eps}: |dR| = {dr}");
            }
        }
        let t_switch = SERIES_THETA2.sqrt();
        for phi in [0.3, 1.9] {
            let below = arc_pose(
                l,
                (t_switch * (1.0 - 1e-12)) * f64::cos(phi),
                (t_switch * (1.0 - 1e-12)) * f64::sin(phi),
            );
            let above = arc_pose(
                l,
                (t_switch * (1.0 + 1e-12)) * f64::cos(phi),
                (t_switch * (1.0 + 1e-12)) * f64::sin(phi),
            );
            let dp = (vec3(&below.p, |x| x) - vec3(&above.p, |x| x)).norm();
            assert!(dp < 1e-13, "jump at the series switch: {dp}");
        }
    }

    fn fd_check(n: usize, q: &DVector<f64>, qd: &DVector<f64>) {
        let pts = all_points(n);
        let mut kin = Kinematics::new(n, pts.clone());
        kin.update(q, Some(qd));
        let h = 1e-6;
        for (k, bp) in pts.iter().enumerate() {
            assert!((kin.positions[k] - backbone_position(q, *bp)).norm() < 1e-14);
            for c in 0..3 * n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[c] += h;
                qm[c] -= h;
                let fd = (backbone_position(&qp, *bp) - backbone_position(&qm, *bp)) / (2.0 * h);
                let an = kin.jacobian(k).column(c).into_owned();
                assert!(
                    (fd - &an).norm() < 1e-8,
                    "point {bp:?} coord {c}: fd {fd} vs {an}"
                );
            }
            // Velocity and dJ/dt q' against finite differences along q'.
            let v = kin.jacobian(k) * qd;
            assert!((v - kin.velocities[k]).norm() < 1e-12);
            let hs = 1e-4;
            let xp = backbone_position(&(q + qd * hs), *bp);
            let xm = backbone_position(&(q - qd * hs), *bp);
            let x0 = backbone_position(q, *bp);
            let acc_fd = (xp - 2.0 * x0 + xm) / (hs * hs);
            assert!(
                (acc_fd - kin.bias_accelerations[k]).norm() < 1e-5 * (1.0 + acc_fd.norm()),
                "point {bp:?}: dJ/dt q' fd {acc_fd} vs {}",
                kin.bias_accelerations[k]
            );
        }
    }

    /// J = dX/dq and dJ/dt q' match central finite differences at random configurations.
    #[test]
    fn jacobian_matches_finite_differences() {
        for n in [1, 2, 4] {
            for seed in 0..8 {
                let q = random_q(n, seed, false);
                let qd = random_q(n, seed + 100, false) * 0.7;
                fd_check(n, &q, &qd);
            }
        }
    }

    /// ... and at exactly straight configurations, where the paper's Jacobian loses rank.
    #[test]
    fn jacobian_matches_finite_differences_when_straight() {
        for n in [1, 2, 4] {
            let q = random_q(n, 7, true);
            let qd = random_q(n, 8, false);
            fd_check(n, &q, &qd);
            let mut kin = Kinematics::new(n, vec![BackbonePoint::segment_tip(n - 1)]);
            kin.update(&q, None);
            let jjt = kin.jacobian(0) * kin.jacobian(0).transpose();
            assert!(
                jjt.determinant() > 1e-6,
                "tip Jacobian has full rank when straight"
            );
        }
    }

    #[test]
    fn straight_chain_tip_is_sum_of_lengths() {
        let q = DVector::from_vec(vec![0.2, 0.0, 0.0, 0.3, 0.0, 0.0]);
        assert!((tip_position(&q) - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-15);
    }

    /// Positive ux bends the segment toward +x (the tip moves to +x and up).
    #[test]
    fn positive_ux_bends_toward_plus_x() {
        let q = DVector::from_vec(vec![0.23, 0.5, 0.0]);
        let x = tip_position(&q);
        assert!(x.x > 0.0 && x.y.abs() < 1e-15 && x.z < 0.23);
    }
}
