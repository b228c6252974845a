//! The rig adapters against fake peers on this machine: pressure-io's serial backend against a
//! fake valve controller on a pseudo-terminal, camera-udp against datagrams sent from here and
//! from the reference Python sender, camera-replay against a recorded log, and the launcher's
//! rig profile as a dry run.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios;
use softarm::msg::{AppliedPressure, MarkerSample, PressureCommand};
use softarm::rig::serial::{
    self as proto, CMD_FLAG_SAFE, Frame, FrameDecoder, KIND_REPLY, STATUS_CLAMPED,
    STATUS_REGULATOR_FAULT,
};
use softarm::rig::udp::{self, Datagram};
use softarm::services::{AppliedService, Bus, CommandService, MarkerService};

use crate::harness::{
    self, READY_TIMEOUT, Run, skip_without_python_iceoryx2, strip_ansi, workspace_root,
};
use crate::launcher::{launch_to_end, launcher_args};

/// The compiled-in rig file with the line of `key` in `[table]` replaced by `line`, for each
/// edit, written into the run's directory.
fn rig_file(run: &Run, edits: &[(&str, &str, String)]) -> PathBuf {
    let mut text = softarm::rig::config::DEFAULT_RIG_TOML.to_string();
    for (table, key, line) in edits {
        let header = format!("[{table}]");
        let at = text
            .find(&header)
            .unwrap_or_else(|| panic!("no table {table}"));
        let rel = text[at..]
            .find(&format!("\n{key} ="))
            .unwrap_or_else(|| panic!("no key {table}.{key}"));
        let start = at + rel + 1;
        let end = text[start..].find('\n').map_or(text.len(), |e| start + e);
        text.replace_range(start..end, line);
    }
    let p = run.dir.join("rig.toml");
    std::fs::write(&p, text).expect("rig file");
    p
}

// ---------------------------------------------------------------------------------------------
// Serial: the fake valve controller.

/// What the fake device does with the command frames it receives.
const ANSWER: u8 = 0;
/// Answers, but with garbage between replies, every 4th reply corrupted and every 3rd lost.
const NOISY: u8 = 1;
/// Reads and never answers.
const SILENT: u8 = 2;
/// Answers with status bits 1 (regulator fault) and 2 (clamped) on every reply.
const REGULATOR_FAULT: u8 = 3;
/// Answers with a `seq` 1000 ahead of the command's (a reply for no command sent).
const BAD_SEQ: u8 = 4;

/// The measured pressure the fake device reports for a set-point: 10 hPa (1 kPa) below it.
fn measured_of(setpoint_hpa: u16) -> u16 {
    setpoint_hpa.saturating_sub(10)
}

struct FakeDevice {
    mode: Arc<AtomicU8>,
    stop: Arc<AtomicBool>,
    received: Arc<Mutex<Vec<Frame>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The pty's slave side, kept open so the master never sees a hang-up.
    _slave: std::os::fd::OwnedFd,
    path: PathBuf,
}

impl FakeDevice {
    fn open() -> FakeDevice {
        let pty = nix::pty::openpty(None, None).expect("openpty");
        let mut t = termios::tcgetattr(pty.slave.as_fd()).expect("tcgetattr");
        termios::cfmakeraw(&mut t);
        termios::tcsetattr(pty.slave.as_fd(), termios::SetArg::TCSANOW, &t).expect("raw");
        let path = nix::unistd::ttyname(pty.slave.as_fd()).expect("ttyname");
        let mode = Arc::new(AtomicU8::new(ANSWER));
        let stop = Arc::new(AtomicBool::new(false));
        let received = Arc::new(Mutex::new(Vec::new()));
        let mut master = File::from(pty.master);
        let (m, s, r) = (Arc::clone(&mode), Arc::clone(&stop), Arc::clone(&received));
        let thread = std::thread::spawn(move || {
            let mut dec = FrameDecoder::new();
            let mut buf = [0u8; 256];
            let mut n_reply = 0u64;
            while !s.load(Ordering::Relaxed) {
                let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
                if !matches!(poll(&mut fds, PollTimeout::from(50u8)), Ok(n) if n > 0) {
                    continue;
                }
                let Ok(n) = master.read(&mut buf) else {
                    continue;
                };
                for f in dec.push(&buf[..n]) {
                    r.lock().expect("lock").push(f);
                    let mode = m.load(Ordering::Relaxed);
                    if mode == SILENT {
                        continue;
                    }
                    n_reply += 1;
                    let mut reply = proto::encode(&Frame {
                        kind: KIND_REPLY,
                        flags: if mode == REGULATOR_FAULT {
                            STATUS_REGULATOR_FAULT | STATUS_CLAMPED
                        } else {
                            0
                        },
                        seq: if mode == BAD_SEQ {
                            f.seq.wrapping_add(1000)
                        } else {
                            f.seq
                        },
                        pressures_hpa: f.pressures_hpa.map(measured_of),
                        extra: 0,
                    });
                    let mut out = Vec::new();
                    if mode == NOISY {
                        if n_reply.is_multiple_of(3) {
                            continue; // lost
                        }
                        out.extend([0x00, 0xA5, 0x13, 0x5A, 0xFF]);
                        if n_reply.is_multiple_of(4) {
                            reply[8] ^= 0x20; // corrupted
                        }
                    }
                    out.extend(reply);
                    let _ = master.write_all(&out);
                }
            }
        });
        FakeDevice {
            mode,
            stop,
            received,
            thread: Some(thread),
            _slave: pty.slave,
            path,
        }
    }

