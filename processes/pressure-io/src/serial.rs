//! The `serial` backend: writes each applied pressure set to the valve microcontroller as a
//! command frame (`softarm::rig::serial`, specified in README.md) and reads its replies with
//! the measured pressures on a reader thread: the [`Valves`] of the pressure-io node.
//!
//! Faults. When no valid reply has arrived for `reply_timeout_ms` (the device stopped
//! answering, the cable is out, garbage only), the link is in fault: [`SerialBackend::write`]
//! reports it, pressure-io then writes only its safe pressures (flagged safe in the frame) and
//! publishes `FLAG_DEVICE_FAULT`; the fault is logged once and counted, and it clears when
//! valid replies come back. A write that would block (the device does not read) loses that
//! frame (counted) instead of stalling the control loop. The firmware's own deadline
//! (`device_fallback_ms`, sent in every frame) covers a host that stops writing.
//!
//! Status and sequence (issue 15, item 5). Every reply's status bits are counted (fallback,
//! regulator fault, clamped by the device) and each rising edge is logged once. A regulator
//! fault is a device fault: only safe pressures are written while replies carry the bit. The
//! fallback bit on the first reply is expected (the device powers up in its fallback and
//! reports it in its first reply once 100 ms passed without a command) and logged at INFO;
//! later ones are the device's deadline expiring (WARN). Each reply's `seq` must answer a
//! command sent and come after the previous reply's (replies may skip lost commands): a
//! duplicate, one going backwards or one for a command never sent is counted and logged
//! (the first, then the count at exit).

use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Context, bail};
use nix::fcntl::OFlag;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{self, BaudRate, SetArg};
use softarm::msg::CHAMBERS;
use softarm::node::{ValveReport, Valves};
use softarm::pipeline::monotonic_ns;
use softarm::rig::config::SerialSettings;
use softarm::rig::serial::{
    self as proto, CMD_FLAG_SAFE, DecoderCounts, Frame, FrameDecoder, KIND_COMMAND, KIND_REPLY,
    STATUS_CLAMPED, STATUS_FALLBACK, STATUS_REGULATOR_FAULT,
};

/// How far a reply's `seq` may lag the last command sent (commands in flight), frames.
const SEQ_WINDOW: u16 = 256;

/// What the reader thread last learned from the device.
#[derive(Debug, Clone, Copy, Default)]
struct LinkStatus {
    /// `CLOCK_MONOTONIC` of the last valid reply, ns.
    last_reply_ns: Option<u64>,
    /// Its measured pressures, Pa.
    measured_pa: [f64; CHAMBERS],
    /// Its status bits.
    status: u8,
    /// The device's count of rejected frames.
    device_bad_frames: u16,
    /// Valid replies.
    replies: u64,
    /// What the stream decoder skipped.
    decoder: DecoderCounts,
    /// The `seq` of the last command sent (set before the frame is written).
    sent_seq: Option<u16>,
    /// The `seq` of the last reply.
    reply_seq: Option<u16>,
    /// Replies with the status bits set: fallback, regulator fault, clamped.
    fallback_replies: u64,
    regulator_fault_replies: u64,
    clamped_replies: u64,
    /// Replies whose `seq` is a duplicate, goes backwards or answers no command sent.
    seq_errors: u64,
}

impl LinkStatus {
    /// Takes one valid reply `f` received at `now_ns`: its measurement, status bits (counted,
    /// rising edges logged) and sequence number (checked).
    fn take_reply(&mut self, f: &Frame, now_ns: u64) {
        let first = self.replies == 0;
        self.last_reply_ns = Some(now_ns);
        for (m, u) in self.measured_pa.iter_mut().zip(f.pressures_hpa) {
            *m = proto::units_to_pa(u);
        }
        let rising = f.flags & !self.status;
        if f.flags & STATUS_FALLBACK != 0 {
            self.fallback_replies += 1;
            if first {
                tracing::info!(
                    "valve controller: first reply reports its power-up fallback (expected)"
                );
            } else if rising & STATUS_FALLBACK != 0 {
                tracing::warn!(
                    "valve controller: its own deadline expired, fallback pressures were active"
                );
            }
        }
        if f.flags & STATUS_REGULATOR_FAULT != 0 {
            self.regulator_fault_replies += 1;
            if rising & STATUS_REGULATOR_FAULT != 0 {
                tracing::error!(
                    "valve controller: a regulator reports a fault: writing safe pressures"
                );
            }
        } else if self.status & STATUS_REGULATOR_FAULT != 0 {
            tracing::info!("valve controller: regulator fault cleared");
        }
        if f.flags & STATUS_CLAMPED != 0 {
            self.clamped_replies += 1;
            if rising & STATUS_CLAMPED != 0 {
                tracing::warn!("valve controller: it clamped a set-point to its own limits");
            }
        }
        // A bad reply's `seq` is not taken as the previous one: the next good reply is
        // judged against the last good one.
        if let Some(why) = seq_error(self.sent_seq, self.reply_seq, f.seq) {
            self.seq_errors += 1;
            if self.seq_errors == 1 {
                tracing::warn!(
                    seq = f.seq,
                    sent = ?self.sent_seq,
                    previous = ?self.reply_seq,
                    "valve controller: reply {why} (counted; the first is logged)"
                );
            }
        } else {
            self.reply_seq = Some(f.seq);
        }
        self.status = f.flags;
        self.device_bad_frames = f.extra;
        self.replies += 1;
    }
}

