//! `camera-udp`: receives marker positions from a motion-capture system as UDP datagrams
//! (`softarm::rig::udp`, specified in README.md), rejects malformed, stale, duplicated and
//! out-of-order ones with counted reasons, maps them to the rig frame and publishes them on
//! `softarm/marker`, as camera-sim does (`softarm::node::ExternalCameraNode`; the socket is
//! read here).

use std::io::ErrorKind;
use std::net::{IpAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::node::{ExternalCameraNode, Observation};
use softarm::pipeline::driver::{Driver, MarkerSource, Sighting};
use softarm::pipeline::{self, CommonArgs, RunSetup};
use softarm::rig::config::RigSettings;
use softarm::rig::udp::{DATAGRAM_LEN, MarkerFilter, Reject};

/// The motion-capture camera: receives marker datagrams on UDP (table `[camera_udp]` of the rig
/// file: bind address, allowed senders, clock, transform, age limits) and publishes each
/// accepted one on softarm/marker at once.
///
/// Real time only (a motion-capture system has no simulated clock). Rejected datagrams are
/// counted by reason; the first of each reason is logged, all counts at exit.
#[derive(Debug, Parser)]
#[command(name = "camera-udp", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Rig settings file (default: launch/rig.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    rig_config: Option<PathBuf>,
}

fn main() -> ExitCode {
    pipeline::main_with("camera-udp", run)
}

/// The datagrams of the allowed senders through the filter.
struct UdpSource {
    socket: UdpSocket,
    allowed: Vec<IpAddr>,
    filter: MarkerFilter,
    /// One byte more than a datagram, so that a longer one is seen as too long.
    buf: [u8; DATAGRAM_LEN + 1],
}

impl MarkerSource for UdpSource {
    fn next_sighting(&mut self) -> Result<Sighting, Box<dyn std::error::Error + Send + Sync>> {
        let (n, from) = match self.socket.recv_from(&mut self.buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                return Ok(Sighting::Nothing);
            }
            Err(e) => return Err(format!("receiving a datagram: {e}").into()),
        };
        if !(self.allowed.is_empty() || self.allowed.contains(&from.ip())) {
            if self.filter.count(Reject::Sender) {
                tracing::warn!(%from, "datagram from a sender not allowed (counted from now on)");
            }
            return Ok(Sighting::Nothing);
        }
        match self.filter.accept(&self.buf[..n], pipeline::monotonic_ns()) {
            Ok(a) => Ok(Sighting::Marker(Observation {
                frame_seq: a.seq,
                t_capture_ns: a.t_capture_ns,
                position_m: a.position_m.into(),
                velocity_m_s: a.velocity_m_s.map(Into::into),
            })),
            Err(r) => {
                if self.filter.rejects.get(r) == 1 {
                    tracing::warn!(
                        reason = r.name(),
                        %from,
                        "datagram rejected (counted from now on)"
                    );
                }
                Ok(Sighting::Nothing)
            }
        }
    }
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("camera-udp", &cli.common).context("loading the run's settings")?;
    let rig = RigSettings::load_or_default(cli.rig_config.as_deref())
        .context("loading the rig settings")?;
    let udp = &rig.camera_udp;
    let addr = udp.bind_addr();
    let socket = UdpSocket::bind(addr).with_context(|| format!("binding UDP {addr}"))?;
    // A blocking receive with a timeout: the driver sees a stop request within 100 ms.
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .context("setting the socket's timeout")?;
    if !addr.ip().is_loopback() {
        tracing::warn!(%addr, "listening beyond loopback (named in the rig file)");
    }
    let mut source = UdpSource {
        socket,
        allowed: udp.allowed(),
        filter: MarkerFilter::new(udp.filter()),
        buf: [0; DATAGRAM_LEN + 1],
    };
    let bus = setup.bus()?;
    tracing::info!(%addr, allowed = ?source.allowed, "listening for marker datagrams");
    let mut node = ExternalCameraNode::new();
    Driver::new(&bus, &setup).external_camera(&mut node, &mut source)?;
    let f = &source.filter;
    tracing::info!(
        accepted = f.accepted,
        published = node.published(),
        resyncs = f.resyncs,
        rejected = f.rejects.total(),
        reasons = f.rejects.summary(),
        "camera-udp stopped"
    );
    Ok(())
}
