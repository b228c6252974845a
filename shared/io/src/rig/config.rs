//! The rig's settings file (`launch/rig.toml`): which camera the `rig` profile runs, the
//! motion-capture receiver, the USB camera and the serial link to the valve controller.
//!
//! Read with `deny_unknown_fields` and validated once; an error names the file, the key and
//! the allowed range ([`crate::config::Validator`]), like `launch/arm.toml`.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::udp::{FilterSettings, RigTransform, TimeBase};
use crate::config::{RangeResult, Result, Validator, parse_toml, read_file};

/// The project's default rig file, compiled in.
pub const DEFAULT_RIG_TOML: &str = include_str!("../../../../launch/rig.toml");

/// Camera processes the launcher knows by name.
pub const CAMERA_NAMES: [&str; 4] = ["sim", "udp", "replay", "v4l"];

/// `[launch]`: what the `rig` profile starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchSettings {
    /// Camera of the rig profile: `udp`, `v4l`, `replay` (or `sim`), or an executable's path.
    pub camera: String,
}

/// Clock of the capture stamps of the datagrams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UdpClock {
    /// The host's `CLOCK_MONOTONIC` (a sender on this machine).
    Monotonic,
    /// The sender's own clock (mapped by the least delayed datagram).
    Sender,
}

/// `[camera_udp]`: the motion-capture receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraUdpSettings {
    /// Address and port to bind, e.g. `127.0.0.1:9870`. Loopback unless a lab names an
    /// interface's address (or `0.0.0.0`) here.
    pub bind: String,
    /// Senders accepted (IP addresses); empty: any sender that reaches the socket.
    pub allowed_senders: Vec<String>,
    /// `monotonic` or `sender`.
    pub clock: UdpClock,
    /// With `clock = "sender"`: the sender's smallest capture-to-arrival latency, ms.
    pub transport_latency_ms: f64,
    /// Datagrams older than this at arrival are rejected, ms.
    pub max_age_ms: f64,
    /// Capture stamps up to this far after the arrival are tolerated, ms.
    pub future_tolerance_ms: f64,
    /// Metres per sender unit (0.001 for mm).
    pub scale: f64,
    /// Rotation from the sender's frame to the base frame, rows (orthonormal, det +1).
    pub rotation: [[f64; 3]; 3],
    /// Base-frame position of the sender's origin, m.
    pub translation_m: [f64; 3],
    /// Lower corner of the accepted box in the base frame, m.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the accepted box in the base frame, m.
    pub workspace_max_m: [f64; 3],
    /// Backward sequence numbers in a row after which the sender is taken as restarted.
    pub resync_after: u32,
}

/// `[camera_v4l]`: the USB camera looking at the xoz plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraV4lSettings {
    /// The V4L2 device.
    pub device: String,
    /// Frame width, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// Frame rate asked of the camera, Hz.
    pub fps: u32,
    /// Grey level above which a pixel belongs to the marker (0-255).
    pub threshold: u8,
    /// Smallest marker blob, px.
    pub min_area_px: u32,
    /// Largest marker blob, px.
    pub max_area_px: u32,
    /// Homography from image pixels (u, v, 1) to the plane's (x, z, 1), rows; from
    /// `camera-v4l calibrate`.
    pub homography: [[f64; 3]; 3],
    /// The y of the plane in the base frame, m.
    pub plane_y_m: f64,
    /// Exposure mid-point to buffer dequeue, ms (subtracted from the dequeue time).
    pub capture_latency_ms: f64,
}

/// `[serial]`: the link to the valve microcontroller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialSettings {
    /// The serial device, e.g. `/dev/ttyACM0`.
    pub device: String,
    /// Baud rate (ignored by USB CDC devices; 460800 or more for 1 kHz frames on a UART).
    pub baud: u32,
    /// Without a valid reply for this long the device is taken as not answering, ms.
    pub reply_timeout_ms: f64,
    /// The device's own deadline, sent in every command: without a valid command for this
    /// long the firmware goes to its fallback pressures, ms.
    pub device_fallback_ms: u16,
}