/// What is wrong with a reply's `seq` (modulo 2^16), given the last command sent and the
/// previous reply: `None` if it answers a command sent within [`SEQ_WINDOW`] and comes after
/// the previous reply.
fn seq_error(sent: Option<u16>, previous: Option<u16>, seq: u16) -> Option<&'static str> {
    let Some(sent) = sent else {
        return Some("before any command was sent");
    };
    // How many commands back from the last sent one it answers.
    if sent.wrapping_sub(seq) >= SEQ_WINDOW {
        return Some("answers no command sent");
    }
    match previous {
        Some(p) if seq == p => Some("repeats the previous reply's seq"),
        // Behind the previous one (within half the range; a jump forward over commands whose
        // replies were lost, e.g. after the device was silent, is fine).
        Some(p) if p.wrapping_sub(seq) < 0x8000 => Some("goes backwards"),
        _ => None,
    }
}

/// The link's counters, logged at exit.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinkStats {
    /// Command frames written.
    pub sent: u64,
    /// Frames lost because the device did not read (write would block) or a write failed.
    pub lost: u64,
    /// Valid replies received.
    pub replies: u64,
    /// Bytes skipped by the decoder (garbage, cut frames).
    pub skipped_bytes: u64,
    /// Candidate reply frames with a bad CRC or kind.
    pub bad_frames: u64,
    /// Times the link went into fault.
    pub faults: u64,
    /// The device's own count of rejected frames.
    pub device_bad_frames: u16,
    /// Replies reporting the device's fallback.
    pub fallback_replies: u64,
    /// Replies reporting a regulator fault.
    pub regulator_fault_replies: u64,
    /// Replies reporting a set-point clamped by the device.
    pub clamped_replies: u64,
    /// Replies with a bad `seq` (duplicate, backwards, for no command sent).
    pub seq_errors: u64,
}

/// The serial link to the valve controller.
pub struct SerialBackend {
    port: File,
    status: Arc<Mutex<LinkStatus>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    seq: u16,
    fallback_ms: u16,
    reply_timeout_ns: u64,
    /// Time of the oldest write not answered yet.
    unanswered_since_ns: Option<u64>,
    /// Writes since the last reply.
    unanswered_writes: u64,
    fault: bool,
    stats: LinkStats,
}

fn baud_rate(baud: u32) -> anyhow::Result<BaudRate> {
    Ok(match baud {
        9600 => BaudRate::B9600,
        19200 => BaudRate::B19200,
        38400 => BaudRate::B38400,
        57600 => BaudRate::B57600,
        115_200 => BaudRate::B115200,
        230_400 => BaudRate::B230400,
        460_800 => BaudRate::B460800,
        500_000 => BaudRate::B500000,
        921_600 => BaudRate::B921600,
        1_000_000 => BaudRate::B1000000,
        2_000_000 => BaudRate::B2000000,
        other => bail!(
            "baud {other} is not supported: use 9600, 19200, 38400, 57600, 115200, 230400, \
             460800, 500000, 921600, 1000000 or 2000000"
        ),
    })
}

/// Opens `path` as a raw serial port (no echo, no line editing, 8N1) at `baud`, non-blocking.
pub fn open_port(path: &Path, baud: u32) -> anyhow::Result<File> {
    let port = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags((OFlag::O_NOCTTY | OFlag::O_NONBLOCK).bits())
        .open(path)
        .with_context(|| format!("opening the serial device {}", path.display()))?;
    let mut t = termios::tcgetattr(port.as_fd())
        .with_context(|| format!("{} is not a serial device (tcgetattr)", path.display()))?;
    termios::cfmakeraw(&mut t);
    termios::cfsetspeed(&mut t, baud_rate(baud)?).context("setting the baud rate")?;
    termios::tcsetattr(port.as_fd(), SetArg::TCSANOW, &t).context("configuring the port")?;
    termios::tcflush(port.as_fd(), termios::FlushArg::TCIOFLUSH).context("flushing the port")?;
    Ok(port)
}