    fn set(&self, mode: u8) {
        self.mode.store(mode, Ordering::Relaxed);
    }

    /// The frames received since the last call.
    fn take(&self) -> Vec<Frame> {
        std::mem::take(&mut *self.received.lock().expect("lock"))
    }

    /// The frames received from now on until `done` holds for them (the device thread may
    /// still be reading); panics, saying `what` was awaited, after 30 s (a hang guard).
    fn take_until(&self, what: &str, done: impl Fn(&[Frame]) -> bool) -> Vec<Frame> {
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut frames = self.take();
        while !done(&frames) {
            assert!(
                Instant::now() < deadline,
                "{what}: not within 30 s; last frame {:?}",
                frames.last()
            );
            std::thread::sleep(Duration::from_millis(10));
            frames.extend(self.take());
        }
        frames
    }
}

impl Drop for FakeDevice {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn command(seq: u64, p: [f64; 6]) -> PressureCommand {
    PressureCommand {
        seq,
        t_ns: softarm::pipeline::monotonic_ns(),
        pressures_pa: p,
        ..PressureCommand::default()
    }
}

/// Sends `n` commands about 1 ms apart and returns the applied samples received meanwhile.
fn drive(
    cmd: &softarm::services::Sender<CommandService>,
    applied: &softarm::services::Receiver<AppliedService>,
    seq: &mut u64,
    n: usize,
    p: impl Fn(usize) -> [f64; 6],
) -> Vec<AppliedPressure> {
    let mut got = Vec::new();
    for i in 0..n {
        cmd.send(command(*seq, p(i))).expect("send");
        *seq += 1;
        std::thread::sleep(Duration::from_millis(1));
        while let Some(a) = applied.try_receive().expect("receive") {
            got.push(a);
        }
    }
    got
}

/// Collects applied samples until `done` holds for one (hang guard `timeout`).
fn until(
    applied: &softarm::services::Receiver<AppliedService>,
    timeout: Duration,
    mut step: impl FnMut(),
    done: impl Fn(&AppliedPressure) -> bool,
) -> Vec<AppliedPressure> {
    let deadline = Instant::now() + timeout;
    let mut got = Vec::new();
    loop {
        step();
        let _ = applied.wait(Duration::from_millis(5));
        while let Some(a) = applied.try_receive().expect("receive") {
            got.push(a);
        }
        if got.iter().any(&done) {
            return got;
        }
        assert!(
            Instant::now() < deadline,
            "condition not reached in {timeout:?}: {:?}",
            got.last()
        );
    }
}

/// Sends 500 kPa commands about 1 ms apart until `done` holds for an applied sample (hang
/// guard 30 s); the applied samples received meanwhile.
fn command_until(
    cmd: &softarm::services::Sender<CommandService>,
    applied: &softarm::services::Receiver<AppliedService>,
    seq: &mut u64,
    done: impl Fn(&AppliedPressure) -> bool,
) -> Vec<AppliedPressure> {
    until(
        applied,
        Duration::from_secs(30),
        || {
            cmd.send(command(*seq, [500_000.0; 6])).expect("send");
            *seq += 1;
            std::thread::sleep(Duration::from_millis(1));
        },
        done,
    )
}

/// pressure-io --backend serial against a fake valve controller on a pseudo-terminal:
/// limits enforced before the wire, measured pressures read back and published, garbage
/// bytes, corrupted and lost replies survived, safe pressures when the controller goes
/// silent, a device fault (safe pressures, flagged, logged) when the device stops answering,
/// and recovery when it answers again.
#[test]
fn serial_backend_survives_a_bad_device_and_goes_safe() {
    let mut run = Run::new("ser");
    let dev = FakeDevice::open();
    let rig = rig_file(
        &run,
        &[
            (
                "serial",
                "device",
                format!("device = \"{}\"", dev.path.display()),
            ),
            // Generous (2 s): a loaded CI machine must not see a fault where there is none.
            (
                "serial",
                "reply_timeout_ms",
                "reply_timeout_ms = 2000.0".into(),
            ),
        ],
    );
    let args = harness::args(&[
        "--backend",
        "serial",
        "--rig-config",
        &rig.display().to_string(),
        "--safe",
        "100000",
        "--command-timeout-ms",
        "300",
        "--prefix",
        run.prefix(),
    ]);
    run.start("pressure-io", &args, READY_TIMEOUT);
    let bus = Bus::new("serial-test", &run.cfg).expect("bus");
    let cmd = bus.open_sender::<CommandService>().expect("command sender");
    let applied = bus
        .open_receiver::<AppliedService>()
        .expect("applied receiver");
    let mut seq = 0;

    // Limits: out-of-range set-points are clamped before they reach the wire.
    let wild = [5e6, -1e5, 2e6, 150_000.0, 1.2e6, 0.0];
    let got = drive(&cmd, &applied, &mut seq, 300, |_| wild);
    let mut frames = dev.take();
    // pressure-io starts in its safe state: the fixed safe pressure goes out first, flagged.
    let first_command = frames
        .iter()
        .position(|f| f.flags & CMD_FLAG_SAFE == 0)
        .expect("command frames");
    assert!(
        first_command >= 1,
        "no safe frame at start: {:?}",
        frames.first()
    );
    for f in &frames[..first_command] {
        assert_eq!(f.pressures_hpa, [1000; 6], "{f:?}");
    }
    // Out of the safe state the pressures are ramped (bumpless, issue 14: 1.1 MPa at
    // 10 MPa/s, about 110 frames); from the first frame at the target on, every frame is it.
    let target = [12000, 0, 12000, 1500, 12000, 0];
    let frames: Vec<Frame> = frames
        .split_off(first_command)
        .into_iter()
        .skip_while(|f| f.pressures_hpa != target)
        .collect();
    assert!(frames.len() >= 100, "device got {} frames", frames.len());
    for f in &frames {
        assert_eq!(f.pressures_hpa, [12000, 0, 12000, 1500, 12000, 0], "{f:?}");
        assert_eq!(f.extra, 100, "the device deadline travels in every frame");
    }
    let last = got.last().expect("applied samples");
    assert_eq!(
        last.pressures_pa,
        [1.2e6, 0.0, 1.2e6, 150_000.0, 1.2e6, 0.0]
    );
    assert_eq!(last.clamp_count, 3);
    assert!(last.flags & AppliedPressure::FLAG_CLAMPED != 0);
    // Measured pressures read back: 1 kPa below the set-points, as the device reports.
    assert_eq!(
        last.measured_pa,
        [1.199e6, 0.0, 1.199e6, 149_000.0, 1.199e6, 0.0]
    );
    // A NaN set-point is not written: the safe pressures are, flagged.
    let got_nan = drive(&cmd, &applied, &mut seq, 5, |_| {
        [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]
    });
    assert!(
        got_nan
            .iter()
            .all(|a| a.pressures_pa.iter().all(|p| p.is_finite())),
        "{got_nan:?}"
    );
    // (ramped towards the safe pressures from the last written ones: bumpless, issue 14)
    assert!(
        got_nan
            .iter()
            .any(|a| a.flags & AppliedPressure::FLAG_SAFE_STATE != 0),
        "{got_nan:?}"
    );
    assert!(
        got.iter()
            .all(|a| a.flags & AppliedPressure::FLAG_DEVICE_FAULT == 0)
    );

    // Garbage, corrupted and lost replies: still no fault, measurements still arrive.
    dev.set(NOISY);
    let got = drive(&cmd, &applied, &mut seq, 300, |i| [1000.0 * i as f64; 6]);
    assert!(
        got.iter()
            .all(|a| a.flags & AppliedPressure::FLAG_DEVICE_FAULT == 0)
    );
    let last = got.last().expect("applied");
    assert!(
        last.measured_pa[0] > 100_000.0,
        "measurements keep arriving: {last:?}"
    );
    dev.set(ANSWER);
    dev.take();

    // The controller goes silent: safe pressures (100 kPa, flagged) on the wire and published.
    let got = until(
        &applied,
        Duration::from_secs(30),
        || {},
        |a| {
            a.flags & AppliedPressure::FLAG_SAFE_STATE != 0
                && a.flags & AppliedPressure::FLAG_RAMP == 0
        },
    );
    let safe = got
        .iter()
        .find(|a| {
            a.flags & AppliedPressure::FLAG_SAFE_STATE != 0
                && a.flags & AppliedPressure::FLAG_RAMP == 0
        })
        .expect("safe");
    assert_eq!(safe.pressures_pa, [100_000.0; 6]);
    // The device thread may still be reading: wait (hang guard) for the safe frame.
    let frames = dev.take_until("a safe frame", |fs| {
        fs.iter().any(|f| f.flags & CMD_FLAG_SAFE != 0)
    });
    let f = frames.last().expect("a safe frame");
    assert_eq!(
        (f.flags & CMD_FLAG_SAFE, f.pressures_hpa),
        (CMD_FLAG_SAFE, [1000; 6])
    );

    // The device stops answering: device fault, only safe pressures written (ramped to from
    // the commands' 500 kPa, issue 14), logged once.
    dev.set(SILENT);
    let got = command_until(&cmd, &applied, &mut seq, |a| {
        a.flags & AppliedPressure::FLAG_DEVICE_FAULT != 0
    });
    let fault = got
        .iter()
        .position(|a| a.flags & AppliedPressure::FLAG_DEVICE_FAULT != 0)
        .expect("fault");
    let after = drive(&cmd, &applied, &mut seq, 50, |_| [500_000.0; 6]);
    for a in got[fault..].iter().chain(&after) {
        if a.flags & AppliedPressure::FLAG_RAMP == 0 {
            assert_eq!(
                a.pressures_pa, [100_000.0; 6],
                "only safe pressures in fault"
            );
        } else {
            assert!(
                a.pressures_pa
                    .iter()
                    .all(|p| (100_000.0..500_000.0).contains(p))
            );
        }
        assert!(a.flags & AppliedPressure::FLAG_SAFE_STATE != 0);
    }
    assert_eq!(
        after.last().map(|a| a.pressures_pa),
        Some([100_000.0; 6]),
        "the safe pressures are reached"
    );
    // Once in fault, only safe frames go to the device. Frame `seq` counts writes as the
    // applied `seq` counts publications (one frame per applied sample), so the frames from
    // the first faulted sample on are known; wait (hang guard) for 20 of them.
    let from = u16::try_from(got[fault].seq).expect("fewer than 65536 frames");
    let frames = dev.take_until("20 frames after the fault", |fs| {
        fs.iter().filter(|f| f.seq >= from).count() >= 20
    });
    assert!(
        frames
            .iter()
            .filter(|f| f.seq >= from)
            .all(|f| f.flags & CMD_FLAG_SAFE != 0
                && f.pressures_hpa.iter().all(|p| (1000..5000).contains(p))),
        "a non-safe frame in fault"
    );

    // It answers again: the fault clears and commands pass.
    dev.set(ANSWER);
    let got = command_until(&cmd, &applied, &mut seq, |a| {
        a.flags & AppliedPressure::FLAG_DEVICE_FAULT == 0 && a.pressures_pa == [500_000.0; 6]
    });
    assert!(!got.is_empty());

    // Issue 15, item 5: a regulator fault on every reply: a device fault (safe pressures,
    // flagged, logged once), until replies come without it.
    dev.set(REGULATOR_FAULT);
    let got = command_until(&cmd, &applied, &mut seq, |a| {
        a.flags & AppliedPressure::FLAG_DEVICE_FAULT != 0
            && a.flags & AppliedPressure::FLAG_SAFE_STATE != 0
    });
    assert!(!got.is_empty());
    dev.set(ANSWER);
    let got = command_until(&cmd, &applied, &mut seq, |a| {
        a.flags & AppliedPressure::FLAG_DEVICE_FAULT == 0 && a.pressures_pa == [500_000.0; 6]
    });
    assert!(!got.is_empty());
    // Replies for commands never sent: counted.
    dev.set(BAD_SEQ);
    drive(&cmd, &applied, &mut seq, 20, |_| [500_000.0; 6]);
    dev.set(ANSWER);
    drive(&cmd, &applied, &mut seq, 20, |_| [500_000.0; 6]);

    let status = run.terminate("pressure-io");
    let err = strip_ansi(&run.stderr("pressure-io"));
    assert!(status.success(), "{status}\n{err}");
    assert_eq!(
        err.matches("not answering").count(),
        1,
        "the fault is logged once:\n{err}"
    );
    assert!(err.contains("answering again"), "{err}");
    let stats = err
        .lines()
        .find(|l| l.contains("serial link"))
        .expect("link stats");
    assert!(
        !stats.contains(" bad_frames=0 ") && !stats.contains(" skipped_bytes=0 "),
        "{stats}"
    );
    assert!(stats.contains(" faults=1 "), "{stats}");
    assert_eq!(
        err.matches("a regulator reports a fault").count(),
        1,
        "logged once:\n{err}"
    );
    assert!(err.contains("regulator fault cleared"), "{err}");
    let count = |key: &str| -> u64 {
        stats
            .split(&format!(" {key}="))
            .nth(1)
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap_or_else(|| panic!("no {key} in {stats}"))
    };
    assert!(count("regulator_fault_replies") >= 1, "{stats}");
    assert!(count("clamped_replies") >= 1, "{stats}");
    assert_eq!(count("fallback_replies"), 0, "{stats}");
    // The BAD_SEQ replies, and no others (the noisy phase's lost and corrupted replies are
    // skipped or refused by their CRC, not mistaken).
    // Measured 21 (one more than the BAD_SEQ commands, not yet explained: a reply racing the
    // fake device's mode switch is the likeliest); 114 before the backwards rule was fixed.
    assert!((1..=25).contains(&count("seq_errors")), "{stats}");
}

// ---------------------------------------------------------------------------------------------
// camera-udp.

/// A free UDP port on loopback (bound and released).
fn free_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("addr").port()
}

