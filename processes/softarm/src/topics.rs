//! The topic tools of a running pipeline, by its iceoryx2 prefix: `softarm list` (the services
//! with their publishers and subscribers), `softarm echo` (decoded samples) and `softarm hz`
//! (rates and lost samples).
//!
//! The tools find a run by its prefix (`--prefix`, else `SOFTARM_IOX2_PREFIX`, else the one
//! pipeline running); they never create a service (a name no stage has opened is an error) and
//! wait on the service's listener (woken by the publisher's notification), never busy-polling.
//! Samples are decoded with the types of `softarm::msg`, looked up by name in
//! [`softarm::topics`].

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use iceoryx2::node::{NodeState, NodeView as _};
use iceoryx2::prelude::{
    CallbackProgression, MessagingPattern, Node, PortFactory as _, Service as _, ServiceName,
};
use softarm::msg::{LossCounter, Stamped};
use softarm::services::{Bus, HeartbeatService, Ipc, PREFIX_ENV, RunConfig, ServiceSpec};
use softarm::topics::{Topic, TopicPayload, TopicVisitor};

/// How a tool names the run it looks at.
#[derive(Debug, Clone, Args)]
pub struct PrefixArgs {
    /// The run's iceoryx2 prefix, as `softarm-launch` prints it (`prefix P`). Default:
    /// $SOFTARM_IOX2_PREFIX if set, else the one pipeline running (an error lists them when
    /// there are several or none).
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
}

/// Arguments of `softarm list`.
#[derive(Debug, Args)]
pub struct ListArgs {
    #[command(flatten)]
    prefix: PrefixArgs,
}

/// The help's list of services, from the service specs.
fn services_help() -> String {
    format!(
        "Services: {} (the `softarm/` may be left out). Fields and units: \
         shared/docs/wire-format.md.",
        Topic::names()
    )
}

/// Arguments of `softarm echo`.
#[derive(Debug, Args)]
#[command(after_help = services_help())]
pub struct EchoArgs {
    /// The service, e.g. `softarm/command` or `command`.
    #[arg(value_name = "SERVICE")]
    service: String,
    /// Stop after N samples (default: run until Ctrl-C or the end of the run).
    #[arg(long, value_name = "N")]
    count: Option<u64>,
    /// Write one JSON object a line (the payload's fields by name, as in wire-format.md) to
    /// FILE, `-` for standard output, instead of a block of `field: value` lines per sample on
    /// standard output.
    #[arg(long, value_name = "FILE")]
    json: Option<std::path::PathBuf>,
    #[command(flatten)]
    prefix: PrefixArgs,
}

/// Arguments of `softarm hz`.
#[derive(Debug, Args)]
#[command(
    after_help = "Each line covers one window of the samples' own stamps (t_ns: \
CLOCK_MONOTONIC in real time, simulated time in lockstep): `rate` is the samples per second \
of stamp time, `lost` the gaps in their sequence numbers, `wall` the window's length on this \
machine's clock."
)]
pub struct HzArgs {
    /// The service, e.g. `softarm/command` or `command`.
    #[arg(value_name = "SERVICE")]
    service: String,
    /// Length of a window, s of the samples' stamps, > 0.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    window: f64,
    /// Stop after N windows (default: run until Ctrl-C or the end of the run).
    #[arg(long, value_name = "N")]
    count: Option<u64>,
    #[command(flatten)]
    prefix: PrefixArgs,
}

/// A live node of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveNode {
    /// Its name (the stage's: `smc`, `recorder`, ...).
    pub name: String,
    /// Its process id.
    pub pid: Option<i32>,
}

impl std::fmt::Display for LiveNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.pid {
            Some(p) => write!(f, "{} ({p})", self.name),
            None => f.write_str(&self.name),
        }
    }
}

