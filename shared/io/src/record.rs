//! Run logs: framed, checksummed bincode records, readable past damage.
//!
//! File layout: the 8-byte magic `SOFTARM` + format byte, a little-endian `u32` format
//! version, then records. Each record is a little-endian `u32` payload length, a `u32` CRC-32
//! of the payload, and the payload: one [`Record`] in bincode's standard configuration. The first
//! record is a [`Record::Header`].
//!
//! Damage: a record whose length runs past the end of the file, whose CRC does not match, or
//! whose payload does not decode to exactly one record is unreadable. The reader then looks for
//! the next record at every following byte offset (a length that fits, a matching CRC-32 and a
//! payload that decodes whole: a chance match of all three is below 2^-32 per offset), reads on
//! from there, and reports each skipped stretch of bytes as a [`DamagedSpan`] (offset and
//! length) in [`LogContents::damaged`]. So flipped bytes cost the records they hit, not the rest
//! of the log; a log cut by a crash loses at most the record being written (and what the writer
//! had not flushed yet), reported as a last span that runs to the end of the file
//! ([`LogContents::tail_cut`]). The framing has carried length and CRC since version 1, so
//! version 1 logs of any age are read this way; the format is unchanged.
//!
//! Size: a recorder's log of a real-time pipeline run grows about 0.9 MB per second of run
//! (the 1 kHz streams: setpoint, command, applied pressure, rig state, about 200 bytes per
//! sample, and the camera-rate markers and estimates), 1.0 MB/s in lockstep (estimates every
//! tick); an in-process `softarm simulate --log` about 0.35 MB per simulated second. The
//! recorder's `--decimate N` keeps every Nth tick of the 1 kHz streams and every other sample
//! (marked by a [`Record::Decimation`] after the pipeline header).
//!
//! Log files are created readable and writable by their owner only (mode 0600,
//! [`create_log_file`]); [`append_log_file`] reopens a log cut by a crash for a writer that
//! continues it (the recorder after a restart): it drops the incomplete tail and appends.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::os::unix::fs::{OpenOptionsExt as _, PermissionsExt as _};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::obstacle::Obstacle;
use crate::msg::{
    AppliedPressure, LatencySummary, MarkerSample, PressureCommand, RigState, Setpoint,
    StateEstimate,
};
use crate::scenario::Scenario;
use crate::sim::{Sensing, TickRecord};

/// File magic: "SOFTARM" and a format byte.
pub const MAGIC: [u8; 8] = *b"SOFTARM\x01";
/// Format version of the records.
pub const VERSION: u32 = 1;
/// Largest record accepted by the reader, bytes (a corrupt length is not an allocation).
pub const MAX_RECORD_BYTES: u32 = 16 << 20;

/// Errors of reading or writing logs.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// IO failure.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Not a softarm log, or another version.
    #[error("not a softarm log of version {VERSION}: {0}")]
    Format(String),
    /// Encoding failure.
    #[error("cannot encode a record: {0}")]
    Encode(String),
}

/// What a log is about.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// The program that wrote it (`softarm simulate`, the recorder, ...).
    pub writer: String,
    /// Scenario name.
    pub scenario: String,
    /// Sensing condition (`ideal` or `camera`).
    pub sensing: String,
    /// Gain preset.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// Settled window of the scenario, s.
    pub settled_window_s: (f64, f64),
    /// Obstacles of the scenario, for plots (stored as TOML text: bincode cannot encode the
    /// internally tagged `Obstacle` enum).
    #[serde(with = "obstacles_as_toml")]
    pub obstacles: Vec<Obstacle>,
    /// The paper's reference errors (x mean, x peak, z mean, z peak), m, and the figure.
    pub paper: ([f64; 4], String),
    /// Segments of the plant configuration recorded in ticks.
    pub plant_segments: usize,
}

/// Serde adapter storing obstacles as the TOML of the scenario files.
mod obstacles_as_toml {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::model::obstacle::Obstacle;