fn reader(mut port: File, status: Arc<Mutex<LinkStatus>>, stop: Arc<AtomicBool>) {
    let mut decoder = FrameDecoder::new();
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        // Wait for bytes (100 ms at most, to see the stop flag).
        let mut fds = [PollFd::new(port.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(100u8)) {
            Ok(0) => continue,
            Ok(_) => {}
            Err(nix::errno::Errno::EINTR) => continue,
            Err(e) => {
                tracing::error!(error = %e, "serial reader: poll failed; reader stopped");
                return;
            }
        }
        let n = match port.read(&mut buf) {
            Ok(0) => {
                // Hang-up (the device went away): wait before looking again.
                std::thread::sleep(std::time::Duration::from_millis(50));
                continue;
            }
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => {
                continue;
            }
            Err(e) => {
                tracing::warn!(error = %e, "serial reader: read failed");
                std::thread::sleep(std::time::Duration::from_millis(50));
                continue;
            }
        };
        let frames = decoder.push(&buf[..n]);
        let now = monotonic_ns();
        let Ok(mut s) = status.lock() else { return };
        for f in frames.iter().filter(|f| f.kind == KIND_REPLY) {
            s.take_reply(f, now);
        }
        s.decoder = decoder.counts;
    }
}

impl SerialBackend {
    /// Opens the device of `settings` and starts the reader thread.
    pub fn open(settings: &SerialSettings) -> anyhow::Result<Self> {
        let port = open_port(Path::new(&settings.device), settings.baud)?;
        let status = Arc::new(Mutex::new(LinkStatus::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let reader_port = port
            .try_clone()
            .context("cloning the serial port's handle")?;
        let (st, sp) = (Arc::clone(&status), Arc::clone(&stop));
        let reader = std::thread::Builder::new()
            .name("serial-reader".into())
            .spawn(move || reader(reader_port, st, sp))
            .context("starting the serial reader thread")?;
        Ok(Self {
            port,
            status,
            stop,
            reader: Some(reader),
            seq: 0,
            fallback_ms: settings.device_fallback_ms,
            reply_timeout_ns: (settings.reply_timeout_ms * 1e6) as u64,
            unanswered_since_ns: None,
            unanswered_writes: 0,
            fault: false,
            stats: LinkStats::default(),
        })
    }

    /// Updates and returns the fault state at `now_ns`: the device answers every frame, so it
    /// is silent if writes have gone unanswered for longer than the reply timeout (at least
    /// two: one lost reply before a pause of the commands is a lost frame, not a fault); and
    /// it is in fault while its last reply reports a regulator fault. Logs the change into and
    /// out of the silence once each (the reader logs the regulator's).
    pub fn poll_fault(&mut self, now_ns: u64) -> bool {
        let s = self.status.lock().map(|s| *s).unwrap_or_default();
        if let (Some(t0), Some(r)) = (self.unanswered_since_ns, s.last_reply_ns)
            && r >= t0
        {
            self.unanswered_since_ns = None;
            self.unanswered_writes = 0;
        }
        let waited = self
            .unanswered_since_ns
            .map_or(0, |t0| now_ns.saturating_sub(t0));
        let silent = self.unanswered_writes >= 2 && waited > self.reply_timeout_ns;
        if silent && !self.fault {
            self.stats.faults += 1;
            tracing::warn!(
                silent_ms = waited as f64 * 1e-6,
                replies = s.replies,
                "valve controller not answering: device fault, writing safe pressures"
            );
        } else if !silent && self.fault {
            tracing::info!("valve controller answering again: fault cleared");
        }
        self.fault = silent;
        self.stats.replies = s.replies;
        self.stats.skipped_bytes = s.decoder.skipped_bytes;
        self.stats.bad_frames = s.decoder.bad_frames;
        self.stats.device_bad_frames = s.device_bad_frames;
        self.stats.fallback_replies = s.fallback_replies;
        self.stats.regulator_fault_replies = s.regulator_fault_replies;
        self.stats.clamped_replies = s.clamped_replies;
        self.stats.seq_errors = s.seq_errors;
        silent || s.status & STATUS_REGULATOR_FAULT != 0
    }

    /// Writes one set of pressures (already within limits; `safe` marks the host's safe
    /// state) at `now_ns`, and reports the device's last measurement and the link's state.
    pub fn write(
        &mut self,
        pressures_pa: &[f64; CHAMBERS],
        safe: bool,
        now_ns: u64,
    ) -> ValveReport {
        let mut hpa = [0u16; CHAMBERS];
        for (u, p) in hpa.iter_mut().zip(pressures_pa) {
            *u = proto::pa_to_units(*p);
        }
        let frame = proto::encode(&Frame {
            kind: KIND_COMMAND,
            flags: if safe { CMD_FLAG_SAFE } else { 0 },
            seq: self.seq,
            pressures_hpa: hpa,
            extra: self.fallback_ms,
        });
        // The reader checks each reply against the last command sent: set it before writing.
        if let Ok(mut s) = self.status.lock() {
            s.sent_seq = Some(self.seq);
        }
        self.seq = self.seq.wrapping_add(1);
        let silent = self.poll_fault(now_ns);
        match self.port.write(&frame) {
            Ok(n) if n == frame.len() => self.stats.sent += 1,
            Ok(_) | Err(_) => self.stats.lost += 1,
        }
        if self.unanswered_since_ns.is_none() {
            self.unanswered_since_ns = Some(now_ns);
        }
        self.unanswered_writes += 1;
        let s = self.status.lock().map(|s| *s).unwrap_or_default();
        ValveReport {
            measured_pa: s.measured_pa,
            device_fault: silent,
            device_fallback: s.status & STATUS_FALLBACK != 0,
        }
    }

    /// The link's counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}

impl Valves for SerialBackend {
    fn write(&mut self, pressures_pa: &[f64; CHAMBERS], safe: bool, now_ns: u64) -> ValveReport {
        SerialBackend::write(self, pressures_pa, safe, now_ns)
    }

    fn poll_fault(&mut self, now_ns: u64) -> bool {
        SerialBackend::poll_fault(self, now_ns)
    }

    fn log_summary(&self) {
        let s = self.stats();
        tracing::info!(
            sent = s.sent,
            lost = s.lost,
            replies = s.replies,
            skipped_bytes = s.skipped_bytes,
            bad_frames = s.bad_frames,
            faults = s.faults,
            device_bad_frames = s.device_bad_frames,
            fallback_replies = s.fallback_replies,
            regulator_fault_replies = s.regulator_fault_replies,
            clamped_replies = s.clamped_replies,
            seq_errors = s.seq_errors,
            "serial link"
        );
    }
}

impl Drop for SerialBackend {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reply must answer a command sent (within the window) and come after the previous
    /// reply, modulo 2^16; replies may skip commands (lost frames).
    #[test]
    fn reply_sequence_numbers_are_checked_across_the_wrap() {
        assert_eq!(seq_error(Some(10), None, 10), None);
        assert_eq!(
            seq_error(Some(10), Some(7), 9),
            None,
            "a skipped reply is fine"
        );
        assert!(seq_error(None, None, 0).is_some(), "nothing sent yet");
        assert!(seq_error(Some(10), Some(9), 9).is_some(), "duplicate");
        assert!(seq_error(Some(10), Some(9), 8).is_some(), "backwards");
        assert!(
            seq_error(Some(10), Some(9), 11).is_some(),
            "ahead of the last sent"
        );
        assert!(
            seq_error(Some(10), None, 10u16.wrapping_sub(SEQ_WINDOW)).is_some(),
            "too old"
        );
        // Across the wrap.
        assert_eq!(seq_error(Some(2), Some(u16::MAX), 1), None);
        assert_eq!(seq_error(Some(0), Some(u16::MAX - 1), u16::MAX), None);
        assert!(
            seq_error(Some(2), Some(1), u16::MAX).is_some(),
            "backwards across the wrap"
        );
    }

    fn reply(seq: u16, flags: u8) -> Frame {
        Frame {
            kind: KIND_REPLY,
            flags,
            seq,
            pressures_hpa: [5000; CHAMBERS],
            extra: 3,
        }
    }

    /// Every reply's status bits are counted, a bad `seq` too; the measurement and the
    /// device's bad-frame count are kept.
    #[test]
    fn status_bits_and_bad_sequence_numbers_are_counted() {
        let mut s = LinkStatus {
            sent_seq: Some(0),
            ..LinkStatus::default()
        };
        s.take_reply(&reply(0, STATUS_FALLBACK), 1);
        for k in 1..=10u16 {
            s.sent_seq = Some(k);
            s.take_reply(
                &reply(k, STATUS_REGULATOR_FAULT | STATUS_CLAMPED),
                u64::from(k),
            );
        }
        s.take_reply(&reply(10, 0), 20);
        assert_eq!(s.fallback_replies, 1);
        assert_eq!(s.regulator_fault_replies, 10);
        assert_eq!(s.clamped_replies, 10);
        assert_eq!(s.seq_errors, 1, "the repeated seq 10");
        assert_eq!(s.replies, 12);
        assert_eq!(s.measured_pa, [5e5; CHAMBERS]);
        assert_eq!(s.device_bad_frames, 3);
        assert_eq!(s.status, 0);
    }
}