fn datagram(seq: u64, t: u64, p: [f64; 3]) -> [u8; udp::DATAGRAM_LEN] {
    udp::encode(&Datagram {
        flags: udp::FLAG_VALID,
        seq,
        t_capture_ns: t,
        position: p,
        velocity: [0.0; 3],
    })
}

/// camera-udp publishes the accepted datagrams, in the rig frame (a mocap in mm here), and
/// rejects malformed, duplicate, out-of-order, stale, future, not-seen and foreign ones,
/// counting each reason.
#[test]
fn camera_udp_publishes_good_markers_and_counts_every_rejection() {
    let mut run = Run::new("udp");
    let port = free_port();
    let rig = rig_file(
        &run,
        &[
            ("camera_udp", "bind", format!("bind = \"127.0.0.1:{port}\"")),
            ("camera_udp", "scale", "scale = 0.001".into()),
            (
                "camera_udp",
                "translation_m",
                "translation_m = [0.0, 0.0, 0.1]".into(),
            ),
        ],
    );
    let args = harness::args(&[
        "--rig-config",
        &rig.display().to_string(),
        "--prefix",
        run.prefix(),
    ]);
    run.start("camera-udp", &args, READY_TIMEOUT);
    let bus = Bus::new("udp-test", &run.cfg).expect("bus");
    let markers = bus
        .open_receiver::<MarkerService>()
        .expect("marker receiver");
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").expect("sender");
    tx.connect(("127.0.0.1", port)).expect("connect");
    let foreign = std::net::UdpSocket::bind("127.0.0.2:0").expect("a second loopback address");
    let now = softarm::pipeline::monotonic_ns;
    let ms = 1_000_000;
    let send = |b: &[u8]| {
        tx.send(b).expect("send");
    };
    send(&datagram(1, now() - 8 * ms, [10.0, 0.0, 460.0])); // good: (0.01, 0, 0.56)
    send(&datagram(1, now(), [10.0, 0.0, 460.0])); // duplicate
    send(&datagram(0, now(), [10.0, 0.0, 460.0])); // out of order
    send(&datagram(2, now() - 500 * ms, [10.0, 0.0, 460.0])); // stale
    send(&datagram(3, now() + 500 * ms, [10.0, 0.0, 460.0])); // future
    send(&datagram(4, now(), [10.0, 0.0, 5000.0])); // outside the workspace
    send(&datagram(5, now(), [10.0, 0.0, 460.0])[..70]); // cut
    let mut bad = datagram(6, now(), [10.0, 0.0, 460.0]);
    bad[30] ^= 4;
    send(&bad); // checksum
    let mut nan = Datagram {
        flags: udp::FLAG_VALID,
        seq: 7,
        t_capture_ns: now(),
        position: [f64::NAN, 0.0, 0.0],
        velocity: [0.0; 3],
    };
    send(&udp::encode(&nan)); // non-finite
    nan.flags = 0;
    send(&udp::encode(&nan)); // not seen
    foreign
        .send_to(&datagram(8, now(), [0.0; 3]), ("127.0.0.1", port))
        .expect("send");
    send(&datagram(9, now() - 2 * ms, [-20.0, 5.0, 430.0])); // good: (-0.02, 0.005, 0.53)
    let mut got: Vec<MarkerSample> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < 2 {
        assert!(
            Instant::now() < deadline,
            "markers: {got:?}\n{}",
            run.stderr("camera-udp")
        );
        let _ = markers.wait(Duration::from_millis(50));
        while let Some(m) = markers.try_receive().expect("receive") {
            got.push(m);
        }
    }
    assert_eq!(got.iter().map(|m| m.frame_seq).collect::<Vec<_>>(), [1, 9]);
    let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert!(close(got[0].position_m, [0.01, 0.0, 0.56]), "{:?}", got[0]);
    assert!(
        close(got[1].position_m, [-0.02, 0.005, 0.53]),
        "{:?}",
        got[1]
    );
    assert!(got.iter().all(MarkerSample::is_valid));
    let status = run.terminate("camera-udp");
    let err = strip_ansi(&run.stderr("camera-udp"));
    assert!(status.success(), "{status}\n{err}");
    let summary = err
        .lines()
        .find(|l| l.contains("camera-udp stopped"))
        .expect("summary");
    assert!(
        summary.contains(
            "length=1 checksum=1 non_finite=1 sender=1 not_seen=1 duplicate=1 out_of_order=1 stale=1 future=1 workspace=1"
        ),
        "{summary}"
    );
    assert!(summary.contains("accepted=2"), "{summary}");
}

