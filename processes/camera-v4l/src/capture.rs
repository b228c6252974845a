//! The V4L2 capture (cargo feature `v4l`): grey frames from the USB camera and the marker in
//! each, mapped to the plane: the source of the process's `ExternalCameraNode`.

use std::time::Duration;

use anyhow::{Context, bail};
use softarm::node::Observation;
use softarm::pipeline;
use softarm::pipeline::driver::{MarkerSource, Sighting};
use softarm::rig::config::CameraV4lSettings;
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use softarm_camera_v4l::detect::{DetectSettings, Gray, find_marker};
use softarm_camera_v4l::homography::to_plane;

/// The camera's frames, each searched for the marker.
pub struct V4lSource {
    // The stream's buffers are mapped from the device: it stays open while they are used.
    _dev: Device,
    stream: Stream<'static>,
    yuyv: bool,
    width: usize,
    height: usize,
    detect: DetectSettings,
    homography: nalgebra::Matrix3<f64>,
    latency_ns: u64,
    plane_y_m: f64,
    grey: Vec<u8>,
    /// Frames captured.
    pub frames: u64,
}

impl V4lSource {
    /// Opens the device of `s` in its format, with 4 mapped buffers and a 1 s frame timeout.
    pub fn open(s: &CameraV4lSettings) -> anyhow::Result<Self> {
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
        let (width, height) = (fmt.width as usize, fmt.height as usize);
        let mut stream =
            Stream::with_buffers(&dev, Type::VideoCapture, 4).context("mapping capture buffers")?;
        stream.set_timeout(Duration::from_secs(1));
        Ok(Self {
            _dev: dev,
            stream,
            yuyv,
            width,
            height,
            detect: DetectSettings {
                threshold: s.threshold,
                min_area_px: s.min_area_px,
                max_area_px: s.max_area_px,
            },
            homography: s.homography(),
            latency_ns: (s.capture_latency_ms * 1e6) as u64,
            plane_y_m: s.plane_y_m,
            grey: vec![0u8; width * height],
            frames: 0,
        })
    }
}

impl MarkerSource for V4lSource {
    fn next_sighting(&mut self) -> Result<Sighting, Box<dyn std::error::Error + Send + Sync>> {
        let (buf, meta) = self
            .stream
            .next()
            .map_err(|e| format!("the camera delivered no frame within 1 s: {e}"))?;
        let now = pipeline::monotonic_ns();
        self.frames += 1;
        let n = self.width * self.height;
        let pixels: &[u8] = if self.yuyv {
            for (g, px) in self.grey.iter_mut().zip(buf.chunks_exact(2)) {
                *g = px[0];
            }
            &self.grey
        } else {
            buf.get(..n).ok_or("a frame shorter than width x height")?
        };
        // The driver's stamp is CLOCK_MONOTONIC for UVC cameras; fall back to the dequeue
        // time minus the configured latency if it is not plausible.
        let stamp = (meta.timestamp.sec as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(meta.timestamp.usec as u64 * 1000);
        let t_capture_ns = if stamp > 0 && stamp <= now && now - stamp < 1_000_000_000 {
            stamp
        } else {
            now.saturating_sub(self.latency_ns)
        };
        let found = find_marker(
            &Gray {
                width: self.width,
                height: self.height,
                pixels,
            },
            &self.detect,
        )
        .ok()
        .and_then(|b| to_plane(&self.homography, b.u, b.v));
        Ok(match found {
            Some((x, z)) => Sighting::Marker(Observation {
                frame_seq: u64::from(meta.sequence),
                t_capture_ns,
                position_m: [x, self.plane_y_m, z],
                velocity_m_s: None,
            }),
            None => Sighting::NoMarker,
        })
    }
}
