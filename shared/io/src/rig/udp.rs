//! The marker datagram of `camera-udp` (version 1) and the filter that turns accepted
//! datagrams into marker samples of the rig frame.
//!
//! Layout (76 bytes, little-endian; `processes/camera-udp/README.md` is the specification a
//! lab's sender follows):
//!
//! | offset | size | field | meaning |
//! |---:|---:|---|---|
//! | 0 | 4 | `magic` | ASCII `SAMK` |
//! | 4 | 2 | `version` | 1 |
//! | 6 | 2 | `flags` | bit 0 valid (marker seen), bit 1 velocity present; other bits 0 |
//! | 8 | 8 | `seq` | sender's frame counter, +1 per frame |
//! | 16 | 8 | `t_capture_ns` | capture time, ns (host `CLOCK_MONOTONIC` or the sender's clock) |
//! | 24 | 24 | `position` | `f64` x, y, z in the sender's frame and unit |
//! | 48 | 24 | `velocity` | `f64` x, y, z per second (zero without bit 1) |
//! | 72 | 4 | `crc32` | CRC-32 (IEEE, as zlib's `crc32`) of bytes 0..72 |
//!
//! [`decode`] checks the bytes alone; [`MarkerFilter::accept`] adds what needs history and
//! time: sequence order, age, the transform to the rig frame and the workspace box.

use nalgebra::{Matrix3, Vector3};

/// Size of a version-1 datagram, bytes.
pub const DATAGRAM_LEN: usize = 76;
/// The four magic bytes.
pub const MAGIC: [u8; 4] = *b"SAMK";
/// The datagram version this build reads and writes.
pub const VERSION: u16 = 1;
/// Flag bit 0: the marker was seen and `position` is a measurement.
pub const FLAG_VALID: u16 = 1 << 0;
/// Flag bit 1: `velocity` holds a measurement.
pub const FLAG_HAS_VELOCITY: u16 = 1 << 1;
const KNOWN_FLAGS: u16 = FLAG_VALID | FLAG_HAS_VELOCITY;

/// One decoded datagram, still in the sender's frame, unit and clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Datagram {
    /// Flag bits ([`FLAG_VALID`], [`FLAG_HAS_VELOCITY`]).
    pub flags: u16,
    /// The sender's frame counter.
    pub seq: u64,
    /// Capture time in the sender's clock, ns.
    pub t_capture_ns: u64,
    /// Position, sender's frame and unit.
    pub position: [f64; 3],
    /// Velocity, sender's frame and unit per second (meaningful with [`FLAG_HAS_VELOCITY`]).
    pub velocity: [f64; 3],
}

impl Datagram {
    /// Whether the marker was seen.
    pub fn is_valid(&self) -> bool {
        self.flags & FLAG_VALID != 0
    }

    /// Whether the datagram carries a velocity.
    pub fn has_velocity(&self) -> bool {
        self.flags & FLAG_HAS_VELOCITY != 0
    }
}

/// Why a datagram was not published. Each reason is counted separately ([`RejectCounts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum Reject {
    /// Not [`DATAGRAM_LEN`] bytes.
    #[error("wrong length")]
    Length,
    /// The magic is not `SAMK`.
    #[error("bad magic")]
    Magic,
    /// A version other than [`VERSION`].
    #[error("unsupported version")]
    Version,
    /// The CRC does not match.
    #[error("bad checksum")]
    Checksum,
    /// A flag bit this version does not define.
    #[error("unknown flag bits")]
    Flags,
    /// A non-finite position or velocity.
    #[error("non-finite value")]
    NonFinite,
    /// From a sender not in `allowed_senders`.
    #[error("sender not allowed")]
    Sender,
    /// The marker was not seen in this frame (valid bit clear).
    #[error("marker not seen")]
    NotSeen,
    /// The same sequence number as the last accepted datagram.
    #[error("duplicate")]
    Duplicate,
    /// A sequence number below the last accepted one.
    #[error("out of order")]
    OutOfOrder,
    /// Older than `max_age_ms` when it arrived.
    #[error("stale")]
    Stale,
    /// Captured later than its arrival (beyond `future_tolerance_ms`).
    #[error("from the future")]
    Future,
    /// Outside the configured workspace box after the transform.
    #[error("outside the workspace")]
    Workspace,
}