/// The whole of `launch/rig.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSettings {
    /// `[launch]`.
    pub launch: LaunchSettings,
    /// `[camera_udp]`.
    pub camera_udp: CameraUdpSettings,
    /// `[camera_v4l]`.
    pub camera_v4l: CameraV4lSettings,
    /// `[serial]`.
    pub serial: SerialSettings,
}

fn matrix(rows: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| rows[i][j])
}

impl RigSettings {
    /// Parses and validates rig settings from TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let s: RigSettings = parse_toml(text, path)?;
        s.validate().map_err(|e| e.in_file(path))?;
        Ok(s)
    }

    /// Reads, parses and validates a rig file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_toml_str(&read_file(path)?, path)
    }

    /// The file given, or the compiled-in `launch/rig.toml`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self> {
        match path {
            Some(p) => Self::load(p),
            None => Self::from_toml_str(DEFAULT_RIG_TOML, Path::new("launch/rig.toml")),
        }
    }

    /// Checks every value against its range (the file loader adds the file).
    pub fn validate(&self) -> RangeResult<()> {
        let v = Validator::new("launch");
        let c = &self.launch.camera;
        v.require(
            "camera",
            CAMERA_NAMES.contains(&c.as_str()) || c.contains('/'),
            format!("\"{c}\""),
            "one of sim, udp, replay, v4l, or an executable's path (containing `/`)",
        )?;
        let u = &self.camera_udp;
        let v = Validator::new("camera_udp");
        v.require(
            "bind",
            u.bind.parse::<SocketAddr>().is_ok(),
            format!("\"{}\"", u.bind),
            "an address and port, e.g. \"127.0.0.1:9870\"",
        )?;
        for (i, a) in u.allowed_senders.iter().enumerate() {
            v.require(
                &format!("allowed_senders[{i}]"),
                a.parse::<IpAddr>().is_ok(),
                format!("\"{a}\""),
                "an IP address, e.g. \"127.0.0.1\"",
            )?;
        }
        v.within("transport_latency_ms", u.transport_latency_ms, 0.0, 1000.0)?;
        v.within("max_age_ms", u.max_age_ms, 0.1, 10_000.0)?;
        v.within("future_tolerance_ms", u.future_tolerance_ms, 0.0, 1000.0)?;
        v.within("scale", u.scale, 1e-9, 1e9)?;
        let r = matrix(&u.rotation);
        let orthonormal = r.iter().all(|x| x.is_finite())
            && (r.transpose() * r - Matrix3::identity()).amax() < 1e-6
            && (r.determinant() - 1.0).abs() < 1e-6;
        v.require(
            "rotation",
            orthonormal,
            format!("{:?}", u.rotation),
            "a rotation matrix (orthonormal rows within 1e-6, determinant +1)",
        )?;
        for i in 0..3 {
            v.within(
                &format!("translation_m[{i}]"),
                u.translation_m[i],
                -100.0,
                100.0,
            )?;
            v.within(
                &format!("workspace_min_m[{i}]"),
                u.workspace_min_m[i],
                -100.0,
                100.0,
            )?;
            v.within(
                &format!("workspace_max_m[{i}]"),
                u.workspace_max_m[i],
                u.workspace_min_m[i],
                100.0,
            )?;
        }
        v.count("resync_after", u.resync_after as usize, 1, 100_000)?;
        let c = &self.camera_v4l;
        let v = Validator::new("camera_v4l");
        v.count("width", c.width as usize, 16, 8192)?;
        v.count("height", c.height as usize, 16, 8192)?;
        v.count("fps", c.fps as usize, 1, 1000)?;
        v.count("threshold", usize::from(c.threshold), 1, 254)?;
        v.count("min_area_px", c.min_area_px as usize, 1, 1_000_000)?;
        v.count(
            "max_area_px",
            c.max_area_px as usize,
            c.min_area_px as usize,
            (c.width as usize) * (c.height as usize),
        )?;
        let h = matrix(&c.homography);
        v.require(
            "homography",
            h.iter().all(|x| x.is_finite()) && h.determinant().abs() > 1e-18,
            format!("{:?}", c.homography),
            "an invertible 3x3 matrix of finite numbers",
        )?;
        v.within("plane_y_m", c.plane_y_m, -10.0, 10.0)?;
        v.within("capture_latency_ms", c.capture_latency_ms, 0.0, 1000.0)?;
        let s = &self.serial;
        let v = Validator::new("serial");
        v.require(
            "device",
            !s.device.is_empty(),
            "\"\"",
            "a device path, e.g. \"/dev/ttyACM0\"",
        )?;
        v.count("baud", s.baud as usize, 1200, 12_000_000)?;
        v.within("reply_timeout_ms", s.reply_timeout_ms, 1.0, 10_000.0)?;
        v.count(
            "device_fallback_ms",
            usize::from(s.device_fallback_ms),
            5,
            60_000,
        )?;
        Ok(())
    }
}

