//! `camera-udp`: receives marker positions from a motion-capture system as UDP datagrams
//! (`softarm::rig::udp`, specified in README.md), rejects malformed, stale, duplicated and
//! out-of-order ones with counted reasons, maps them to the rig frame and publishes them on
//! `softarm/marker`, as camera-sim does.

use std::io::ErrorKind;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use softarm::msg::MarkerSample;
use softarm::pipeline::{self, CommonArgs, RunSetup};
use softarm::rig::config::RigSettings;
use softarm::rig::udp::{Accepted, MarkerFilter, Reject};
use softarm::services::MarkerService;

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

fn marker(seq: u64, t_ns: u64, a: &Accepted) -> MarkerSample {
    let p = a.position_m;
    let mut m = MarkerSample::new(seq, t_ns, a.seq, a.t_capture_ns, [p.x, p.y, p.z]);
    if let Some(v) = a.velocity_m_s {
        m.velocity_m_s = [v.x, v.y, v.z];
        m.flags |= MarkerSample::FLAG_HAS_VELOCITY;
    }
    m
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("camera-udp", &cli.common).context("loading the run's settings")?;
    if setup.clock.is_lockstep() {
        bail!(
            "camera-udp runs in real time only (--clock realtime): a motion-capture system has no simulated clock"
        );
    }
    let rig = RigSettings::load_or_default(cli.rig_config.as_deref())
        .context("loading the rig settings")?;
    let udp = &rig.camera_udp;
    let addr = udp.bind_addr();
    let socket = UdpSocket::bind(addr).with_context(|| format!("binding UDP {addr}"))?;
    // A blocking receive with a timeout: the loop sees a stop request within 100 ms.
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .context("setting the socket's timeout")?;
    if !addr.ip().is_loopback() {
        tracing::warn!(%addr, "listening beyond loopback (named in the rig file)");
    }
    let allowed = udp.allowed();
    let mut filter = MarkerFilter::new(udp.filter());
    let bus = setup.bus()?;
    let out = bus.open_sender::<MarkerService>()?;
    tracing::info!(%addr, ?allowed, "listening for marker datagrams");
    pipeline::ready(setup.name);
    let mut seq = 0u64;
    // One byte more than a datagram, so that a longer one is seen as too long.
    let mut buf = [0u8; softarm::rig::udp::DATAGRAM_LEN + 1];
    while !pipeline::stop_requested() {
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e).context("receiving a datagram"),
        };
        let now = pipeline::monotonic_ns();
        let result = if allowed.is_empty() || allowed.contains(&from.ip()) {
            filter.accept(&buf[..n], now)
        } else {
            if filter.count(Reject::Sender) {
                tracing::warn!(%from, "datagram from a sender not allowed (counted from now on)");
            }
            continue;
        };
        match result {
            Ok(a) => {
                out.send(marker(seq, pipeline::monotonic_ns(), &a))?;
                seq += 1;
            }
            Err(r) if filter.rejects.get(r) == 1 => {
                tracing::warn!(reason = r.name(), %from, "datagram rejected (counted from now on)");
            }
            Err(_) => {}
        }
    }
    tracing::info!(
        accepted = filter.accepted,
        published = seq,
        resyncs = filter.resyncs,
        rejected = filter.rejects.total(),
        reasons = filter.rejects.summary(),
        "camera-udp stopped"
    );
    Ok(())
}