/// The live nodes of the run `cfg`, by iceoryx2's node id.
pub fn live_nodes(cfg: &RunConfig) -> anyhow::Result<BTreeMap<u128, LiveNode>> {
    let mut nodes = BTreeMap::new();
    Node::<Ipc>::list(cfg.iceoryx(), |state| {
        if let NodeState::Alive(view) = state {
            let name = view
                .details()
                .as_ref()
                .map_or_else(|| "?".to_string(), |d| d.name().to_string());
            let pid = view.id().pid::<Ipc>().ok().map(|p| p.value());
            nodes.insert(view.id().value(), LiveNode { name, pid });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("listing the nodes of prefix `{}`: {e:?}", cfg.prefix()))?;
    Ok(nodes)
}

/// The prefixes of the runs with a live node on this machine, sorted (found by the files under
/// iceoryx2's node directory, `/tmp/iceoryx2/nodes/<id>/<prefix>node.details`, each checked
/// alive).
pub fn running_prefixes() -> Vec<String> {
    let root = Path::new("/tmp/iceoryx2/nodes");
    let mut candidates: Vec<String> = Vec::new();
    for dir in std::fs::read_dir(root).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(dir.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = f.file_name().to_string_lossy().into_owned();
            // A node's description is `<prefix>node.details`.
            if let Some(prefix) = name.strip_suffix("node.details")
                && !prefix.is_empty()
            {
                candidates.push(prefix.to_string());
            }
        }
    }
    candidates.sort();
    candidates.dedup();
    candidates
        .into_iter()
        .filter(|p| {
            RunConfig::with_prefix(p)
                .ok()
                .and_then(|cfg| live_nodes(&cfg).ok())
                .is_some_and(|n| !n.is_empty())
        })
        .collect()
}

/// The run named by `args`: its configuration, once at least one of its nodes is alive.
pub fn find_run(args: &PrefixArgs) -> anyhow::Result<RunConfig> {
    let given = args
        .prefix
        .clone()
        .or_else(|| std::env::var(PREFIX_ENV).ok());
    let prefix = match given {
        Some(p) => p,
        None => {
            let running = running_prefixes();
            match running.as_slice() {
                [one] => one.clone(),
                [] => bail!("no softarm pipeline is running on this machine"),
                many => bail!(
                    "{} pipelines are running; choose one with --prefix: {}",
                    many.len(),
                    many.join(", ")
                ),
            }
        }
    };
    let cfg = RunConfig::with_prefix(&prefix)?;
    if live_nodes(&cfg)?.is_empty() {
        let running = running_prefixes();
        bail!(
            "no softarm pipeline is running with prefix `{prefix}` (running: {})",
            if running.is_empty() {
                "none".to_string()
            } else {
                running.join(", ")
            }
        );
    }
    Ok(cfg)
}

/// The topic named `name`, or an error listing the services.
pub fn topic(name: &str) -> anyhow::Result<Topic> {
    Topic::from_name(name)
        .with_context(|| format!("unknown service `{name}`; softarm's: {}", Topic::names()))
}

fn service_name(t: Topic) -> anyhow::Result<ServiceName> {
    ServiceName::new(t.name()).map_err(|e| anyhow::anyhow!("service name {t}: {e:?}"))
}

/// Whether a stage of the run has opened the service `t`.
pub fn exists(cfg: &RunConfig, t: Topic) -> anyhow::Result<bool> {
    Ipc::does_exist(
        &service_name(t)?,
        cfg.iceoryx(),
        MessagingPattern::PublishSubscribe,
    )
    .map_err(|e| anyhow::anyhow!("looking up {t}: {e:?}"))
}

/// The node ids of the publishers and subscribers of an open service.
struct Ports<'a> {
    bus: &'a Bus,
}

impl TopicVisitor for Ports<'_> {
    type Output = anyhow::Result<(Vec<u128>, Vec<u128>)>;
    fn visit<S: ServiceSpec>(self) -> Self::Output
    where
        S::Payload: TopicPayload,
    {
        let name = ServiceName::new(S::NAME).map_err(|e| anyhow::anyhow!("{e:?}"))?;
        // Opened, never created; the builder's defaults are below every softarm QoS.
        let factory = self
            .bus
            .node()
            .service_builder(&name)
            .publish_subscribe::<S::Payload>()
            .open()
            .map_err(|e| anyhow::anyhow!("opening {}: {e:?}", S::NAME))?;
        let (mut publishers, mut subscribers) = (Vec::new(), Vec::new());
        factory.dynamic_config().list_publishers(|p| {
            publishers.push(p.node_id.value());
            CallbackProgression::Continue
        });
        factory.dynamic_config().list_subscribers(|s| {
            subscribers.push(s.node_id.value());
            CallbackProgression::Continue
        });
        Ok((publishers, subscribers))
    }
}

/// One service of a run, as `softarm list` shows it.
#[derive(Debug, Clone)]
pub struct ServicePorts {
    /// The service.
    pub topic: Topic,
    /// The nodes of its publishers.
    pub publishers: Vec<LiveNode>,
    /// The nodes of its subscribers.
    pub subscribers: Vec<LiveNode>,
}

