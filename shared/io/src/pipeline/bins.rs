//! Where the pipeline's process binaries are: their names in the launcher's start order
//! ([`STAGES`]) and the directory they were built into ([`bin_dir`]), for every program that
//! starts them (the launcher, `softarm bench`, the integration tests).

use std::path::{Path, PathBuf};

/// Where the camera's frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CameraSource {
    /// The simulated camera (`camera-sim`).
    Sim,
    /// Motion capture over UDP (`camera-udp`).
    Udp,
    /// Replay of a recorded run (`camera-replay`).
    Replay,
    /// A USB camera (`camera-v4l`).
    V4l,
}

/// A stage of the pipeline: the binary that runs it, its name in the launcher, whether it is
/// on the critical path (frame -> command) and when the launcher stops it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The recorder (`recorder`).
    Recorder,
    /// The simulated rig (`rig-sim`).
    RigSim,
    /// Pressure I/O (`pressure-io`).
    PressureIo,
    /// The feedforward (`feedforward`).
    Feedforward,
    /// The sliding mode controller (`smc`).
    Smc,
    /// The estimator (`estimator`).
    Estimator,
    /// A camera (`camera-*`; the launcher calls it `camera`).
    Camera(CameraSource),
}

impl Stage {
    /// The simulated pipeline's stages in the order the launcher starts them: consumers before
    /// producers on the critical path, so that nothing is published before its reader is
    /// there.
    pub const SIM: [Stage; 7] = [
        Stage::Recorder,
        Stage::RigSim,
        Stage::PressureIo,
        Stage::Feedforward,
        Stage::Smc,
        Stage::Estimator,
        Stage::Camera(CameraSource::Sim),
    ];

    /// The order the launcher stops stages in: the control chain first, so that pressure-io
    /// sees the commands stop and writes its safe pressures; then (after a pause)
    /// pressure-io, rig-sim, and the recorder last, so that it records every last sample.
    pub const STOP_ORDER: [Stage; 7] = [
        Stage::Camera(CameraSource::Sim),
        Stage::Estimator,
        Stage::Smc,
        Stage::Feedforward,
        Stage::PressureIo,
        Stage::RigSim,
        Stage::Recorder,
    ];

    /// The binary's name.
    pub const fn binary(self) -> &'static str {
        match self {
            Stage::Recorder => "recorder",
            Stage::RigSim => "rig-sim",
            Stage::PressureIo => "pressure-io",
            Stage::Feedforward => "feedforward",
            Stage::Smc => "smc",
            Stage::Estimator => "estimator",
            Stage::Camera(CameraSource::Sim) => "camera-sim",
            Stage::Camera(CameraSource::Udp) => "camera-udp",
            Stage::Camera(CameraSource::Replay) => "camera-replay",
            Stage::Camera(CameraSource::V4l) => "camera-v4l",
        }
    }

    /// The stage's name in the launcher (every camera is `camera`).
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Camera(_) => "camera",
            other => other.binary(),
        }
    }

    /// Whether the stage is on the critical path (camera, estimator, smc, pressure-io).
    pub const fn is_critical(self) -> bool {
        matches!(
            self,
            Stage::Camera(_) | Stage::Estimator | Stage::Smc | Stage::PressureIo
        )
    }

    /// Whether the launcher stops the stage before the pause (the control chain).
    pub const fn stops_first(self) -> bool {
        matches!(
            self,
            Stage::Camera(_) | Stage::Estimator | Stage::Smc | Stage::Feedforward
        )
    }

    /// The stage of a launcher name or a binary name.
    pub fn from_name(name: &str) -> Option<Stage> {
        const ALL: [Stage; 10] = [
            Stage::Recorder,
            Stage::RigSim,
            Stage::PressureIo,
            Stage::Feedforward,
            Stage::Smc,
            Stage::Estimator,
            Stage::Camera(CameraSource::Sim),
            Stage::Camera(CameraSource::Udp),
            Stage::Camera(CameraSource::Replay),
            Stage::Camera(CameraSource::V4l),
        ];
        ALL.into_iter()
            .find(|s| s.binary() == name || s.name() == name)
    }
}

/// The binaries of the simulated pipeline's stages in the order the launcher starts them
/// ([`Stage::SIM`]).
pub const STAGES: [&str; 7] = [
    Stage::SIM[0].binary(),
    Stage::SIM[1].binary(),
    Stage::SIM[2].binary(),
    Stage::SIM[3].binary(),
    Stage::SIM[4].binary(),
    Stage::SIM[5].binary(),
    Stage::SIM[6].binary(),
];