    #[derive(Serialize, Deserialize)]
    struct Wrapper {
        #[serde(default)]
        obstacles: Vec<Obstacle>,
    }

    pub fn serialize<S: Serializer>(obstacles: &[Obstacle], s: S) -> Result<S::Ok, S::Error> {
        let text = toml::to_string(&Wrapper {
            obstacles: obstacles.to_vec(),
        })
        .map_err(serde::ser::Error::custom)?;
        text.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Obstacle>, D::Error> {
        let text = String::deserialize(d)?;
        let w: Wrapper = toml::from_str(&text).map_err(serde::de::Error::custom)?;
        Ok(w.obstacles)
    }
}

/// The settings of a multiprocess pipeline run, written by the recorder after the header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PipelineHeader {
    /// `lockstep` or `realtime`.
    pub clock: String,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Ticks of the pre-roll (tick `preroll_ticks` is trajectory time 0).
    pub preroll_ticks: u64,
    /// Last tick of a lockstep run.
    pub last_tick: u64,
    /// Scenario duration after the pre-roll, s.
    pub duration_s: f64,
    /// `CLOCK_MONOTONIC` ns of the run's start (real time; 0 in lockstep).
    pub run_start_ns: u64,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
}

/// What a recorder received of one service, and what it missed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceLoss {
    /// Service name.
    pub service: String,
    /// Samples received.
    pub received: u64,
    /// Samples missing by their sequence gaps.
    pub lost: u64,
    /// Publisher restarts seen (sequence went backwards).
    pub restarts: u64,
}

/// One record of a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Record {
    /// The header (first record).
    Header(LogHeader),
    /// One control tick of an in-process run.
    Tick(TickRecord),
    /// The settings of a pipeline run (second record of a recorder's log).
    Pipeline(PipelineHeader),
    /// A `softarm/marker` sample as received.
    Marker(MarkerSample),
    /// A `softarm/state` sample as received.
    State(StateEstimate),
    /// A `softarm/setpoint` sample as received.
    Setpoint(Setpoint),
    /// A `softarm/command` sample as received.
    Command(PressureCommand),
    /// A `softarm/applied` sample as received.
    Applied(AppliedPressure),
    /// A `softarm/rig` sample as received.
    Rig(RigState),
    /// A `softarm/latency` sample as received.
    Latency(LatencySummary),
    /// Per service: samples received and lost (last record of a recorder's log).
    Losses(Vec<ServiceLoss>),
    /// The recorder kept every Nth tick of the 1 kHz streams (`--decimate N`, N >= 2) and every
    /// camera-rate sample; written after [`Record::Pipeline`], absent from a full log. (A new
    /// variant at the end: logs without it decode as before.)
    Decimation(u32),
}

/// Writes records to a log.
pub struct LogWriter<W: Write> {
    out: W,
    records: u64,
}

impl<W: Write> LogWriter<W> {
    /// Starts a log on `out` with `header`.
    pub fn new(mut out: W, header: LogHeader) -> Result<Self, RecordError> {
        out.write_all(&MAGIC)?;
        out.write_all(&VERSION.to_le_bytes())?;
        let mut w = Self { out, records: 0 };
        w.write(&Record::Header(header))?;
        Ok(w)
    }

    /// Appends one record.
    pub fn write(&mut self, record: &Record) -> Result<(), RecordError> {
        let payload = bincode::serde::encode_to_vec(record, bincode::config::standard())
            .map_err(|e| RecordError::Encode(e.to_string()))?;
        let len = u32::try_from(payload.len())
            .ok()
            .filter(|l| *l <= MAX_RECORD_BYTES)
            .ok_or_else(|| RecordError::Encode(format!("record of {} bytes", payload.len())))?;
        self.out.write_all(&len.to_le_bytes())?;
        self.out
            .write_all(&crc32fast::hash(&payload).to_le_bytes())?;
        self.out.write_all(&payload)?;
        self.records += 1;
        Ok(())
    }