/// The open services of the run `cfg` with their ports (the tool's own node `bus` left out).
pub fn service_ports(cfg: &RunConfig, bus: &Bus) -> anyhow::Result<Vec<ServicePorts>> {
    let nodes = live_nodes(cfg)?;
    let own = bus.node().id().value();
    let named = |ids: Vec<u128>| -> Vec<LiveNode> {
        ids.into_iter()
            .filter(|id| *id != own)
            .map(|id| {
                nodes.get(&id).cloned().unwrap_or(LiveNode {
                    name: "(gone)".into(),
                    pid: None,
                })
            })
            .collect()
    };
    let mut out = Vec::new();
    for t in Topic::ALL {
        if !exists(cfg, t)? {
            continue;
        }
        let (p, s) = t.visit(Ports { bus })?;
        out.push(ServicePorts {
            topic: t,
            publishers: named(p),
            subscribers: named(s),
        });
    }
    Ok(out)
}

fn join(nodes: &[LiveNode]) -> String {
    if nodes.is_empty() {
        "-".into()
    } else {
        nodes
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// `softarm list`.
pub fn list(args: &ListArgs) -> anyhow::Result<()> {
    let cfg = find_run(&args.prefix)?;
    let bus = Bus::new("softarm-list", &cfg)?;
    let services = service_ports(&cfg, &bus)?;
    println!("prefix {}", cfg.prefix());
    println!("| service | type | publishers (pid) | subscribers (pid) |");
    println!("|---|---|---|---|");
    for s in &services {
        println!(
            "| {} | {} | {} | {} |",
            s.topic,
            s.topic.type_name(),
            join(&s.publishers),
            join(&s.subscribers)
        );
    }
    Ok(())
}

/// The run's prefix and service for `echo` and `hz`: errors for an unknown service, no run,
/// or a service no stage has opened.
fn open_target(prefix: &PrefixArgs, service: &str) -> anyhow::Result<(RunConfig, Topic)> {
    let t = topic(service)?;
    let cfg = find_run(prefix)?;
    if !exists(&cfg, t)? {
        bail!(
            "no stage of the run `{}` has opened {t} (in a lockstep run there is no \
             {}; see `softarm list --prefix {}`)",
            cfg.prefix(),
            HeartbeatService::NAME,
            cfg.prefix()
        );
    }
    Ok((cfg, t))
}

/// How long a tool waits on its listener before it looks again whether the run still lives.
const WAKE: Duration = Duration::from_millis(500);

/// Whether the tool should stop: SIGINT/SIGTERM (iceoryx2's node reports it), or no live node
/// of the run but the tool's own.
fn should_stop(bus: &Bus, cfg: &RunConfig) -> bool {
    if bus.node().wait(Duration::ZERO).is_err() {
        return true;
    }
    live_nodes(cfg).map_or(true, |n| n.len() <= 1)
}

/// A sample as `field: value` lines in the payload's field order (arrays inline), after a
/// `--- SERVICE` line; made from the payload's `Debug` form `Type { a: 1, b: [2.0, 3.0] }`.
pub fn human(topic: Topic, debug: &str) -> String {
    let mut out = format!("--- {topic}\n");
    let body = debug
        .split_once('{')
        .map_or(debug, |(_, b)| b)
        .trim_end()
        .trim_end_matches('}')
        .trim();
    let mut depth = 0i32;
    let mut field = String::new();
    for c in body.chars() {
        match c {
            '[' | '(' | '{' => depth += 1,
            ']' | ')' | '}' => depth -= 1,
            _ => {}
        }
        if c == ',' && depth == 0 {
            push_field(&mut out, field.trim());
            field.clear();
        } else {
            field.push(c);
        }
    }
    if !field.trim().is_empty() {
        push_field(&mut out, field.trim());
    }
    out
}

/// Appends one `field: value` line, naming the sentinels of `frame_seq` and `command_seq`.
fn push_field(out: &mut String, field: &str) {
    out.push_str(field);
    let sentinel = u64::MAX.to_string();
    match field.split_once(": ") {
        Some(("frame_seq", v)) if v == sentinel => out.push_str(" (no frame)"),
        Some(("command_seq", v)) if v == sentinel => out.push_str(" (no command: safe state)"),
        _ => {}
    }
    out.push('\n');
}

struct Echo<'a> {
    args: &'a EchoArgs,
    cfg: &'a RunConfig,
    topic: Topic,
}

impl TopicVisitor for Echo<'_> {
    type Output = anyhow::Result<()>;
    fn visit<S: ServiceSpec>(self) -> Self::Output
    where
        S::Payload: TopicPayload,
    {
        let bus = Bus::new("softarm-echo", self.cfg)?;
        let rx = bus.open_receiver::<S>()?;
        let mut out: Box<dyn std::io::Write> = match &self.args.json {
            Some(path) => softarm::record::create_output(path, false)
                .with_context(|| format!("creating {}", path.display()))?,
            None => Box::new(std::io::stdout().lock()),
        };
        let mut printed = 0u64;
        if self.args.count == Some(0) {
            return Ok(());
        }
        loop {
            let woke = rx.wait(WAKE)?;
            while let Some(p) = rx.try_receive()? {
                let text = if self.args.json.is_some() {
                    let v = serde_json::to_string(&p).context("encoding a sample as JSON")?;
                    format!("{v}\n")
                } else {
                    human(self.topic, &format!("{p:?}"))
                };
                if out.write_all(text.as_bytes()).is_err() {
                    // A closed pipe (`| head`): done.
                    return Ok(());
                }
                printed += 1;
                if self.args.count.is_some_and(|n| printed >= n) {
                    let _ = out.flush();
                    return Ok(());
                }
            }
            let _ = out.flush();
            if !woke && should_stop(&bus, self.cfg) {
                eprintln!(
                    "softarm echo: the run `{}` ended or was interrupted after {printed} samples",
                    self.cfg.prefix()
                );
                return Ok(());
            }
        }
    }
}