/// Errors of finding the directory of the process binaries.
#[derive(Debug, thiserror::Error)]
pub enum BinDirError {
    /// The operating system did not give the path of the running executable.
    #[error(
        "cannot find the directory of the process binaries: the path of the running executable \
         (they are looked for beside it) is unknown: {0}"
    )]
    NoExecutable(#[source] std::io::Error),
    /// The executable's path has no directory above it.
    #[error(
        "cannot find the directory of the process binaries: the executable {} (they are looked \
         for beside it) has no parent directory",
        .0.display()
    )]
    NoParent(PathBuf),
}

/// The directory of the process binaries as seen from the running executable: see
/// [`bin_dir_of`].
///
/// # Errors
/// [`BinDirError`] when the executable's path is unknown or has no parent.
pub fn bin_dir() -> Result<PathBuf, BinDirError> {
    let exe = std::env::current_exe().map_err(BinDirError::NoExecutable)?;
    bin_dir_of(&exe)
}

/// The directory of the process binaries for the executable `exe`: the directory `exe` is in
/// (cargo builds every binary of the workspace into `target/<profile>/`), or the one above it
/// when that is cargo's `deps` directory, where test and bench executables are
/// (`target/<profile>/deps/<name>-<hash>`).
///
/// ```
/// # use std::path::Path;
/// # use softarm::pipeline::bin_dir_of;
/// let dir = bin_dir_of(Path::new("/w/target/release/softarm-launch")).expect("a directory");
/// assert_eq!(dir, Path::new("/w/target/release"));
/// ```
///
/// # Errors
/// [`BinDirError::NoParent`] when `exe` has no parent directory.
pub fn bin_dir_of(exe: &Path) -> Result<PathBuf, BinDirError> {
    let dir = exe
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .ok_or_else(|| BinDirError::NoParent(exe.to_path_buf()))?;
    match dir.parent() {
        Some(up) if dir.file_name().is_some_and(|n| n == "deps") => Ok(up.to_path_buf()),
        _ => Ok(dir.to_path_buf()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every stage is found by its launcher name and its binary; the critical path and the
    /// stop order are those the launcher and the CPU placement rely on.
    #[test]
    fn stages_are_found_by_name_and_binary() {
        for s in Stage::SIM {
            assert_eq!(Stage::from_name(s.binary()), Some(s));
        }
        assert_eq!(
            Stage::from_name("camera"),
            Some(Stage::Camera(CameraSource::Sim))
        );
        assert_eq!(
            Stage::from_name("camera-udp"),
            Some(Stage::Camera(CameraSource::Udp))
        );
        assert_eq!(Stage::from_name("cam"), None);
        let critical: Vec<_> = Stage::SIM.iter().filter(|s| s.is_critical()).collect();
        assert_eq!(critical.len(), 4);
        let first: Vec<_> = Stage::STOP_ORDER
            .iter()
            .take_while(|s| s.stops_first())
            .collect();
        assert_eq!(first.len(), 4, "the control chain stops first");
        assert_eq!(Stage::STOP_ORDER.last(), Some(&Stage::Recorder));
        for s in Stage::SIM {
            assert!(Stage::STOP_ORDER.contains(&s), "{s:?} is stopped");
        }
    }

    #[test]
    fn binaries_are_beside_a_process_binary() {
        let dir = bin_dir_of(Path::new("/w/target/release/softarm")).expect("dir");
        assert_eq!(dir, Path::new("/w/target/release"));
        // Only the executable's own directory counts as cargo's `deps`.
        let dir = bin_dir_of(Path::new("/opt/deps/bin/softarm")).expect("dir");
        assert_eq!(dir, Path::new("/opt/deps/bin"));
    }

    #[test]
    fn binaries_are_above_the_deps_directory_of_a_test_executable() {
        let dir = bin_dir_of(Path::new("/w/target/debug/deps/integration-0123abcd")).expect("dir");
        assert_eq!(dir, Path::new("/w/target/debug"));
    }

    #[test]
    fn an_executable_without_a_directory_is_an_error_naming_it() {
        for exe in ["/", "softarm"] {
            let e = bin_dir_of(Path::new(exe)).expect_err("no parent");
            let msg = e.to_string();
            assert!(
                msg.contains("directory of the process binaries") && msg.contains(exe),
                "{msg}"
            );
        }
    }

    #[test]
    fn the_running_executable_has_a_bin_dir_holding_it_or_its_deps_directory() {
        let exe = std::env::current_exe().expect("exe");
        let dir = bin_dir().expect("bin dir");
        assert!(
            exe.starts_with(&dir),
            "{} not under {}",
            exe.display(),
            dir.display()
        );
    }
}