    /// Flushes buffered records.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush()?;
        Ok(())
    }

    /// Records written (header included).
    pub fn records(&self) -> u64 {
        self.records
    }

    /// The output the records go to.
    pub fn get_ref(&self) -> &W {
        &self.out
    }

    /// A writer continuing a log on `out`, positioned after its last complete record, which
    /// holds `records` records already (see [`append_log_file`]).
    pub fn resume(out: W, records: u64) -> Self {
        Self { out, records }
    }
}

/// Which samples a recorder with `--decimate N` keeps: of the 1 kHz streams (rig state,
/// setpoint, command, applied pressure) those of every Nth control tick, by the tick their time
/// stamp falls on (`softarm/rig` `t_ns`, `softarm/setpoint` `t_setpoint_ns`, `softarm/command`
/// `t_tick_ns`, `softarm/applied` `t_written_ns`, counted from the run's epoch: 0 in
/// lockstep); every other record (markers, state estimates at the camera's rate, latency
/// summaries, headers, losses). In lockstep the kept ticks are exactly those with
/// `k % N == 0`, and the ticks rebuilt from the log are those of the full log at these k.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimation {
    /// N: one tick of the 1 kHz streams kept in N (1 keeps everything).
    pub every: u64,
    /// Time 0 of the tick count, ns (0 in lockstep, the run's start in real time).
    pub epoch_ns: u64,
    /// The control period, ns.
    pub dt_ns: u64,
}

impl Decimation {
    /// The tick a time stamp falls on (the nearest, 0 before the epoch).
    fn tick(&self, t_ns: u64) -> u64 {
        let dt = self.dt_ns.max(1);
        (t_ns.saturating_sub(self.epoch_ns) + dt / 2) / dt
    }

    /// Whether the recorder writes `r`.
    pub fn keeps(&self, r: &Record) -> bool {
        let t = match r {
            Record::Rig(x) => x.t_ns,
            Record::Setpoint(x) => x.t_setpoint_ns,
            Record::Command(x) => x.t_tick_ns,
            Record::Applied(x) => x.t_written_ns,
            _ => return true,
        };
        self.every <= 1 || self.tick(t).is_multiple_of(self.every)
    }
}

/// Parses the recorder's `--decimate N`: a whole number >= 1.
pub fn parse_decimate(text: &str) -> Result<u64, String> {
    match text.trim().parse::<u64>() {
        Ok(n) if (1..=u64::from(u32::MAX)).contains(&n) => Ok(n),
        _ => Err(format!(
            "`{text}` is not a whole number >= 1 (1 keeps every tick, 10 one tick in 10)"
        )),
    }
}

/// Whether an output path means standard output (`-`).
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// A buffered writer on `path`, or on standard output for `-`. A file is created (or
/// truncated) with mode [`LOG_MODE`] if `owner_only`, else with the default mode.
pub fn create_output(path: &Path, owner_only: bool) -> std::io::Result<Box<dyn Write>> {
    if is_stdout(path) {
        return Ok(Box::new(BufWriter::new(std::io::stdout())));
    }
    let f = if owner_only {
        create_log_file(path)?
    } else {
        File::create(path)?
    };
    Ok(Box::new(BufWriter::new(f)))
}

/// The mode of every log file: read and write for the owner only.
pub const LOG_MODE: u32 = 0o600;

/// Creates (or truncates) the log file `path` with mode [`LOG_MODE`] (also when it existed
/// with another mode).
pub fn create_log_file(path: &Path) -> std::io::Result<File> {
    let f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(LOG_MODE)
        .open(path)?;
    f.set_permissions(std::fs::Permissions::from_mode(LOG_MODE))?;
    Ok(f)
}