impl CameraUdpSettings {
    /// The bind address (validated).
    pub fn bind_addr(&self) -> SocketAddr {
        self.bind
            .parse()
            .unwrap_or_else(|_| SocketAddr::from(([127, 0, 0, 1], 9870)))
    }

    /// The allowed senders (validated); empty means any.
    pub fn allowed(&self) -> Vec<IpAddr> {
        self.allowed_senders
            .iter()
            .filter_map(|a| a.parse().ok())
            .collect()
    }

    /// The filter's settings.
    pub fn filter(&self) -> FilterSettings {
        let ms = |x: f64| (x * 1e6).round().max(0.0) as u64;
        FilterSettings {
            time_base: match self.clock {
                UdpClock::Monotonic => TimeBase::Monotonic,
                UdpClock::Sender => TimeBase::Sender {
                    latency_ns: ms(self.transport_latency_ms),
                },
            },
            max_age_ns: ms(self.max_age_ms),
            future_tolerance_ns: ms(self.future_tolerance_ms),
            transform: RigTransform {
                rotation: matrix(&self.rotation),
                translation_m: Vector3::from(self.translation_m),
                scale: self.scale,
            },
            workspace_min_m: Vector3::from(self.workspace_min_m),
            workspace_max_m: Vector3::from(self.workspace_max_m),
            resync_after: self.resync_after,
        }
    }
}

impl CameraV4lSettings {
    /// The homography as a matrix.
    pub fn homography(&self) -> Matrix3<f64> {
        matrix(&self.homography)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compiled_in_rig_file_is_valid_and_binds_to_loopback() {
        let s = RigSettings::load_or_default(None).expect("launch/rig.toml");
        assert!(s.camera_udp.bind_addr().ip().is_loopback());
        assert_eq!(s.camera_udp.allowed(), vec![IpAddr::from([127, 0, 0, 1])]);
        assert_eq!(s.launch.camera, "udp");
    }

    fn with(replace: &str, by: &str) -> String {
        assert!(DEFAULT_RIG_TOML.contains(replace), "{replace}");
        DEFAULT_RIG_TOML.replacen(replace, by, 1)
    }

    /// Unknown keys, wrong types and out-of-range values are refused with file, key and range.
    #[test]
    fn bad_rig_files_are_refused_naming_file_key_and_range() {
        let p = Path::new("my-rig.toml");
        let cases = [
            (
                with("[serial]", "[serial]\nspeed = 3"),
                "unknown field `speed`",
            ),
            (with("scale = 1.0", "scale = \"mm\""), "scale"),
            (
                with("max_age_ms = 50.0", "max_age_ms = 0.0"),
                "key `camera_udp.max_age_ms` = 0 is out of range: must be in [0.1, 10000]",
            ),
            (
                with("bind = \"127.0.0.1:9870\"", "bind = \"localhost\""),
                "camera_udp.bind",
            ),
            (
                with(
                    "allowed_senders = [\"127.0.0.1\"]",
                    "allowed_senders = [\"me\"]",
                ),
                "camera_udp.allowed_senders[0]",
            ),
            (
                with("[0.0, 1.0, 0.0],", "[0.0, 2.0, 0.0],"),
                "camera_udp.rotation",
            ),
            (
                with("reply_timeout_ms = 20.0", "reply_timeout_ms = -1.0"),
                "serial.reply_timeout_ms",
            ),
            (
                with("camera = \"udp\"", "camera = \"webcam\""),
                "launch.camera",
            ),
        ];
        for (text, want) in cases {
            let e = RigSettings::from_toml_str(&text, p)
                .expect_err(want)
                .to_string();
            assert!(e.contains("my-rig.toml") && e.contains(want), "{e}");
        }
    }
}
