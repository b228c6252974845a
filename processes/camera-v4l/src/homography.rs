//! The plane homography of the camera: from image pixels `(u, v)` to the rig's plane
//! `(x, z)` (the xoz plane of the paper's experiments), estimated from point pairs by the
//! normalised direct linear transform (Hartley and Zisserman, algorithm 4.2).
//!
//! `[x, z, 1]^T ~ H [u, v, 1]^T`: `x = (h11 u + h12 v + h13) / w`, `z = (h21 u + h22 v + h23) /
//! w`, `w = h31 u + h32 v + h33`.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector2, Vector3};

/// One calibration pair: the marker's pixel `(u, v)` and its plane point `(x, z)`, m.
pub type Pair = (Vector2<f64>, Vector2<f64>);

/// Why a homography could not be estimated or applied.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CalibError {
    /// Fewer than 4 pairs.
    #[error("{0} point pairs given, at least 4 are needed")]
    TooFewPoints(usize),
    /// The points are collinear, repeated or not finite: no unique homography.
    #[error("the points are degenerate (collinear, repeated or not finite)")]
    Degenerate,
}

/// The similarity that moves the points' centroid to the origin and their mean distance to
/// sqrt(2).
fn normaliser(points: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let d = points.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    if !(d.is_finite() && d > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / d;
    Some(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

fn apply_raw(h: &Matrix3<f64>, p: &Vector2<f64>) -> Option<Vector2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    (q.z.abs() > 1e-12 && q.iter().all(|x| x.is_finite()))
        .then(|| Vector2::new(q.x / q.z, q.y / q.z))
}

/// Estimates `H` from pairs `(image (u, v) px, plane (x, z) m)`; returns it scaled so that
/// `h33 = 1` (when possible) and the RMS reprojection error in the plane, m.
pub fn estimate(pairs: &[Pair]) -> Result<(Matrix3<f64>, f64), CalibError> {
    if pairs.len() < 4 {
        return Err(CalibError::TooFewPoints(pairs.len()));
    }
    let img: Vec<_> = pairs.iter().map(|p| p.0).collect();
    let pln: Vec<_> = pairs.iter().map(|p| p.1).collect();
    let (ti, tp) = match (normaliser(&img), normaliser(&pln)) {
        (Some(a), Some(b)) => (a, b),
        _ => return Err(CalibError::Degenerate),
    };
    // A^T A of the DLT rows, accumulated (9 x 9).
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (a, b) in img.iter().zip(&pln) {
        let a = ti * Vector3::new(a.x, a.y, 1.0);
        let b = tp * Vector3::new(b.x, b.y, 1.0);
        let r1 = SMatrix::<f64, 1, 9>::from_row_slice(&[
            -a.x,
            -a.y,
            -1.0,
            0.0,
            0.0,
            0.0,
            b.x * a.x,
            b.x * a.y,
            b.x,
        ]);
        let r2 = SMatrix::<f64, 1, 9>::from_row_slice(&[
            0.0,
            0.0,
            0.0,
            -a.x,
            -a.y,
            -1.0,
            b.y * a.x,
            b.y * a.y,
            b.y,
        ]);
        ata += r1.transpose() * r1 + r2.transpose() * r2;
    }
    if !ata.iter().all(|x| x.is_finite()) {
        return Err(CalibError::Degenerate);
    }
    let eig = SymmetricEigen::new(ata);
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    // A unique solution: the smallest eigenvalue is (near) zero and the next is not.
    let (l0, l1) = (
        eig.eigenvalues[order[0]].abs(),
        eig.eigenvalues[order[1]].abs(),
    );
    if !(l1 > 1e-9 && l0 <= l1 * 1e-3 + 1e-12) && pairs.len() == 4 {
        return Err(CalibError::Degenerate);
    }
    if l1 <= 1e-9 {
        return Err(CalibError::Degenerate);
    }
    let h = eig.eigenvectors.column(order[0]);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let tp_inv = tp.try_inverse().ok_or(CalibError::Degenerate)?;
    let mut hm = tp_inv * hn * ti;
    let scale = if hm[(2, 2)].abs() > 1e-12 {
        hm[(2, 2)]
    } else {
        hm.norm()
    };
    hm /= scale;
    let mut sq = 0.0;
    for (a, b) in img.iter().zip(&pln) {
        let q = apply_raw(&hm, a).ok_or(CalibError::Degenerate)?;
        sq += (q - b).norm_squared();
    }
    Ok((hm, (sq / pairs.len() as f64).sqrt()))
}

/// The plane point `(x, z)` of image point `(u, v)`, or None where the homography sends it to
/// infinity.
pub fn to_plane(h: &Matrix3<f64>, u: f64, v: f64) -> Option<(f64, f64)> {
    apply_raw(h, &Vector2::new(u, v)).map(|p| (p.x, p.y))
}

/// Reads calibration pairs from text: one `u,v,x,z` per line (px, px, m, m); `#` comments and a
/// header line allowed.
pub fn parse_pairs(text: &str) -> Result<Vec<Pair>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let nums: Result<Vec<f64>, _> = line.split(',').map(|c| c.trim().parse::<f64>()).collect();
        match nums {
            Ok(n) if n.len() == 4 && n.iter().all(|x| x.is_finite()) => {
                out.push((Vector2::new(n[0], n[1]), Vector2::new(n[2], n[3])));
            }
            Err(_) if out.is_empty() && i == 0 => {} // header
            _ => {
                return Err(format!(
                    "line {}: want `u,v,x,z` (four finite numbers), got `{line}`",
                    i + 1
                ));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{DetectSettings, Gray, find_marker, tests::spot};

    /// A camera looking obliquely at the xoz plane (a true projective map).
    fn truth() -> Matrix3<f64> {
        Matrix3::new(
            1.1e-3, 0.05e-3, -0.35, -0.02e-3, 0.95e-3, 0.28, 0.02e-3, -0.01e-3, 1.0,
        )
    }

    #[test]
    fn four_exact_pairs_give_the_homography() {
        let h = truth();
        let pairs: Vec<_> = [(50.0, 40.0), (600.0, 30.0), (620.0, 450.0), (30.0, 430.0)]
            .iter()
            .map(|&(u, v)| {
                let (x, z) = to_plane(&h, u, v).expect("finite");
                (Vector2::new(u, v), Vector2::new(x, z))
            })
            .collect();
        let (est, rms) = estimate(&pairs).expect("estimated");
        assert!(rms < 1e-9, "rms {rms}");
        assert!((est - h).amax() < 1e-9 * h.amax() * 1e3, "{est} vs {h}");
    }

    #[test]
    fn degenerate_point_sets_are_refused() {
        let p = |u: f64, v: f64| (Vector2::new(u, v), Vector2::new(u * 1e-3, v * 1e-3));
        assert_eq!(
            estimate(&[p(0.0, 0.0), p(1.0, 1.0), p(2.0, 2.0)]),
            Err(CalibError::TooFewPoints(3))
        );
        assert_eq!(
            estimate(&[p(0.0, 0.0), p(1.0, 1.0), p(2.0, 2.0), p(3.0, 3.0)]),
            Err(CalibError::Degenerate)
        );
        assert_eq!(
            estimate(&[p(0.0, 0.0), p(0.0, 0.0), p(0.0, 0.0), p(0.0, 0.0)]),
            Err(CalibError::Degenerate)
        );
    }

    /// End to end on synthetic frames: calibrate from detected calibration spots (a 3 x 3 grid
    /// of known plane points rendered through the true homography), then locate a marker at a
    /// new position: within 0.2 mm of the truth.
    #[test]
    fn calibration_and_detection_on_synthetic_frames_recover_the_plane_point() {
        let h = truth();
        let h_inv = h.try_inverse().expect("invertible");
        let (w, hgt) = (640usize, 480usize);
        let settings = DetectSettings {
            threshold: 80,
            min_area_px: 4,
            max_area_px: 3000,
        };
        let detect_at = |x: f64, z: f64| {
            let (u, v) = to_plane(&h_inv, x, z).expect("in view");
            let px = spot(w, hgt, &[(u, v, 2.0, 180.0)], 15);
            let b = find_marker(
                &Gray {
                    width: w,
                    height: hgt,
                    pixels: &px,
                },
                &settings,
            )
            .expect("found");
            Vector2::new(b.u, b.v)
        };
        let mut pairs = Vec::new();
        for x in [-0.2, 0.0, 0.2] {
            for z in [0.4, 0.5, 0.6] {
                pairs.push((detect_at(x, z), Vector2::new(x, z)));
            }
        }
        let (est, rms) = estimate(&pairs).expect("calibrated");
        assert!(rms < 1e-4, "calibration rms {rms} m");
        let m = detect_at(0.137, 0.533);
        let (x, z) = to_plane(&est, m.x, m.y).expect("finite");
        assert!(
            (x - 0.137).abs() < 2e-4 && (z - 0.533).abs() < 2e-4,
            "({x}, {z})"
        );
    }

    #[test]
    fn pairs_file_parses_and_bad_lines_are_refused() {
        let p = parse_pairs("u,v,x,z\n1,2,0.1,0.5 # corner\n\n3,4,0.2,0.6\n").expect("valid");
        assert_eq!(p.len(), 2);
        assert!(
            parse_pairs("1,2,3\n")
                .expect_err("three")
                .contains("line 1")
        );
    }
}