impl Reject {
    /// Every reason, in the order of [`RejectCounts`].
    pub const ALL: [Reject; 13] = [
        Reject::Length,
        Reject::Magic,
        Reject::Version,
        Reject::Checksum,
        Reject::Flags,
        Reject::NonFinite,
        Reject::Sender,
        Reject::NotSeen,
        Reject::Duplicate,
        Reject::OutOfOrder,
        Reject::Stale,
        Reject::Future,
        Reject::Workspace,
    ];

    /// The reason's name in logs (snake case).
    pub fn name(self) -> &'static str {
        match self {
            Reject::Length => "length",
            Reject::Magic => "magic",
            Reject::Version => "version",
            Reject::Checksum => "checksum",
            Reject::Flags => "flags",
            Reject::NonFinite => "non_finite",
            Reject::Sender => "sender",
            Reject::NotSeen => "not_seen",
            Reject::Duplicate => "duplicate",
            Reject::OutOfOrder => "out_of_order",
            Reject::Stale => "stale",
            Reject::Future => "future",
            Reject::Workspace => "workspace",
        }
    }

    fn index(self) -> usize {
        Reject::ALL.iter().position(|r| *r == self).unwrap_or(0)
    }
}

/// Rejected datagrams by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts([u64; Reject::ALL.len()]);

impl RejectCounts {
    /// Counts one rejection; returns true if it is the first of its reason (log it once).
    pub fn count(&mut self, r: Reject) -> bool {
        let c = &mut self.0[r.index()];
        *c += 1;
        *c == 1
    }

    /// The count of one reason.
    pub fn get(&self, r: Reject) -> u64 {
        self.0[r.index()]
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }

    /// `reason=count` for every non-zero reason, space separated.
    pub fn summary(&self) -> String {
        Reject::ALL
            .iter()
            .filter(|r| self.get(**r) > 0)
            .map(|r| format!("{}={}", r.name(), self.get(*r)))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Decodes one datagram: length, magic, version, checksum, flags and finiteness (a position
/// is checked only when the valid bit is set, a velocity only with its bit).
pub fn decode(bytes: &[u8]) -> Result<Datagram, Reject> {
    if bytes.len() != DATAGRAM_LEN {
        return Err(Reject::Length);
    }
    if bytes[0..4] != MAGIC {
        return Err(Reject::Magic);
    }
    if u16::from_le_bytes([bytes[4], bytes[5]]) != VERSION {
        return Err(Reject::Version);
    }
    let mut crc = [0u8; 4];
    crc.copy_from_slice(&bytes[72..76]);
    if crc32fast::hash(&bytes[..72]) != u32::from_le_bytes(crc) {
        return Err(Reject::Checksum);
    }
    let flags = u16::from_le_bytes([bytes[6], bytes[7]]);
    if flags & !KNOWN_FLAGS != 0 {
        return Err(Reject::Flags);
    }
    let d = Datagram {
        flags,
        seq: u64_at(bytes, 8),
        t_capture_ns: u64_at(bytes, 16),
        position: [f64_at(bytes, 24), f64_at(bytes, 32), f64_at(bytes, 40)],
        velocity: [f64_at(bytes, 48), f64_at(bytes, 56), f64_at(bytes, 64)],
    };
    let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
    if (d.is_valid() && !finite(&d.position)) || (d.has_velocity() && !finite(&d.velocity)) {
        return Err(Reject::NonFinite);
    }
    Ok(d)
}

/// Encodes a datagram (the reference sender's format; used by tests and tools).
pub fn encode(d: &Datagram) -> [u8; DATAGRAM_LEN] {
    let mut b = [0u8; DATAGRAM_LEN];
    b[0..4].copy_from_slice(&MAGIC);
    b[4..6].copy_from_slice(&VERSION.to_le_bytes());
    b[6..8].copy_from_slice(&d.flags.to_le_bytes());
    b[8..16].copy_from_slice(&d.seq.to_le_bytes());
    b[16..24].copy_from_slice(&d.t_capture_ns.to_le_bytes());
    for (i, v) in d.position.iter().chain(d.velocity.iter()).enumerate() {
        b[24 + 8 * i..32 + 8 * i].copy_from_slice(&v.to_le_bytes());
    }
    let crc = crc32fast::hash(&b[..72]);
    b[72..76].copy_from_slice(&crc.to_le_bytes());
    b
}

/// Which clock a datagram's `t_capture_ns` is in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeBase {
    /// The host's `CLOCK_MONOTONIC` (a sender on the same machine, e.g. Python's
    /// `time.monotonic_ns()`): used as it is.
    Monotonic,
    /// The sender's own clock: mapped to the host by the smallest `arrival - capture` offset
    /// seen so far (the least delayed datagram) plus the known transport latency.
    Sender {
        /// The sender's latency from capture to arrival at its fastest, ns.
        latency_ns: u64,
    },
}

/// The rigid transform and scale from the sender's frame to the rig's base frame:
/// `p_rig = scale R p + t`, `v_rig = scale R v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigTransform {
    /// Rotation `R` (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Translation `t`, m.
    pub translation_m: Vector3<f64>,
    /// Metres per sender unit (0.001 for a sender in mm).
    pub scale: f64,
}

impl RigTransform {
    /// The identity transform (sender in the base frame, in metres).
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation_m: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// A point of the sender's frame in the rig frame, m.
    pub fn point(&self, p: &[f64; 3]) -> Vector3<f64> {
        self.rotation * Vector3::from(*p) * self.scale + self.translation_m
    }

