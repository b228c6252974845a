//! Finding the bright tip marker in a grayscale frame: threshold, connected components
//! (8-connected), the blob within the area limits with the largest total brightness, and its
//! intensity-weighted centroid (sub-pixel).

/// A grayscale frame, row-major, one byte per pixel.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// `width * height` grey levels.
    pub pixels: &'a [u8],
}

/// What the detector is configured with (`[camera_v4l]` of the rig file).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectSettings {
    /// Grey level above which a pixel belongs to a blob.
    pub threshold: u8,
    /// Smallest accepted blob, px.
    pub min_area_px: u32,
    /// Largest accepted blob, px.
    pub max_area_px: u32,
}

/// The marker found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Centroid column, px (pixel `u` has its centre at `u`), weighted by
    /// `level - threshold`.
    pub u: f64,
    /// Centroid row, px.
    pub v: f64,
    /// Pixels in the blob.
    pub area_px: u32,
    /// Blobs above the threshold in the frame (1 for a clean view).
    pub blobs: u32,
}

/// Why no marker was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DetectError {
    /// The pixel buffer does not hold `width * height` bytes.
    #[error("frame of {got} bytes, expected {want}")]
    Size {
        /// Bytes given.
        got: usize,
        /// `width * height`.
        want: usize,
    },
    /// No blob within the area limits.
    #[error("no marker in the frame")]
    NotFound,
}

/// Finds the marker: the 8-connected blob of pixels above the threshold, with an area within
/// the limits, of the largest summed brightness above the threshold; its centroid weighted by
/// `level - threshold` is sub-pixel accurate for a blurred spot.
pub fn find_marker(frame: &Gray<'_>, s: &DetectSettings) -> Result<Blob, DetectError> {
    let (w, h) = (frame.width, frame.height);
    let want = w.saturating_mul(h);
    if frame.pixels.len() != want {
        return Err(DetectError::Size {
            got: frame.pixels.len(),
            want,
        });
    }
    let mut seen = vec![false; want];
    let mut stack = Vec::new();
    let mut best: Option<(f64, Blob)> = None;
    let mut blobs = 0u32;
    let t = s.threshold;
    for start in 0..want {
        if seen[start] || frame.pixels[start] <= t {
            continue;
        }
        blobs += 1;
        seen[start] = true;
        stack.push(start);
        let (mut area, mut sw, mut su, mut sv) = (0u32, 0.0f64, 0.0f64, 0.0f64);
        while let Some(i) = stack.pop() {
            let (u, v) = (i % w, i / w);
            let wgt = f64::from(frame.pixels[i] - t);
            area += 1;
            sw += wgt;
            su += wgt * u as f64;
            sv += wgt * v as f64;
            for dv in -1i64..=1 {
                for du in -1i64..=1 {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if nu < 0 || nv < 0 || nu >= w as i64 || nv >= h as i64 {
                        continue;
                    }
                    let j = nv as usize * w + nu as usize;
                    if !seen[j] && frame.pixels[j] > t {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if area < s.min_area_px || area > s.max_area_px || sw <= 0.0 {
            continue;
        }
        let blob = Blob {
            u: su / sw,
            v: sv / sw,
            area_px: area,
            blobs: 0,
        };
        if best.is_none_or(|(b, _)| sw > b) {
            best = Some((sw, blob));
        }
    }
    best.map(|(_, b)| Blob { blobs, ..b })
        .ok_or(DetectError::NotFound)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A synthetic frame: background noise-free at `bg`, a Gaussian spot of peak `peak` and
    /// standard deviation `sigma` px centred at (u0, v0).
    pub(crate) fn spot(w: usize, h: usize, spots: &[(f64, f64, f64, f64)], bg: u8) -> Vec<u8> {
        let mut px = vec![bg; w * h];
        for v in 0..h {
            for u in 0..w {
                let mut level = f64::from(bg);
                for &(u0, v0, sigma, peak) in spots {
                    let r2 = (u as f64 - u0).powi(2) + (v as f64 - v0).powi(2);
                    level += peak * (-r2 / (2.0 * sigma * sigma)).exp();
                }
                px[v * w + u] = level.round().clamp(0.0, 255.0) as u8;
            }
        }
        px
    }

    fn settings() -> DetectSettings {
        DetectSettings {
            threshold: 100,
            min_area_px: 4,
            max_area_px: 2000,
        }
    }

    /// The weighted centroid of a blurred spot at a sub-pixel position is within 0.05 px of it.
    #[test]
    fn centroid_is_sub_pixel_accurate_on_a_synthetic_spot() {
        for &(u0, v0) in &[(40.3, 22.7), (10.5, 50.25), (63.9, 5.1)] {
            let px = spot(80, 60, &[(u0, v0, 1.8, 200.0)], 20);
            let b = find_marker(
                &Gray {
                    width: 80,
                    height: 60,
                    pixels: &px,
                },
                &settings(),
            )
            .expect("found");
            assert!(
                (b.u - u0).abs() < 0.05 && (b.v - v0).abs() < 0.05,
                "{b:?} vs ({u0}, {v0})"
            );
            assert_eq!(b.blobs, 1);
        }
    }

    /// A reflection smaller than min_area and a brighter-but-huge lamp are ignored; among
    /// valid blobs the brightest wins.
    #[test]
    fn blobs_outside_the_area_limits_are_ignored() {
        let mut s = settings();
        s.max_area_px = 200;
        let mut px = spot(
            80,
            60,
            &[(20.0, 20.0, 2.0, 200.0), (60.0, 40.0, 0.3, 250.0)],
            10,
        );
        // A big bright lamp in a corner (600 px).
        for v in 0..20 {
            for u in 50..80 {
                px[v * 80 + u] = 255;
            }
        }
        let b = find_marker(
            &Gray {
                width: 80,
                height: 60,
                pixels: &px,
            },
            &s,
        )
        .expect("found");
        assert!(
            (b.u - 20.0).abs() < 0.05 && (b.v - 20.0).abs() < 0.05,
            "{b:?}"
        );
        assert_eq!(b.blobs, 3);
    }

    #[test]
    fn empty_and_malformed_frames_are_errors() {
        let px = vec![0u8; 80 * 60];
        let g = Gray {
            width: 80,
            height: 60,
            pixels: &px,
        };
        assert_eq!(find_marker(&g, &settings()), Err(DetectError::NotFound));
        let g = Gray {
            width: 80,
            height: 61,
            pixels: &px,
        };
        assert_eq!(
            find_marker(&g, &settings()),
            Err(DetectError::Size {
                got: 4800,
                want: 4880
            })
        );
    }
}
