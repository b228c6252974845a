//! The serial frame protocol between `pressure-io --backend serial` and the microcontroller
//! that drives the six pressure regulators (`processes/pressure-io/README.md` is the
//! specification the firmware follows).
//!
//! Both directions use one 24-byte frame, little-endian:
//!
//! | offset | size | command (host -> device, kind `C`) | reply (device -> host, kind `R`) |
//! |---:|---:|---|---|
//! | 0 | 2 | sync `A5 5A` | sync `A5 5A` |
//! | 2 | 1 | kind `0x43` | kind `0x52` |
//! | 3 | 1 | flags: bit 0 host in safe state | status: bit 0 device fallback active, bit 1 regulator fault, bit 2 clamped by the device |
//! | 4 | 2 | `seq` (u16, +1 per frame, wraps) | `seq` of the last command applied |
//! | 6 | 12 | six set-points, u16, hPa (100 Pa) | six measured pressures, u16, hPa |
//! | 18 | 2 | `fallback_ms`: the device's own command deadline | `bad_frames`: frames it rejected (wraps) |
//! | 20 | 4 | CRC-32 (IEEE) of bytes 2..20 | CRC-32 (IEEE) of bytes 2..20 |
//!
//! [`encode`] and [`decode`] are pure; [`FrameDecoder`] finds frames in a byte stream with
//! garbage, cut and corrupted frames in it, counting what it skipped.

/// Size of a frame, bytes.
pub const FRAME_LEN: usize = 24;
/// The two sync bytes.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Kind byte of a command (host -> device).
pub const KIND_COMMAND: u8 = b'C';
/// Kind byte of a reply (device -> host).
pub const KIND_REPLY: u8 = b'R';
/// Pressure unit on the wire, Pa (hPa: 0.1 kPa resolution, up to 6.5535 MPa).
pub const PA_PER_UNIT: f64 = 100.0;
/// Command flag bit 0: the host is in its safe state (the set-points are its safe pressures).
pub const CMD_FLAG_SAFE: u8 = 1 << 0;
/// Reply status bit 0: the device's own deadline expired and it holds its fallback pressures.
pub const STATUS_FALLBACK: u8 = 1 << 0;
/// Reply status bit 1: a regulator reports a fault.
pub const STATUS_REGULATOR_FAULT: u8 = 1 << 1;
/// Reply status bit 2: the device clamped a set-point to its own limits.
pub const STATUS_CLAMPED: u8 = 1 << 2;

/// Number of chambers in a frame.
pub const CHANNELS: usize = 6;

/// One frame of either direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// [`KIND_COMMAND`] or [`KIND_REPLY`].
    pub kind: u8,
    /// Command flags or reply status bits.
    pub flags: u8,
    /// Sequence number (a reply echoes the last command it applied).
    pub seq: u16,
    /// Six pressures, hPa (set-points or measurements).
    pub pressures_hpa: [u16; CHANNELS],
    /// `fallback_ms` of a command, `bad_frames` of a reply.
    pub extra: u16,
}

/// Why bytes are not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Not [`FRAME_LEN`] bytes.
    #[error("wrong length")]
    Length,
    /// The first two bytes are not the sync.
    #[error("no sync")]
    Sync,
    /// An unknown kind byte.
    #[error("unknown kind")]
    Kind,
    /// The CRC does not match.
    #[error("bad checksum")]
    Checksum,
}

/// A pressure in Pa as wire units: rounded, clamped to `[0, u16::MAX]` (a NaN gives 0).
pub fn pa_to_units(p: f64) -> u16 {
    if p.is_nan() {
        return 0;
    }
    (p / PA_PER_UNIT).round().clamp(0.0, f64::from(u16::MAX)) as u16
}

/// Wire units as Pa.
pub fn units_to_pa(u: u16) -> f64 {
    f64::from(u) * PA_PER_UNIT
}

/// The bytes of a frame.
pub fn encode(f: &Frame) -> [u8; FRAME_LEN] {
    let mut b = [0u8; FRAME_LEN];
    b[0..2].copy_from_slice(&SYNC);
    b[2] = f.kind;
    b[3] = f.flags;
    b[4..6].copy_from_slice(&f.seq.to_le_bytes());
    for (i, p) in f.pressures_hpa.iter().enumerate() {
        b[6 + 2 * i..8 + 2 * i].copy_from_slice(&p.to_le_bytes());
    }
    b[18..20].copy_from_slice(&f.extra.to_le_bytes());
    let crc = crc32fast::hash(&b[2..20]);
    b[20..24].copy_from_slice(&crc.to_le_bytes());
    b
}

/// Decodes exactly one frame.
pub fn decode(b: &[u8]) -> Result<Frame, FrameError> {
    if b.len() != FRAME_LEN {
        return Err(FrameError::Length);
    }
    if b[0..2] != SYNC {
        return Err(FrameError::Sync);
    }
    if b[2] != KIND_COMMAND && b[2] != KIND_REPLY {
        return Err(FrameError::Kind);
    }
    let crc = u32::from_le_bytes([b[20], b[21], b[22], b[23]]);
    if crc32fast::hash(&b[2..20]) != crc {
        return Err(FrameError::Checksum);
    }
    let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    let mut pressures_hpa = [0u16; CHANNELS];
    for (i, p) in pressures_hpa.iter_mut().enumerate() {
        *p = u16_at(6 + 2 * i);
    }
    Ok(Frame {
        kind: b[2],
        flags: b[3],
        seq: u16_at(4),
        pressures_hpa,
        extra: u16_at(18),
    })
}

/// What a [`FrameDecoder`] skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderCounts {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes dropped while looking for a sync (garbage, cut frames).
    pub skipped_bytes: u64,
    /// Candidate frames with a sync but a bad kind or CRC.
    pub bad_frames: u64,
}