    /// A velocity of the sender's frame in the rig frame, m/s.
    pub fn vector(&self, v: &[f64; 3]) -> Vector3<f64> {
        self.rotation * Vector3::from(*v) * self.scale
    }
}

/// What the filter is configured with (from `[camera_udp]` of `launch/rig.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterSettings {
    /// Clock of the capture stamps.
    pub time_base: TimeBase,
    /// Largest accepted age at arrival (arrival minus host capture time), ns.
    pub max_age_ns: u64,
    /// How far a capture stamp may lie after its arrival, ns (clock jitter).
    pub future_tolerance_ns: u64,
    /// Sender frame to rig frame.
    pub transform: RigTransform,
    /// Corners of the accepted box in the rig frame, m.
    pub workspace_min_m: Vector3<f64>,
    /// See `workspace_min_m`.
    pub workspace_max_m: Vector3<f64>,
    /// After this many fresh datagrams in a row whose sequence went backwards, the sender is
    /// taken as restarted and its new sequence accepted.
    pub resync_after: u32,
}

/// An accepted marker in the rig frame and host clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accepted {
    /// The sender's frame counter.
    pub seq: u64,
    /// Capture time, host `CLOCK_MONOTONIC` ns.
    pub t_capture_ns: u64,
    /// Position in the rig frame, m.
    pub position_m: Vector3<f64>,
    /// Velocity in the rig frame, m/s, if the datagram had one.
    pub velocity_m_s: Option<Vector3<f64>>,
}

/// Sequence, age and workspace checks and the transform, with the counts of every rejection.
#[derive(Debug, Clone)]
pub struct MarkerFilter {
    settings: FilterSettings,
    last_seq: Option<u64>,
    backwards: u32,
    min_offset_ns: Option<i128>,
    /// Rejections so far, by reason.
    pub rejects: RejectCounts,
    /// Datagrams accepted so far.
    pub accepted: u64,
    /// Times the sender was taken as restarted.
    pub resyncs: u64,
}

impl MarkerFilter {
    /// A filter that has seen nothing yet.
    pub fn new(settings: FilterSettings) -> Self {
        Self {
            settings,
            last_seq: None,
            backwards: 0,
            min_offset_ns: None,
            rejects: RejectCounts::default(),
            accepted: 0,
            resyncs: 0,
        }
    }

    /// Checks the raw bytes of one datagram that arrived at host time `arrival_ns`
    /// (`CLOCK_MONOTONIC`) and maps an accepted one to the rig frame. A rejection is counted.
    pub fn accept(&mut self, bytes: &[u8], arrival_ns: u64) -> Result<Accepted, Reject> {
        let r = decode(bytes).and_then(|d| self.check(&d, arrival_ns));
        match r {
            Ok(_) => self.accepted += 1,
            Err(e) => {
                self.rejects.count(e);
            }
        }
        r
    }