/// `softarm echo`.
pub fn echo(args: &EchoArgs) -> anyhow::Result<()> {
    let (cfg, t) = open_target(&args.prefix, &args.service)?;
    t.visit(Echo {
        args,
        cfg: &cfg,
        topic: t,
    })
}

/// One window of `softarm hz`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateWindow {
    /// Samples in the window.
    pub samples: u64,
    /// Samples per second of stamp time.
    pub rate_hz: f64,
    /// Samples lost (gaps in the sequence numbers) in the window.
    pub lost: u64,
    /// Stamp time the window spans, s.
    pub span_s: f64,
}

/// Windows of samples by their stamps: [`RateMeter::observe`] returns a window once the
/// samples' stamps span `window_ns`.
#[derive(Debug, Clone)]
pub struct RateMeter {
    window_ns: u64,
    first_ns: Option<u64>,
    last_ns: u64,
    intervals: u64,
    loss: LossCounter,
    lost_at_start: u64,
}

impl RateMeter {
    /// A meter of windows of `window_ns` ns of stamp time.
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns: window_ns.max(1),
            first_ns: None,
            last_ns: 0,
            intervals: 0,
            loss: LossCounter::default(),
            lost_at_start: 0,
        }
    }

    /// Feeds one sample's sequence number and stamp; the window it closes, if any (the sample
    /// closing a window also opens the next one).
    pub fn observe(&mut self, seq: u64, t_ns: u64) -> Option<RateWindow> {
        self.loss.observe(seq);
        let Some(first) = self.first_ns else {
            self.first_ns = Some(t_ns);
            self.last_ns = t_ns;
            self.lost_at_start = self.loss.lost();
            return None;
        };
        if t_ns < self.last_ns {
            // A restarted publisher (or a clock that went back): start again.
            self.first_ns = Some(t_ns);
            self.last_ns = t_ns;
            self.intervals = 0;
            self.lost_at_start = self.loss.lost();
            return None;
        }
        self.intervals += 1;
        self.last_ns = t_ns;
        let span = t_ns - first;
        if span < self.window_ns {
            return None;
        }
        let w = RateWindow {
            samples: self.intervals,
            rate_hz: self.intervals as f64 / (span as f64 * 1e-9),
            lost: self.loss.lost() - self.lost_at_start,
            span_s: span as f64 * 1e-9,
        };
        self.first_ns = Some(t_ns);
        self.intervals = 0;
        self.lost_at_start = self.loss.lost();
        Some(w)
    }
}

struct Hz<'a> {
    args: &'a HzArgs,
    cfg: &'a RunConfig,
    topic: Topic,
}