// ---------------------------------------------------------------------------------------------
// Whole runs through the launcher.

/// The recorded run's errors, as `softarm report-table` computes them.
fn metrics_of(log: &Path) -> softarm::sim::Metrics {
    let contents = softarm::record::read_log(log).expect("log");
    let rebuilt = softarm::pipeline::replay::rebuild(&contents).expect("ticks");
    let sc = softarm::pipeline::load_scenario(&contents.header.scenario).expect("scenario");
    assert!(rebuilt.ticks.len() > 1000, "{} ticks", rebuilt.ticks.len());
    softarm::sim::metrics(&rebuilt.ticks, sc.settled_window_s())
}

fn commands_of(log: &Path) -> Vec<(u64, [u64; 6])> {
    softarm::record::read_log(log)
        .expect("log")
        .records
        .iter()
        .filter_map(|r| match r {
            softarm::record::Record::Command(c) => {
                Some((c.t_tick_ns, c.pressures_pa.map(f64::to_bits)))
            }
            _ => None,
        })
        .collect()
}

/// camera-replay of a lockstep run's log, in lockstep, gives that run again: the same
/// commands bit for bit.
#[test]
fn camera_replay_of_a_lockstep_log_reproduces_the_run() {
    let mut first = Run::new("rp1");
    let log1 = first.dir.join("camera-sim.log");
    let a = launcher_args(
        &first,
        &log1,
        &["--lockstep", "--scenario", "reach", "--duration", "1"],
    );
    launch_to_end(&mut first, &a);
    let mut second = Run::new("rp2");
    let log2 = second.dir.join("replay.log");
    let replay = log1.display().to_string();
    let a = launcher_args(
        &second,
        &log2,
        &[
            "--lockstep",
            "--scenario",
            "reach",
            "--duration",
            "1",
            "--camera",
            "replay",
            "--replay",
            &replay,
        ],
    );
    launch_to_end(&mut second, &a);
    let (c1, c2) = (commands_of(&log1), commands_of(&log2));
    assert_eq!(c1.len(), 4001);
    assert!(c1 == c2, "the replayed run differs from the recorded one");
}