/// Finds frames in a byte stream: after a bad candidate it drops one byte and looks for the
/// next sync, so a garbage burst or a cut frame costs at most the frames it overlaps. Holds
/// at most one frame's bytes between calls.
#[derive(Debug, Clone, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// What was decoded and skipped so far.
    pub counts: DecoderCounts,
}

impl FrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds bytes; returns the frames completed by them, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Frame> {
        let mut out = Vec::new();
        for &byte in bytes {
            self.buf.push(byte);
            self.scan(&mut out);
        }
        out
    }

    fn scan(&mut self, out: &mut Vec<Frame>) {
        loop {
            // Drop bytes until the buffer starts with (a prefix of) the sync.
            let start = match self.buf.len() {
                0 => return,
                1 => usize::from(self.buf[0] != SYNC[0]),
                _ => {
                    if self.buf[0..2] == SYNC {
                        0
                    } else {
                        1
                    }
                }
            };
            if start > 0 {
                self.buf.drain(..start);
                self.counts.skipped_bytes += start as u64;
                continue;
            }
            if self.buf.len() < FRAME_LEN {
                return;
            }
            match decode(&self.buf[..FRAME_LEN]) {
                Ok(f) => {
                    self.counts.frames += 1;
                    self.buf.drain(..FRAME_LEN);
                    out.push(f);
                }
                Err(_) => {
                    self.counts.bad_frames += 1;
                    self.counts.skipped_bytes += 1;
                    self.buf.drain(..1);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn reply(seq: u16, p: u16) -> Frame {
        Frame {
            kind: KIND_REPLY,
            flags: 0,
            seq,
            pressures_hpa: [p, p + 1, p + 2, p + 3, p + 4, p + 5],
            extra: 7,
        }
    }

    #[test]
    fn frame_round_trips_and_has_the_documented_layout() {
        let f = Frame {
            kind: KIND_COMMAND,
            flags: CMD_FLAG_SAFE,
            seq: 0x0102,
            pressures_hpa: [12000, 1, 2, 3, 4, 5],
            extra: 100,
        };
        let b = encode(&f);
        assert_eq!(&b[0..6], &[0xA5, 0x5A, b'C', 1, 0x02, 0x01]);
        assert_eq!(&b[6..8], &12000u16.to_le_bytes());
        assert_eq!(&b[18..20], &100u16.to_le_bytes());
        assert_eq!(decode(&b), Ok(f));
    }

    #[test]
    fn pressures_convert_with_hpa_resolution_and_saturate() {
        assert_eq!(pa_to_units(1.2e6), 12000);
        assert_eq!(pa_to_units(149.9), 1);
        assert_eq!(pa_to_units(-5.0), 0);
        assert_eq!(pa_to_units(f64::NAN), 0);
        assert_eq!(pa_to_units(1e12), u16::MAX);
        assert_eq!(units_to_pa(1500), 150_000.0);
    }

    /// Garbage before, between and inside frames: every intact frame is found, the corrupted
    /// one is not, and the skipped bytes are counted.
    #[test]
    fn decoder_resynchronises_after_garbage_and_corruption() {
        let mut stream = vec![0x00, 0xA5, 0xFF, 0xA5];
        stream.extend(encode(&reply(1, 10)));
        stream.extend([0x5A, 0xA5, 0x5A, 0x13]);
        let mut bad = encode(&reply(2, 20));
        bad[9] ^= 0x40;
        stream.extend(bad);
        stream.extend(&encode(&reply(3, 30))[..10]); // cut
        stream.extend(encode(&reply(4, 40)));
        let mut d = FrameDecoder::new();
        let mut got = Vec::new();
        for chunk in stream.chunks(5) {
            got.extend(d.push(chunk));
        }
        let seqs: Vec<u16> = got.iter().map(|f| f.seq).collect();
        assert_eq!(seqs, [1, 4]);
        assert_eq!(got[1], reply(4, 40));
        assert_eq!(d.counts.frames, 2);
        assert!(d.counts.bad_frames >= 2);
        assert_eq!(
            d.counts.skipped_bytes as usize + 2 * FRAME_LEN,
            stream.len(),
            "every byte is either in a frame or counted as skipped"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(crate::rig::fuzz_cases()))]

        /// Fuzz (random streams): never a panic, every byte accounted for, the buffer stays
        /// below one frame.
        #[test]
        fn random_streams_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
            let mut d = FrameDecoder::new();
            let frames = d.push(&bytes);
            prop_assert_eq!(frames.len() as u64, d.counts.frames);
            prop_assert!(d.buf.len() < FRAME_LEN);
            prop_assert_eq!(
                d.counts.skipped_bytes as usize + frames.len() * FRAME_LEN + d.buf.len(),
                bytes.len()
            );
            let _ = decode(&bytes);
        }

        /// Fuzz (mutated streams of valid frames): one flipped byte loses at most the frames it
        /// touches and never yields a frame that was not sent.
        #[test]
        fn mutated_streams_lose_only_the_touched_frame(
            n in 1usize..8, at in any::<usize>(), flip in 1u8..=255, junk in proptest::collection::vec(any::<u8>(), 0..8),
        ) {
            let sent: Vec<Frame> = (0..n).map(|i| reply(i as u16, 100 * i as u16)).collect();
            let mut stream: Vec<u8> = junk.clone();
            for f in &sent {
                stream.extend(encode(f));
            }
            let i = at % stream.len();
            stream[i] ^= flip;
            let mut d = FrameDecoder::new();
            let got = d.push(&stream);
            for f in &got {
                prop_assert!(sent.contains(f), "a frame that was not sent: {:?}", f);
            }
            prop_assert!(got.len() + 2 >= n, "lost {} of {}", n - got.len(), n);
        }
    }
}