impl TopicVisitor for Hz<'_> {
    type Output = anyhow::Result<()>;
    fn visit<S: ServiceSpec>(self) -> Self::Output
    where
        S::Payload: TopicPayload,
    {
        let bus = Bus::new("softarm-hz", self.cfg)?;
        let rx = bus.open_receiver::<S>()?;
        let window_ns = (self.args.window * 1e9).round() as u64;
        let mut meter = RateMeter::new(window_ns);
        let mut reported = 0u64;
        if self.args.count == Some(0) {
            return Ok(());
        }
        let mut wall = Instant::now();
        loop {
            let woke = rx.wait(WAKE)?;
            while let Some(p) = rx.try_receive()? {
                if let Some(w) = meter.observe(p.seq(), p.t_ns()) {
                    let wall_s = wall.elapsed().as_secs_f64();
                    wall = Instant::now();
                    println!(
                        "{}: rate {:.1} Hz ({} samples over {:.3} s of stamps), lost {}, wall {:.3} s",
                        self.topic, w.rate_hz, w.samples, w.span_s, w.lost, wall_s
                    );
                    reported += 1;
                    if self.args.count.is_some_and(|n| reported >= n) {
                        return Ok(());
                    }
                }
            }
            if !woke && should_stop(&bus, self.cfg) {
                eprintln!(
                    "softarm hz: the run `{}` ended or was interrupted after {reported} windows",
                    self.cfg.prefix()
                );
                return Ok(());
            }
        }
    }
}

/// `softarm hz`.
pub fn hz(args: &HzArgs) -> anyhow::Result<()> {
    if !(args.window.is_finite() && args.window > 0.0) {
        bail!(
            "--window must be a number of seconds > 0, not {}",
            args.window
        );
    }
    let (cfg, t) = open_target(&args.prefix, &args.service)?;
    t.visit(Hz {
        args,
        cfg: &cfg,
        topic: t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meter_counts_rate_and_gaps_by_stamps() {
        let mut m = RateMeter::new(100_000_000); // 0.1 s
        let mut windows = Vec::new();
        // 1 kHz, seq 50..=59 missing.
        for seq in (0..350u64).filter(|s| !(50..60).contains(s)) {
            if let Some(w) = m.observe(seq, seq * 1_000_000) {
                windows.push(w);
            }
        }
        assert_eq!(windows.len(), 3);
        assert_eq!(windows[0].samples, 90); // 100 ms of intervals, 10 samples lost
        assert!((windows[0].span_s - 0.1).abs() < 1e-12);
        assert!((windows[0].rate_hz - 900.0).abs() < 1e-9);
        assert_eq!(windows[0].lost, 10);
        assert_eq!((windows[1].samples, windows[1].lost), (100, 0));
        assert!((windows[1].rate_hz - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn meter_restarts_when_stamps_go_back() {
        let mut m = RateMeter::new(10);
        assert_eq!(m.observe(0, 100), None);
        assert_eq!(m.observe(1, 105), None);
        assert_eq!(m.observe(0, 0), None); // restarted publisher
        let w = m.observe(1, 10).expect("a window");
        assert_eq!((w.samples, w.lost), (1, 0));
    }

    #[test]
    fn unknown_service_names_the_known_ones() {
        let e = topic("softarm/nope").expect_err("unknown");
        assert!(e.to_string().contains("softarm/marker"), "{e}");
        assert_eq!(topic("rig").expect("rig"), Topic::Rig);
    }

    #[test]
    fn human_lists_fields_in_order() {
        let m = softarm::msg::MarkerSample::new(3, 4, 5, 6, [0.5, -1.0, 2.0]);
        let text = human(Topic::Marker, &format!("{m:?}"));
        assert_eq!(
            text,
            "--- softarm/marker\nseq: 3\nt_ns: 4\nframe_seq: 5\nt_capture_ns: 6\n\
             position_m: [0.5, -1.0, 2.0]\nvelocity_m_s: [0.0, 0.0, 0.0]\nflags: 1\n\
             _pad: [0, 0, 0, 0]\n"
        );
    }

    #[test]
    fn human_names_the_no_frame_and_no_command_sentinels() {
        let m = softarm::msg::MarkerSample::no_frame(3, 4);
        let text = human(Topic::Marker, &format!("{m:?}"));
        assert!(
            text.contains("\nframe_seq: 18446744073709551615 (no frame)\n"),
            "{text}"
        );
        let a = softarm::msg::AppliedPressure::default();
        let text = human(Topic::Applied, &format!("{a:?}"));
        assert!(
            text.contains("\ncommand_seq: 18446744073709551615 (no command: safe state)\n"),
            "{text}"
        );
        let mut a = a;
        a.command_seq = 0;
        a.frame_seq = 0;
        let text = human(Topic::Applied, &format!("{a:?}"));
        assert!(text.contains("\ncommand_seq: 0\nframe_seq: 0\n"), "{text}");
    }
}