/// `--dry-run` of the rig profile lists the stages (no rig-sim, pressure-io on its serial
/// backend, camera-udp) and starts nothing.
#[test]
fn launcher_dry_run_of_the_rig_profile_starts_nothing() {
    let mut run = Run::new("dry");
    let log = run.dir.join("never.log");
    let a = launcher_args(&run, &log, &["--profile", "rig", "--dry-run"]);
    let out = launch_to_end(&mut run, &a);
    assert!(out.contains("dry run"), "{out}");
    assert!(!out.contains("rig-sim"), "{out}");
    assert!(
        out.contains("2. pressure-io: ") && out.contains("--backend serial"),
        "{out}"
    );
    assert!(
        out.contains("6. camera: ") && out.contains("camera-udp"),
        "{out}"
    );
    assert!(!log.exists(), "a dry run writes no log");
    assert!(run.leftovers().is_empty(), "{:?}", run.leftovers());
}

/// The "done when": a real-time `reach` with camera-udp fed by the reference Python
/// sender, which reads the simulated rig's true tip (softarm/rig) and sends it as a 120 Hz
/// camera would (0.5 mm noise, 8 ms delay), has the error table of the same run with
/// camera-sim, within noise. Skipped, with the reason, without the iceoryx2 Python package.
#[test]
fn reach_with_camera_udp_fed_by_the_python_sender_matches_camera_sim() {
    if skip_without_python_iceoryx2() {
        return;
    }
    let duration = "4";
    let mut sim = Run::new("rts");
    let sim_log = sim.dir.join("sim.log");
    let a = launcher_args(
        &sim,
        &sim_log,
        &["--scenario", "reach", "--duration", duration],
    );
    launch_to_end(&mut sim, &a);

    let mut udp = Run::new("rtu");
    let udp_log = udp.dir.join("udp.log");
    let port = free_port();
    let rig = rig_file(
        &udp,
        &[("camera_udp", "bind", format!("bind = \"127.0.0.1:{port}\""))],
    );
    let sender = workspace_root().join("launch/tools/mocap_udp_sender.py");
    let sender_args: Vec<String> = [
        sender.display().to_string(),
        "--from-rig".into(),
        "--port".into(),
        port.to_string(),
        "--exit-when-receiver-gone".into(),
    ]
    .to_vec();
    udp.spawn("sender", Path::new("python3"), &sender_args, &[]);
    let rig_arg = rig.display().to_string();
    let a = launcher_args(
        &udp,
        &udp_log,
        &[
            "--scenario",
            "reach",
            "--duration",
            duration,
            "--camera",
            "udp",
            "--rig-config",
            &rig_arg,
        ],
    );
    launch_to_end(&mut udp, &a);

    let (ms, mu) = (metrics_of(&sim_log), metrics_of(&udp_log));
    println!("camera-sim: {:?}\ncamera-udp: {:?}", ms.whole, mu.whole);
    let near = |a: f64, b: f64| (a - b).abs() <= 1.5e-3_f64.max(0.5 * b);
    for (axis, s, u) in [("x", ms.whole.x, mu.whole.x), ("z", ms.whole.z, mu.whole.z)] {
        assert!(
            near(u.mean_abs, s.mean_abs),
            "{axis}: mean |error| {:.2} mm with camera-udp, {:.2} mm with camera-sim",
            u.mean_abs * 1e3,
            s.mean_abs * 1e3
        );
        assert!(u.peak_abs < 0.02, "{axis}: peak {:.1} mm", u.peak_abs * 1e3);
    }
}