/// Reopens the log `path` to continue it: reads it up to its last complete record, cuts what
/// follows (an incomplete record left by a crash) and returns the file positioned at the end,
/// with the number of records it holds. Refuses a file that is not a log.
pub fn append_log_file(path: &Path) -> Result<(File, u64), RecordError> {
    let mut f = OpenOptions::new().read(true).write(true).open(path)?;
    f.set_permissions(std::fs::Permissions::from_mode(LOG_MODE))?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes)?;
    let scanned = scan(&bytes)?;
    let (records, end) = (scanned.records, scanned.end);
    if records.is_empty() {
        return Err(RecordError::Format("the log holds no header".into()));
    }
    f.set_len(end as u64)?;
    f.seek(SeekFrom::Start(end as u64))?;
    Ok((f, records.len() as u64))
}

/// A stretch of a log that holds no readable record, skipped by the reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DamagedSpan {
    /// Offset of its first byte in the file.
    pub offset: u64,
    /// Its length, bytes.
    pub len: u64,
}

impl std::fmt::Display for DamagedSpan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} bytes at offset {}", self.len, self.offset)
    }
}

/// Everything read from a log.
#[derive(Debug, Clone)]
pub struct LogContents {
    /// The header.
    pub header: LogHeader,
    /// The records after the header, in file order (those of damaged stretches left out).
    pub records: Vec<Record>,
    /// True if the file ends in an incomplete or unreadable record (the last of
    /// [`Self::damaged`] runs to the end of the file): a crash cut it, or its end is damaged.
    pub tail_cut: bool,
    /// Every stretch of bytes that held no readable record, in file order; the reader resumed
    /// at the next readable record after each.
    pub damaged: Vec<DamagedSpan>,
}

impl LogContents {
    /// The pipeline settings, if this is a recorder's log.
    pub fn pipeline(&self) -> Option<&PipelineHeader> {
        self.records.iter().find_map(|r| match r {
            Record::Pipeline(p) => Some(p),
            _ => None,
        })
    }

    /// The recorder's decimation N (every Nth tick of the 1 kHz streams kept), 1 for a full
    /// log.
    pub fn decimation(&self) -> u32 {
        self.records
            .iter()
            .find_map(|r| match r {
                Record::Decimation(n) => Some((*n).max(1)),
                _ => None,
            })
            .unwrap_or(1)
    }

    /// The tick records.
    pub fn ticks(&self) -> impl Iterator<Item = &TickRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::Tick(t) => Some(t),
            _ => None,
        })
    }

    /// The damaged stretches before the end of the file (each followed by readable records).
    pub fn damaged_inside(&self) -> &[DamagedSpan] {
        let n = self.damaged.len() - usize::from(self.tail_cut && !self.damaged.is_empty());
        &self.damaged[..n]
    }
}

/// Reads a log, resuming after each damaged stretch.
pub fn read_log(path: &Path) -> Result<LogContents, RecordError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)?.read_to_end(&mut bytes)?;
    parse_log(&bytes)
}

/// Parses a log held in memory.
pub fn parse_log(bytes: &[u8]) -> Result<LogContents, RecordError> {
    let Scanned {
        records, damaged, ..
    } = scan(bytes)?;
    let tail_cut = damaged
        .last()
        .is_some_and(|d| d.offset + d.len == bytes.len() as u64);
    let mut it = records.into_iter();
    let header = match it.next() {
        Some(Record::Header(h)) => h,
        _ => {
            return Err(RecordError::Format(match damaged.first() {
                Some(d) if d.offset == 12 => format!("the header record is damaged ({d})"),
                _ => "the first record is not a header".into(),
            }));
        }
    };
    Ok(LogContents {
        header,
        records: it.collect(),
        tail_cut,
        damaged,
    })
}

/// What [`scan`] read.
struct Scanned {
    /// The readable records, in file order.
    records: Vec<Record>,
    /// The unreadable stretches.
    damaged: Vec<DamagedSpan>,
    /// The offset where the last readable record ends (12 if none).
    end: usize,
}