    /// Counts a rejection made outside the filter (e.g. [`Reject::Sender`]); returns true if it
    /// is the first of its reason.
    pub fn count(&mut self, r: Reject) -> bool {
        self.rejects.count(r)
    }

    fn capture_on_host(&mut self, d: &Datagram, arrival_ns: u64) -> i128 {
        match self.settings.time_base {
            TimeBase::Monotonic => i128::from(d.t_capture_ns),
            TimeBase::Sender { latency_ns } => {
                let offset = i128::from(arrival_ns) - i128::from(d.t_capture_ns);
                let min = self.min_offset_ns.map_or(offset, |m| m.min(offset));
                self.min_offset_ns = Some(min);
                i128::from(d.t_capture_ns) + min - i128::from(latency_ns)
            }
        }
    }

    fn check(&mut self, d: &Datagram, arrival_ns: u64) -> Result<Accepted, Reject> {
        if !d.is_valid() {
            return Err(Reject::NotSeen);
        }
        let capture = self.capture_on_host(d, arrival_ns);
        let age = i128::from(arrival_ns) - capture;
        if age < -i128::from(self.settings.future_tolerance_ns) {
            return Err(Reject::Future);
        }
        if age > i128::from(self.settings.max_age_ns) {
            return Err(Reject::Stale);
        }
        if let Some(last) = self.last_seq {
            if d.seq == last {
                return Err(Reject::Duplicate);
            }
            if d.seq < last {
                self.backwards += 1;
                if self.backwards < self.settings.resync_after.max(1) {
                    return Err(Reject::OutOfOrder);
                }
                self.resyncs += 1;
            }
        }
        let position_m = self.settings.transform.point(&d.position);
        let (lo, hi) = (self.settings.workspace_min_m, self.settings.workspace_max_m);
        let inside = (0..3).all(|i| position_m[i] >= lo[i] && position_m[i] <= hi[i]);
        if !inside {
            return Err(Reject::Workspace);
        }
        self.backwards = 0;
        self.last_seq = Some(d.seq);
        Ok(Accepted {
            seq: d.seq,
            t_capture_ns: u64::try_from(capture.max(0)).unwrap_or(u64::MAX),
            position_m,
            velocity_m_s: d
                .has_velocity()
                .then(|| self.settings.transform.vector(&d.velocity)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    fn settings() -> FilterSettings {
        FilterSettings {
            time_base: TimeBase::Monotonic,
            max_age_ns: 50 * MS,
            future_tolerance_ns: 5 * MS,
            transform: RigTransform::identity(),
            workspace_min_m: Vector3::new(-1.0, -1.0, -1.0),
            workspace_max_m: Vector3::new(1.0, 1.0, 1.0),
            resync_after: 3,
        }
    }

    fn dgram(seq: u64, t: u64, p: [f64; 3]) -> [u8; DATAGRAM_LEN] {
        encode(&Datagram {
            flags: FLAG_VALID,
            seq,
            t_capture_ns: t,
            position: p,
            velocity: [0.0; 3],
        })
    }

    #[test]
    fn encoded_datagram_decodes_to_itself() {
        let d = Datagram {
            flags: FLAG_VALID | FLAG_HAS_VELOCITY,
            seq: 42,
            t_capture_ns: 123_456_789,
            position: [0.1, -0.2, 0.53],
            velocity: [1e-3, 0.0, -2.5],
        };
        assert_eq!(decode(&encode(&d)), Ok(d));
    }

    /// The layout is the one the README documents (and the Python sender writes): fixed bytes
    /// at fixed offsets, CRC of bytes 0..72 last.
    #[test]
    fn datagram_layout_matches_the_specification() {
        let b = dgram(0x0102_0304_0506_0708, 5, [1.0, 2.0, 3.0]);
        assert_eq!(&b[0..4], b"SAMK");
        assert_eq!(&b[4..8], &[1, 0, 1, 0]);
        assert_eq!(&b[8..16], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(&b[32..40], &2.0f64.to_le_bytes());
        assert_eq!(&b[72..76], &crc32fast::hash(&b[..72]).to_le_bytes());
    }

    /// The bytes `launch/tools/mocap_udp_sender.py` writes for `encode(5, 123, (0.1, 0.2,
    /// 0.3))` (Python's struct and zlib.crc32) decode to that marker.
    #[test]
    fn python_reference_sender_bytes_decode() {
        let hex = "53414d4b0100010005000000000000007b000000000000009a9999999999b93f9a9999999999c93f\
                   333333333333d33f000000000000000000000000000000000000000000000000c41a3220";
        let bytes: Vec<u8> = (0..hex.len() / 2)
            .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("hex"))
            .collect();
        let d = decode(&bytes).expect("valid");
        assert_eq!(
            (d.seq, d.t_capture_ns, d.position),
            (5, 123, [0.1, 0.2, 0.3])
        );
        assert!(d.is_valid() && !d.has_velocity());
    }

    #[test]
    fn malformed_datagrams_are_rejected_with_their_reason() {
        let good = dgram(1, 0, [0.0; 3]);
        assert_eq!(decode(&good[..75]), Err(Reject::Length));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(decode(&b), Err(Reject::Magic));
        let mut b = good;
        b[4] = 2;
        assert_eq!(decode(&b), Err(Reject::Version));
        let mut b = good;
        b[30] ^= 1;
        assert_eq!(decode(&b), Err(Reject::Checksum));
        let mut d = decode(&good).expect("good");
        d.flags |= 1 << 5;
        assert_eq!(decode(&encode(&d)), Err(Reject::Flags));
        d.flags = FLAG_VALID;
        d.position[1] = f64::NAN;
        assert_eq!(decode(&encode(&d)), Err(Reject::NonFinite));
        d.position[1] = 0.0;
        d.flags = FLAG_VALID | FLAG_HAS_VELOCITY;
        d.velocity[2] = f64::INFINITY;
        assert_eq!(decode(&encode(&d)), Err(Reject::NonFinite));
    }

    #[test]
    fn filter_rejects_duplicates_reordering_stale_future_and_outside() {
        let mut f = MarkerFilter::new(settings());
        let now = 1_000 * MS;
        assert!(
            f.accept(&dgram(10, now - 8 * MS, [0.0, 0.0, 0.5]), now)
                .is_ok()
        );
        assert_eq!(
            f.accept(&dgram(10, now - 7 * MS, [0.0, 0.0, 0.5]), now),
            Err(Reject::Duplicate)
        );
        assert_eq!(
            f.accept(&dgram(9, now - 7 * MS, [0.0, 0.0, 0.5]), now),
            Err(Reject::OutOfOrder)
        );
        assert_eq!(
            f.accept(&dgram(11, now - 60 * MS, [0.0, 0.0, 0.5]), now),
            Err(Reject::Stale)
        );
        assert_eq!(
            f.accept(&dgram(11, now + 6 * MS, [0.0, 0.0, 0.5]), now),
            Err(Reject::Future)
        );
        assert_eq!(
            f.accept(&dgram(11, now, [0.0, 0.0, 1.5]), now),
            Err(Reject::Workspace)
        );
        let mut not_seen = decode(&dgram(11, now, [0.0; 3])).expect("good");
        not_seen.flags = 0;
        assert_eq!(f.accept(&encode(&not_seen), now), Err(Reject::NotSeen));
        assert!(f.accept(&dgram(12, now, [0.0, 0.0, 0.5]), now).is_ok());
        assert_eq!(f.accepted, 2);
        assert_eq!(f.rejects.total(), 6);
        assert_eq!(
            f.rejects.summary(),
            "not_seen=1 duplicate=1 out_of_order=1 stale=1 future=1 workspace=1"
        );
    }

    #[test]
    fn restarted_sender_is_accepted_after_resync_after_datagrams() {
        let mut f = MarkerFilter::new(settings());
        let now = 1_000 * MS;
        assert!(f.accept(&dgram(5_000, now, [0.0; 3]), now).is_ok());
        assert_eq!(
            f.accept(&dgram(0, now, [0.0; 3]), now),
            Err(Reject::OutOfOrder)
        );
        assert_eq!(
            f.accept(&dgram(1, now, [0.0; 3]), now),
            Err(Reject::OutOfOrder)
        );
        assert!(f.accept(&dgram(2, now, [0.0; 3]), now).is_ok());
        assert!(f.accept(&dgram(3, now, [0.0; 3]), now).is_ok());
        assert_eq!(f.resyncs, 1);
    }

    /// A mocap in mm, rotated 90 degrees about y and offset, lands where the transform says.
    #[test]
    fn transform_maps_sender_frame_to_rig_frame() {
        let mut s = settings();
        s.transform = RigTransform {
            rotation: Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0),
            translation_m: Vector3::new(0.0, 0.0, 0.5),
            scale: 1e-3,
        };
        let mut f = MarkerFilter::new(s);
        let mut d = decode(&dgram(1, 0, [100.0, 20.0, 30.0])).expect("good");
        d.flags |= FLAG_HAS_VELOCITY;
        d.velocity = [10.0, 0.0, 0.0];
        let a = f.accept(&encode(&d), 0).expect("accepted");
        assert!((a.position_m - Vector3::new(0.03, 0.02, 0.4)).norm() < 1e-12);
        let v = a.velocity_m_s.expect("velocity");
        assert!((v - Vector3::new(0.0, 0.0, -0.01)).norm() < 1e-12);
    }

    /// Sender clock: the least delayed datagram fixes the offset; a datagram delayed by more
    /// than `max_age` beyond it is stale.
    #[test]
    fn sender_clock_is_mapped_by_the_smallest_delay() {
        let mut s = settings();
        s.time_base = TimeBase::Sender { latency_ns: 2 * MS };
        let mut f = MarkerFilter::new(s);
        let epoch = 7_000_000 * MS; // the sender's clock is far from the host's
        let a = f
            .accept(&dgram(1, epoch, [0.0; 3]), 100 * MS)
            .expect("first");
        assert_eq!(a.t_capture_ns, 98 * MS);
        let b = f
            .accept(&dgram(2, epoch + 10 * MS, [0.0; 3]), 113 * MS)
            .expect("3 ms later than the fastest");
        assert_eq!(b.t_capture_ns, 108 * MS);
        assert_eq!(
            f.accept(&dgram(3, epoch + 20 * MS, [0.0; 3]), 171 * MS),
            Err(Reject::Stale)
        );
    }

    fn mutate(mut b: Vec<u8>, edits: &[(usize, u8)], cut: usize) -> Vec<u8> {
        for (i, v) in edits {
            if !b.is_empty() {
                let n = b.len();
                b[i % n] ^= v;
            }
        }
        b.truncate(b.len().saturating_sub(cut));
        b
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(crate::rig::fuzz_cases()))]

        /// Fuzz (random bytes): never a panic, and anything accepted is finite and inside the
        /// workspace.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..160), t in any::<u64>()) {
            let mut f = MarkerFilter::new(settings());
            if let Ok(a) = f.accept(&bytes, t) {
                prop_assert!(a.position_m.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
            }
            prop_assert_eq!(f.accepted + f.rejects.total(), 1);
        }

        /// Fuzz (mutated valid datagrams): a flipped byte anywhere is caught (magic, version,
        /// checksum, ...), never accepted as a different marker.
        #[test]
        fn mutated_datagrams_are_rejected(
            seq in any::<u64>(), t in any::<u64>(),
            p in proptest::array::uniform3(-2.0f64..2.0),
            edits in proptest::collection::vec((any::<usize>(), 1u8..=255), 1..4),
            cut in 0usize..3,
        ) {
            let good = dgram(seq, t, p).to_vec();
            let bad = mutate(good.clone(), &edits, cut);
            let d = decode(&bad);
            if cut > 0 {
                prop_assert_eq!(d, Err(Reject::Length));
            } else if edits.len() == 1 {
                // One changed byte is a burst of at most 8 bits: CRC-32 always detects it.
                prop_assert!(d.is_err(), "{:?}", d);
            }
        }
    }
}
