//! The V4L2 capture loop (cargo feature `v4l`): grey frames from the USB camera, the marker in
//! each, mapped to the plane and published.

use std::time::Duration;

use anyhow::{Context, bail};
use softarm::msg::MarkerSample;
use softarm::pipeline;
use softarm::rig::config::CameraV4lSettings;
use softarm::services::{MarkerService, Sender};
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use softarm_camera_v4l::detect::{DetectSettings, Gray, find_marker};
use softarm_camera_v4l::homography::to_plane;

/// Captures until a stop request; returns (frames, markers published).
pub fn run(s: &CameraV4lSettings, out: &Sender<MarkerService>) -> anyhow::Result<(u64, u64)> {
    let dev = Device::with_path(&s.device).with_context(|| format!("opening {}", s.device))?;
    let mut fmt = dev.format().context("reading the camera's format")?;
    fmt.width = s.width;
    fmt.height = s.height;
    fmt.fourcc = FourCC::new(b"GREY");
    let fmt = dev
        .set_format(&fmt)
        .context("setting the camera's format")?;
    let yuyv = match &fmt.fourcc.repr {
        b"GREY" => false,
        b"YUYV" => true,
        other => bail!(
            "{} delivers {}, not GREY or YUYV",
            s.device,
            String::from_utf8_lossy(other)
        ),
    };
    let _ = dev.set_params(&v4l::video::capture::Parameters::with_fps(s.fps));
    let (w, h) = (fmt.width as usize, fmt.height as usize);
    let mut stream =
        Stream::with_buffers(&dev, Type::VideoCapture, 4).context("mapping capture buffers")?;
    stream.set_timeout(Duration::from_secs(1));
    let detect = DetectSettings {
        threshold: s.threshold,
        min_area_px: s.min_area_px,
        max_area_px: s.max_area_px,
    };
    let homography = s.homography();
    let latency_ns = (s.capture_latency_ms * 1e6) as u64;
    let mut grey = vec![0u8; w * h];
    let (mut frames, mut seq, mut missed) = (0u64, 0u64, 0u64);
    while !pipeline::stop_requested() {
        let (buf, meta) = stream
            .next()
            .context("the camera delivered no frame within 1 s")?;
        let now = pipeline::monotonic_ns();
        frames += 1;
        let pixels: &[u8] = if yuyv {
            for (g, px) in grey.iter_mut().zip(buf.chunks_exact(2)) {
                *g = px[0];
            }
            &grey
        } else {
            buf.get(..w * h)
                .context("a frame shorter than width x height")?
        };
        // The driver's stamp is CLOCK_MONOTONIC for UVC cameras; fall back to the dequeue
        // time minus the configured latency if it is not plausible.
        let stamp = (meta.timestamp.sec as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(meta.timestamp.usec as u64 * 1000);
        let t_capture = if stamp > 0 && stamp <= now && now - stamp < 1_000_000_000 {
            stamp
        } else {
            now.saturating_sub(latency_ns)
        };
        let found = find_marker(
            &Gray {
                width: w,
                height: h,
                pixels,
            },
            &detect,
        )
        .ok()
        .and_then(|b| to_plane(&homography, b.u, b.v));
        let Some((x, z)) = found else {
            missed += 1;
            if missed == 1 {
                tracing::warn!("no marker in a frame (counted from now on)");
            }
            continue;
        };
        out.send(MarkerSample::new(
            seq,
            pipeline::monotonic_ns(),
            u64::from(meta.sequence),
            t_capture,
            [x, s.plane_y_m, z],
        ))?;
        seq += 1;
    }
    tracing::info!(frames, published = seq, missed, "capture stopped");
    Ok((frames, seq))
}