/// The record framed at `pos`, and the offset after it, if it is whole and intact: its length
/// fits the file, its CRC-32 matches, and its payload decodes to exactly one record.
fn frame_at(bytes: &[u8], pos: usize) -> Option<(Record, usize)> {
    let head = bytes.get(pos..pos.checked_add(8)?)?;
    let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    if len > MAX_RECORD_BYTES {
        return None;
    }
    let start = pos + 8;
    let payload = bytes.get(start..start.checked_add(len as usize)?)?;
    if crc32fast::hash(payload) != crc {
        return None;
    }
    // The limit bounds what a corrupt length prefix inside a record can make the decoder
    // allocate.
    let config = bincode::config::standard().with_limit::<{ MAX_RECORD_BYTES as usize }>();
    match bincode::serde::decode_from_slice::<Record, _>(payload, config) {
        // A record must use its whole frame: trailing bytes are corruption too.
        Ok((r, used)) if used == payload.len() => Some((r, start + len as usize)),
        _ => None,
    }
}

/// The readable records of `bytes`, the stretches between them that hold none, and where the
/// last readable one ends. After an unreadable record the next one is looked for at every
/// following offset.
fn scan(bytes: &[u8]) -> Result<Scanned, RecordError> {
    if bytes.len() < 12 || bytes[..8] != MAGIC {
        return Err(RecordError::Format("missing the SOFTARM magic".into()));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != VERSION {
        return Err(RecordError::Format(format!("file has version {version}")));
    }
    let mut pos = 12;
    let mut end = 12;
    let mut records = Vec::new();
    let mut damaged = Vec::new();
    let mut bad_from: Option<usize> = None;
    while pos < bytes.len() {
        match frame_at(bytes, pos) {
            Some((r, next)) => {
                if let Some(from) = bad_from.take() {
                    damaged.push(DamagedSpan {
                        offset: from as u64,
                        len: (pos - from) as u64,
                    });
                }
                records.push(r);
                pos = next;
                end = next;
            }
            None => {
                bad_from.get_or_insert(pos);
                pos += 1;
            }
        }
    }
    if let Some(from) = bad_from {
        damaged.push(DamagedSpan {
            offset: from as u64,
            len: (bytes.len() - from) as u64,
        });
    }
    Ok(Scanned {
        records,
        damaged,
        end,
    })
}

/// The header of a log of scenario `sc`, written by `writer`.
pub fn scenario_header(
    writer: &str,
    sc: &Scenario,
    sensing: Sensing,
    preset: &str,
    seed: u64,
    plant_segments: usize,
) -> LogHeader {
    LogHeader {
        writer: writer.to_string(),
        scenario: sc.name.clone(),
        sensing: sensing.name().into(),
        preset: preset.into(),
        seed,
        settled_window_s: sc.settled_window_s(),
        obstacles: sc.obstacles.clone(),
        paper: (
            [
                sc.paper.x.mean_abs,
                sc.paper.x.peak_abs,
                sc.paper.z.mean_abs,
                sc.paper.z.peak_abs,
            ],
            sc.paper_figure.clone(),
        ),
        plant_segments,
    }
}

/// Writes the log of an in-process run to `path` (mode 0600), or to standard output for `-`.
pub fn write_run_log(
    path: &Path,
    sc: &Scenario,
    sensing: Sensing,
    preset: &str,
    seed: u64,
    ticks: &[TickRecord],
) -> Result<(), RecordError> {
    let out = create_output(path, true)?;
    let header = scenario_header(
        &format!("softarm simulate {}", env!("CARGO_PKG_VERSION")),
        sc,
        sensing,
        preset,
        seed,
        ticks.first().map_or(0, |t| t.q_plant.len() / 3),
    );
    let mut w = LogWriter::new(out, header)?;
    for t in ticks {
        w.write(&Record::Tick(t.clone()))?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::ServiceSpec as _;

    fn header() -> LogHeader {
        LogHeader {
            writer: "test".into(),
            scenario: "reach".into(),
            sensing: "ideal".into(),
            preset: "default".into(),
            seed: 7,
            settled_window_s: (2.0, 4.0),
            obstacles: vec![Obstacle::Capsule {
                a: nalgebra::Vector3::new(-0.16, -0.3, 0.4),
                b: nalgebra::Vector3::new(-0.16, 0.3, 0.4),
                radius: 0.02,
            }],
            paper: ([0.0; 4], "Fig. 7".into()),
            plant_segments: 4,
        }
    }

    fn tick(t: f64) -> TickRecord {
        TickRecord {
            t_s: t,
            desired_m: [t, 0.0, 0.5],
            tip_m: [t, 0.1, 0.5],
            estimate_m: [0.0; 3],
            command_pa: [1e5; 6],
            feedforward_pa: [1e5; 6],
            chamber_pa: [1e5; 6],
            q_plant: vec![0.1; 12],
            saturated: false,
            contact: false,
            contact_force_n: [0.0; 3],
        }
    }

    fn log_bytes(n: usize) -> Vec<u8> {
        let mut w = LogWriter::new(Vec::new(), header()).expect("header");
        for k in 0..n {
            w.write(&Record::Tick(tick(k as f64))).expect("write");
        }
        w.out
    }

    #[test]
    fn log_round_trips() {
        let bytes = log_bytes(5);
        let log = parse_log(&bytes).expect("parse");
        assert_eq!(log.header, header());
        assert_eq!(log.ticks().count(), 5);
        assert!(!log.tail_cut);
        assert_eq!(log.ticks().nth(3), Some(&tick(3.0)));
    }

    /// A log cut anywhere reads up to its last complete record and reports the cut.
    #[test]
    fn truncated_log_reads_up_to_last_complete_record() {
        let bytes = log_bytes(10);
        let full = parse_log(&bytes).expect("parse");
        for cut in (bytes.len() - 300)..bytes.len() {
            let log = parse_log(&bytes[..cut]).expect("parse prefix");
            assert!(log.tail_cut, "cut at {cut} not reported");
            assert!(log.records.len() < full.records.len());
            for (a, b) in log.records.iter().zip(full.records.iter()) {
                assert_eq!(a, b);
            }
        }
    }

    /// Flipped bytes in one record lose that record only: the reader resumes at the next one
    /// and reports the damaged stretch, exactly the bytes of the hit record.
    #[test]
    fn corrupt_record_is_skipped_and_reported() {
        let clean = log_bytes(10);
        let bounds = boundaries(&clean);
        // Hit the payload of record 4 (tick 3), its length field, and its CRC field in turn.
        for at in [bounds[3] + 20, bounds[3], bounds[3] + 5] {
            let mut bytes = clean.clone();
            bytes[at] ^= 0xff;
            let log = parse_log(&bytes).expect("parse");
            assert!(!log.tail_cut, "flip at {at}");
            assert_eq!(log.records.len(), 9, "flip at {at}");
            let times: Vec<f64> = log.ticks().map(|t| t.t_s).collect();
            assert_eq!(times, [0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
            assert_eq!(
                log.damaged,
                [DamagedSpan {
                    offset: bounds[3] as u64,
                    len: (bounds[4] - bounds[3]) as u64,
                }],
                "flip at {at}"
            );
            assert_eq!(log.damaged_inside(), &log.damaged[..]);
        }
        // The last record hit: the tail is cut, and reported as a span to the end.
        let mut bytes = clean.clone();
        let n = bytes.len();
        bytes[n - 20] ^= 0xff;
        let log = parse_log(&bytes).expect("parse");
        assert!(log.tail_cut);
        assert_eq!(log.records.len(), 9);
        assert_eq!(log.damaged.len(), 1);
        assert_eq!(log.damaged[0].offset + log.damaged[0].len, n as u64);
        assert!(log.damaged_inside().is_empty());
        // A damaged header is refused, naming the damage.
        let mut bytes = clean;
        bytes[30] ^= 0xff;
        let e = parse_log(&bytes).expect_err("damaged header");
        assert!(e.to_string().contains("header record is damaged"), "{e}");
    }

    /// A log of a recorder with `--decimate` says so; a full one reads as decimation 1.
    #[test]
    fn decimation_record_is_read() {
        let mut w = LogWriter::new(Vec::new(), header()).expect("header");
        w.write(&Record::Decimation(10)).expect("write");
        let log = parse_log(&w.out).expect("parse");
        assert_eq!(log.decimation(), 10);
        assert_eq!(parse_log(&log_bytes(2)).expect("parse").decimation(), 1);
    }

    #[test]
    fn foreign_file_is_refused() {
        assert!(parse_log(b"not a log at all").is_err());
        let mut bytes = log_bytes(1);
        bytes[8] = 99;
        assert!(
            parse_log(&bytes)
                .expect_err("must be refused")
                .to_string()
                .contains("version 99")
        );
    }

    /// `PROPTEST_CASES` if set, else `default`.
    fn cases(default: u32) -> u32 {
        std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }

    /// A small log of mixed records (the kinds a recorder writes).
    fn mixed_log() -> (Vec<u8>, Vec<Record>) {
        let mut w = LogWriter::new(Vec::new(), header()).expect("header");
        let mut recs = Vec::new();
        for k in 0..12u64 {
            let r = match k % 4 {
                0 => Record::Tick(tick(k as f64)),
                1 => Record::Marker(MarkerSample::new(k, k * 10, k, k * 9, [0.1, 0.2, 0.5])),
                2 => Record::Applied(AppliedPressure {
                    seq: k,
                    pressures_pa: [2e5; 6],
                    ..AppliedPressure::default()
                }),
                _ => Record::Losses(vec![ServiceLoss {
                    service: crate::services::AppliedService::NAME.into(),
                    received: k,
                    lost: 0,
                    restarts: 0,
                }]),
            };
            w.write(&r).expect("write");
            recs.push(r);
        }
        (w.out, recs)
    }

    /// Record boundaries (offsets after each complete record, header included).
    fn boundaries(bytes: &[u8]) -> Vec<usize> {
        let mut out = vec![];
        let mut pos = 12;
        while pos + 8 <= bytes.len() {
            let len =
                u32::from_le_bytes([bytes[pos], bytes[pos + 1], bytes[pos + 2], bytes[pos + 3]]);
            pos += 8 + len as usize;
            out.push(pos);
        }
        out
    }

    #[test]
    fn log_files_are_created_owner_only_and_appended_after_the_last_complete_record() {
        let dir = std::env::temp_dir().join(format!("softarm-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("a.log");
        // An existing file with a looser mode is tightened.
        std::fs::write(&path, b"old").expect("old file");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
        let (bytes, recs) = mixed_log();
        create_log_file(&path)
            .expect("create")
            .write_all(&bytes[..bytes.len() - 5])
            .expect("write");
        let mode = std::fs::metadata(&path).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        // Cut by a crash inside the last record: appending drops it and continues.
        let (f, n) = append_log_file(&path).expect("append");
        assert_eq!(n, recs.len() as u64); // header + all but the cut one
        let mut w = LogWriter::resume(BufWriter::new(f), n);
        w.write(&recs[11]).expect("write");
        w.flush().expect("flush");
        drop(w);
        let log = read_log(&path).expect("read");
        assert!(!log.tail_cut);
        assert_eq!(log.records, recs);
        assert!(append_log_file(&dir.join("missing.log")).is_err());
        std::fs::write(&path, b"not a log at all").expect("write");
        assert!(append_log_file(&path).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(cases(100_000)))]
        /// Random bytes, and a valid log with random bytes flipped, cut, or both (also with
        /// the frame's checksum recomputed, so that the decoder itself sees corrupt payloads):
        /// the reader never panics; it reads exactly the records whose frames are intact, in
        /// order, and reports as damaged exactly the stretches of the other frames (the last
        /// one, cut or not, making `tail_cut`); with recomputed checksums, at least the intact
        /// records before the first damage.
        #[test]
        fn random_and_mutated_logs_read_every_intact_record(
            random in proptest::collection::vec(any::<u8>(), 0..64),
            flips in proptest::collection::vec((any::<usize>(), 1u8..=255), 0..4),
            cut in any::<usize>(),
            fix_crc in any::<bool>(),
            with_magic in any::<bool>(),
        ) {
            // Pure noise (with or without a valid magic and version): never a panic.
            let mut noise = if with_magic { log_bytes(0)[..12].to_vec() } else { vec![] };
            noise.extend_from_slice(&random);
            let _ = parse_log(&noise);

            let (full, recs) = mixed_log();
            let bounds = boundaries(&full);
            let mut bytes = full.clone();
            let mut flipped = Vec::new();
            for (at, x) in &flips {
                let i = 12 + at % (bytes.len() - 12);
                bytes[i] ^= x;
                flipped.push(i);
            }
            let first_damage = flipped.iter().copied().min().unwrap_or(usize::MAX);
            let cut = 12 + cut % (bytes.len() - 11);
            bytes.truncate(cut);
            if fix_crc {
                // Recompute every frame's CRC that still fits, so damage reaches the decoder.
                let mut pos = 12;
                while pos + 8 <= bytes.len() {
                    let len = u32::from_le_bytes([bytes[pos], bytes[pos + 1], bytes[pos + 2], bytes[pos + 3]]) as usize;
                    if len > bytes.len() - pos - 8 { break; }
                    let crc = crc32fast::hash(&bytes[pos + 8..pos + 8 + len]).to_le_bytes();
                    bytes[pos + 4..pos + 8].copy_from_slice(&crc);
                    pos += 8 + len;
                }
            }
            // Frame k spans [start_k, bounds[k]); intact: inside the cut, no byte changed.
            let starts: Vec<usize> = std::iter::once(12).chain(bounds.iter().copied()).collect();
            let intact: Vec<bool> = (0..bounds.len())
                .map(|k| bounds[k] <= cut && !flipped.iter().any(|i| (starts[k]..bounds[k]).contains(i)
                    && full[*i] != bytes.get(*i).copied().unwrap_or(full[*i])))
                .collect();
            match parse_log(&bytes) {
                Ok(log) => {
                    let head = Record::Header(header());
                    let read: Vec<&Record> = std::iter::once(&head)
                        .chain(&log.records)
                        .collect();
                    if fix_crc {
                        let before = bounds.iter().filter(|b| **b <= cut.min(first_damage)).count();
                        for (a, b) in log.records.iter().zip(&recs).take(before.saturating_sub(1)) {
                            prop_assert_eq!(a, b);
                        }
                    } else {
                        // Exactly the intact records, and as damage the runs of the others.
                        let want: Vec<&Record> = std::iter::once(&head)
                            .chain(&recs)
                            .zip(&intact)
                            .filter(|(_, ok)| **ok)
                            .map(|(r, _)| r)
                            .collect();
                        prop_assert_eq!(&read, &want);
                        let mut spans = Vec::new();
                        let mut from = None;
                        for k in 0..bounds.len() {
                            if bounds[k] > cut { break; }
                            if intact[k] {
                                if let Some(f) = from.take() {
                                    spans.push(DamagedSpan { offset: f as u64, len: (starts[k] - f) as u64 });
                                }
                            } else {
                                from.get_or_insert(starts[k]);
                            }
                        }
                        let last_end = bounds.iter().copied().filter(|b| *b <= cut).max().unwrap_or(12);
                        if let Some(f) = from.or((last_end < cut).then_some(last_end)) {
                            spans.push(DamagedSpan { offset: f as u64, len: (cut - f) as u64 });
                        }
                        prop_assert_eq!(&log.damaged, &spans);
                        prop_assert_eq!(log.tail_cut, spans.last().is_some_and(|d| d.offset + d.len == cut as u64));
                    }
                }
                // Only a damaged header (or magic/version) may refuse the file.
                Err(_) => prop_assert!(first_damage < bounds[0] || cut < bounds[0]),
            }
        }
    }
}
