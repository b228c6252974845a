//! The baselines of `softarm bench`: a bare chain of four minimal forwarding processes of the
//! critical path's shape (source -> hop -> hop -> sink, like camera -> estimator -> smc ->
//! pressure-io), over iceoryx2 or over Unix domain sockets.
//!
//! Over iceoryx2 the chain uses the pipeline's own services (`softarm/marker`, `state`,
//! `command`: the same payloads, sizes and QoS) in a prefix of its own, and every process waits
//! on a WaitSet as the pipeline's do ([`Transport::Iceoryx2`], events over Unix datagram
//! sockets), or on its one listener with a blocking `sem_wait` ([`Transport::Semaphore`], the
//! [`Sem`] flavour; the sink's idle end is an [`Alarm`]), or with the same semaphore events
//! through the pipeline's own [`Input`] with its wait window ([`Transport::SemaphoreWindow`],
//! `--wait window` of the stages). Over Unix domain sockets each hop is a blocking
//! `UnixStream` carrying the same payloads encoded with bincode (fixed-size integers, the same
//! byte counts), which is what a user would write without shared memory. Each forwarder copies
//! the hop stamps like the real stages; the sink takes "camera publish -> received by the last
//! process" of every sample and prints its percentiles as one `RESULT` line.
//!
//! The processes are the hidden subcommand `softarm bench-hop`, started by [`run_chain`].

use std::io::{BufRead, BufReader, Read as _, Write as _};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::{Serialize, de::DeserializeOwned};
use softarm::msg::{MarkerSample, Percentiles, PressureCommand, StateEstimate};
use softarm::pipeline::affinity::{self, CRITICAL_STAGES, CpuList, CpuPlan};
use softarm::pipeline::alarm::{ALARM, Alarm, Input};
use softarm::pipeline::window::{SpinWindow, WaitPolicy};
use softarm::pipeline::{self, replay};
use softarm::services::{
    Bus, CommandService, Events, MarkerService, PREFIX_ENV, Receiver, RunConfig, Sem, ServiceSpec,
    StateService, cleanup_prefix,
};

/// The transport of a chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// iceoryx2 shared memory, WaitSet wake-ups.
    Iceoryx2,
    /// iceoryx2 shared memory with semaphore events ([`Sem`]), blocking listener waits.
    Semaphore,
    /// The same semaphore events, each process waiting on an [`Input`] with the wait window of
    /// `--wait window` around the next sample's expected arrival (a source period after the
    /// last).
    SemaphoreWindow,
    /// Unix domain stream sockets, blocking reads.
    Uds,
}

impl Transport {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Semaphore => "semaphore",
            Transport::SemaphoreWindow => "semaphore-window",
            Transport::Uds => "uds",
        }
    }
}

/// A process of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    /// Publishes markers at the camera's rate (like camera-sim).
    Source,
    /// Marker in, state out (like the estimator).
    First,
    /// State in, command out (like the smc).
    Second,
    /// Command in; measures (like pressure-io).
    Sink,
}

/// Arguments of the hidden `softarm bench-hop` (one process of a baseline chain).
#[derive(Debug, Args)]
pub struct HopArgs {
    /// The transport.
    #[arg(long, value_enum)]
    transport: Transport,
    /// This process's place in the chain.
    #[arg(long, value_enum)]
    role: Role,
    /// Samples the source sends (and the sink expects).
    #[arg(long, default_value_t = 1000)]
    count: u64,
    /// Rate of the source, Hz.
    #[arg(long, default_value_t = 120.0)]
    rate_hz: f64,
    /// Directory of the sockets (uds).
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// The wait window (semaphore-window), us: BEFORE:AFTER.
    #[arg(long, default_value = "200:200", value_name = "BEFORE:AFTER")]
    wait_window_us: SpinWindow,
}

/// How long a sink waits after the last sample before it reports (the source is done).
const IDLE_END: Duration = Duration::from_secs(2);

const ROLES: [Role; 4] = [Role::Sink, Role::Second, Role::First, Role::Source];

fn role_name(r: Role) -> &'static str {
    match r {
        Role::Source => "source",
        Role::First => "first",
        Role::Second => "second",
        Role::Sink => "sink",
    }
}

/// The estimator-like hop: a state carrying the marker's stamps.
fn forward_marker(m: &MarkerSample, seq: u64, received_ns: u64) -> StateEstimate {
    let now = pipeline::monotonic_ns();
    StateEstimate {
        seq,
        t_ns: now,
        frame_seq: m.frame_seq,
        t_capture_ns: m.t_capture_ns,
        t_camera_publish_ns: m.t_ns,
        t_estimator_receive_ns: received_ns,
        t_estimator_publish_ns: now,
        tip_position_m: m.position_m,
        ..StateEstimate::default()
    }
}

/// The smc-like hop: a command carrying the state's stamps.
fn forward_state(s: &StateEstimate, seq: u64, received_ns: u64) -> PressureCommand {
    let now = pipeline::monotonic_ns();
    let mut c = PressureCommand {
        seq,
        t_ns: now,
        t_tick_ns: received_ns,
        t_smc_publish_ns: now,
        ..PressureCommand::default()
    };
    c.trace_from(s, received_ns);
    c
}

fn marker(seq: u64) -> MarkerSample {
    let now = pipeline::monotonic_ns();
    MarkerSample::new(seq, now, seq, now, [0.0, 0.0, 0.56])
}

fn result_line(lat: &mut [u64]) -> String {
    let p = replay::percentiles(lat);
    format!(
        "RESULT {} {} {} {} {}",
        lat.len(),
        p.p50_ns,
        p.p99_ns,
        p.p999_ns,
        p.max_ns
    )
}

/// Runs one process of a chain (`softarm bench-hop`).
pub fn hop(args: &HopArgs) -> anyhow::Result<()> {
    pipeline::install_signal_handler();
    match args.transport {
        Transport::Iceoryx2 => hop_iceoryx2(args),
        Transport::Semaphore => hop_semaphore(args),
        Transport::SemaphoreWindow => hop_window(args),
        Transport::Uds => hop_uds(args),
    }
}

/// Sleeps on `rx`'s semaphore until a notification; `false` on SIGINT/SIGTERM.
fn wait_sem<S: softarm::services::ServiceSpec>(
    rx: &Receiver<S, Sem>,
    on_event: impl FnMut(iceoryx2::prelude::EventId),
) -> anyhow::Result<bool> {
    match rx.wait_blocking(on_event) {
        Ok(_) => Ok(!pipeline::stop_requested()),
        Err(_) if pipeline::stop_requested() => Ok(false),
        Err(e) => Err(e.into()),
    }
}

fn hop_semaphore(args: &HopArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::from_env()?;
    let bus = Bus::<Sem>::create(role_name(args.role), &cfg)?;
    match args.role {
        Role::Source => sem_source(&bus.open_sender::<MarkerService>()?, args)?,
        Role::First => {
            let rx = bus.open_receiver::<MarkerService>()?;
            let out = bus.open_sender::<StateService>()?;
            pipeline::ready("first");
            let mut seq = 0;
            while wait_sem(&rx, |_| {})? {
                while let Some(m) = rx.try_receive()? {
                    let received = pipeline::monotonic_ns();
                    out.send(forward_marker(&m, seq, received))?;
                    seq += 1;
                }
            }
        }
        Role::Second => {
            let rx = bus.open_receiver::<StateService>()?;
            let out = bus.open_sender::<CommandService>()?;
            pipeline::ready("second");
            let mut seq = 0;
            while wait_sem(&rx, |_| {})? {
                while let Some(s) = rx.try_receive()? {
                    let received = pipeline::monotonic_ns();
                    out.send(forward_state(&s, seq, received))?;
                    seq += 1;
                }
            }
        }
        Role::Sink => {
            let rx = bus.open_receiver::<CommandService>()?;
            let alarm = Alarm::new::<CommandService, Sem>("sink-alarm", &cfg)?;
            pipeline::ready("sink");
            let idle_ns = IDLE_END.as_nanos() as u64;
            alarm.set(pipeline::monotonic_ns() + idle_ns);
            let mut lat = Vec::with_capacity(args.count as usize);
            loop {
                let mut idle = false;
                if !wait_sem(&rx, |id| idle |= id == ALARM)? {
                    break;
                }
                let mut got = false;
                while let Some(c) = rx.try_receive()? {
                    let written = pipeline::monotonic_ns();
                    lat.push(written.saturating_sub(c.t_camera_publish_ns));
                    got = true;
                }
                if (lat.len() as u64) >= args.count || (idle && !got && !lat.is_empty()) {
                    break;
                }
                if got || idle {
                    alarm.set(pipeline::monotonic_ns() + idle_ns);
                }
            }
            println!("{}", result_line(&mut lat));
        }
    }
    Ok(())
}

/// The source of the semaphore chains: a marker every period, slept for.
fn sem_source<T: iceoryx2::service::Service>(
    out: &softarm::services::Sender<MarkerService, T>,
    args: &HopArgs,
) -> anyhow::Result<()> {
    paced_source(args, |seq| {
        out.send(marker(seq)).map(drop).map_err(Into::into)
    })
}

/// Tells the launcher the source is ready, then calls `send` with sequence numbers 0.. once a
/// period (`--rate-hz`), `--count` times, sleeping between; stops early on a stop request.
fn paced_source(
    args: &HopArgs,
    mut send: impl FnMut(u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    pipeline::ready("source");
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(1.0));
    let start = Instant::now();
    for seq in 0..args.count {
        let due = start + period * (seq as u32 + 1);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        if pipeline::stop_requested() {
            break;
        }
        send(seq)?;
    }
    Ok(())
}

/// A forwarder of the window chain: waits on `input` with its window, sends `forward` of every
/// sample (each a new frame) until a stop request.
fn forward_window<S: ServiceSpec, O: ServiceSpec>(
    input: &Input<S>,
    out: &softarm::services::Sender<O>,
    frame_of: impl Fn(&S::Payload) -> u64,
    forward: impl Fn(&S::Payload, u64, u64) -> O::Payload,
) -> anyhow::Result<()> {
    let mut seq = 0;
    while input.wait_until(None)?.is_some() {
        while let Some(m) = input.receiver().try_receive()? {
            let received = pipeline::monotonic_ns();
            input.saw_frame(frame_of(&m), received);
            out.send(forward(&m, seq, received))?;
            seq += 1;
        }
    }
    Ok(())
}

fn hop_window(args: &HopArgs) -> anyhow::Result<()> {
    // A bus of the default flavour on a run with semaphore events: the critical path's
    // services' events are semaphores, as in the pipeline.
    let cfg = RunConfig::from_env()?.with_events(Events::Semaphore);
    let bus = Bus::new(role_name(args.role), &cfg)?;
    let policy = WaitPolicy::Window(args.wait_window_us);
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(1.0));
    match args.role {
        Role::Source => sem_source(&bus.open_sender::<MarkerService>()?, args)?,
        Role::First => {
            let rx = Input::<MarkerService>::open(&bus, "first-alarm")?.with_wait(policy, period);
            let out = bus.open_sender::<StateService>()?;
            pipeline::ready("first");
            forward_window(&rx, &out, |m| m.frame_seq, forward_marker)?;
        }
        Role::Second => {
            let rx = Input::<StateService>::open(&bus, "second-alarm")?.with_wait(policy, period);
            let out = bus.open_sender::<CommandService>()?;
            pipeline::ready("second");
            forward_window(&rx, &out, |s| s.frame_seq, forward_state)?;
        }
        Role::Sink => {
            let rx = Input::<CommandService>::open(&bus, "sink-alarm")?.with_wait(policy, period);
            pipeline::ready("sink");
            let idle_ns = IDLE_END.as_nanos() as u64;
            let mut idle_at = pipeline::monotonic_ns() + idle_ns;
            let mut lat = Vec::with_capacity(args.count as usize);
            while let Some(woke) = rx.wait_until(Some(idle_at))? {
                let mut got = false;
                while let Some(c) = rx.receiver().try_receive()? {
                    let written = pipeline::monotonic_ns();
                    lat.push(written.saturating_sub(c.t_camera_publish_ns));
                    rx.saw_frame(c.frame_seq, written);
                    got = true;
                }
                if (lat.len() as u64) >= args.count || (woke.alarm && !got && !lat.is_empty()) {
                    break;
                }
                if got || woke.alarm {
                    idle_at = pipeline::monotonic_ns() + idle_ns;
                }
            }
            println!("{}", result_line(&mut lat));
        }
    }
    Ok(())
}

/// The listener of `rx` on socket events, for a WaitSet.
fn socket_listener<S: softarm::services::ServiceSpec>(
    rx: &Receiver<S>,
) -> anyhow::Result<&iceoryx2::port::listener::Listener<softarm::services::Ipc>> {
    rx.listener()
        .with_context(|| format!("{}: a WaitSet chain needs socket events", S::NAME))
}

fn hop_iceoryx2(args: &HopArgs) -> anyhow::Result<()> {
    // The WaitSet chain: every event on sockets (a WaitSet cannot wait on a semaphore).
    let cfg = RunConfig::from_env()?.with_events(Events::Socket);
    let bus = Bus::new(role_name(args.role), &cfg)?;
    let waitset = pipeline::waitset()?;
    match args.role {
        Role::Source => {
            let out = bus.open_sender::<MarkerService>()?;
            pipeline::ready("source");
            let timer = waitset
                .attach_interval(Duration::from_secs_f64(1.0 / args.rate_hz.max(1.0)))
                .map_err(pipeline::attach_error("the source timer"))?;
            let mut seq = 0;
            pipeline::run_waitset(&waitset, |id| {
                if id.has_event_from(&timer) {
                    out.send(marker(seq))?;
                    seq += 1;
                }
                Ok(seq < args.count)
            })?;
        }
        Role::First => {
            let rx = bus.open_receiver::<MarkerService>()?;
            let out = bus.open_sender::<StateService>()?;
            pipeline::ready("first");
            let guard = waitset
                .attach_notification(socket_listener(&rx)?)
                .map_err(pipeline::attach_error(MarkerService::NAME))?;
            let mut seq = 0;
            pipeline::run_waitset(&waitset, |id| {
                if id.has_event_from(&guard) {
                    rx.drain_notifications()?;
                    while let Some(m) = rx.try_receive()? {
                        let received = pipeline::monotonic_ns();
                        out.send(forward_marker(&m, seq, received))?;
                        seq += 1;
                    }
                }
                Ok(true)
            })?;
        }
        Role::Second => {
            let rx = bus.open_receiver::<StateService>()?;
            let out = bus.open_sender::<CommandService>()?;
            pipeline::ready("second");
            let guard = waitset
                .attach_notification(socket_listener(&rx)?)
                .map_err(pipeline::attach_error(StateService::NAME))?;
            let mut seq = 0;
            pipeline::run_waitset(&waitset, |id| {
                if id.has_event_from(&guard) {
                    rx.drain_notifications()?;
                    while let Some(s) = rx.try_receive()? {
                        let received = pipeline::monotonic_ns();
                        out.send(forward_state(&s, seq, received))?;
                        seq += 1;
                    }
                }
                Ok(true)
            })?;
        }
        Role::Sink => {
            let rx = bus.open_receiver::<CommandService>()?;
            pipeline::ready("sink");
            let guard = waitset
                .attach_deadline(socket_listener(&rx)?, IDLE_END)
                .map_err(pipeline::attach_error(CommandService::NAME))?;
            let mut lat = Vec::with_capacity(args.count as usize);
            pipeline::run_waitset(&waitset, |id| {
                if id.has_event_from(&guard) {
                    rx.drain_notifications()?;
                    while let Some(c) = rx.try_receive()? {
                        let written = pipeline::monotonic_ns();
                        lat.push(written.saturating_sub(c.t_camera_publish_ns));
                    }
                } else if id.has_missed_deadline(&guard) && !lat.is_empty() {
                    return Ok(false);
                }
                Ok((lat.len() as u64) < args.count)
            })?;
            println!("{}", result_line(&mut lat));
        }
    }
    Ok(())
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_fixed_int_encoding()
}

fn encoded_len<T: Serialize + Default>() -> anyhow::Result<usize> {
    let mut buf = [0u8; 512];
    Ok(bincode::serde::encode_into_slice(
        T::default(),
        &mut buf,
        bincode_config(),
    )?)
}

/// Reads one fixed-size record; `None` at the end of the stream.
fn read_record<T: DeserializeOwned>(
    s: &mut UnixStream,
    buf: &mut [u8],
) -> anyhow::Result<Option<T>> {
    match s.read_exact(buf) {
        Ok(()) => Ok(Some(
            bincode::serde::decode_from_slice(buf, bincode_config())?.0,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(None),
        Err(e) => Err(e.into()),
    }
}

fn write_record<T: Serialize>(s: &mut UnixStream, v: &T, buf: &mut [u8]) -> anyhow::Result<()> {
    let n = bincode::serde::encode_into_slice(v, buf, bincode_config())?;
    s.write_all(&buf[..n])?;
    Ok(())
}

fn socket(dir: &Path, r: Role) -> PathBuf {
    dir.join(format!("{}.sock", role_name(r)))
}

/// Binds this role's socket, says READY and accepts its one upstream connection.
fn accept(dir: &Path, r: Role) -> anyhow::Result<UnixStream> {
    let path = socket(dir, r);
    let _ = std::fs::remove_file(&path);
    let l = UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
    pipeline::ready(role_name(r));
    Ok(l.accept()?.0)
}

fn connect(dir: &Path, r: Role) -> anyhow::Result<UnixStream> {
    let path = socket(dir, r);
    UnixStream::connect(&path).with_context(|| format!("connecting to {}", path.display()))
}

fn hop_uds(args: &HopArgs) -> anyhow::Result<()> {
    let dir = args
        .dir
        .as_deref()
        .context("--dir is required with --transport uds")?;
    let mut buf = [0u8; 512];
    match args.role {
        Role::Source => {
            let mut out = connect(dir, Role::First)?;
            paced_source(args, |seq| write_record(&mut out, &marker(seq), &mut buf))?;
        }
        Role::First => {
            let mut out = connect(dir, Role::Second)?;
            let mut rx = accept(dir, Role::First)?;
            let len = encoded_len::<MarkerSample>()?;
            let mut seq = 0;
            while let Some(m) = read_record::<MarkerSample>(&mut rx, &mut buf[..len])? {
                let received = pipeline::monotonic_ns();
                let mut wbuf = [0u8; 512];
                write_record(&mut out, &forward_marker(&m, seq, received), &mut wbuf)?;
                seq += 1;
            }
        }
        Role::Second => {
            let mut out = connect(dir, Role::Sink)?;
            let mut rx = accept(dir, Role::Second)?;
            let len = encoded_len::<StateEstimate>()?;
            let mut seq = 0;
            while let Some(s) = read_record::<StateEstimate>(&mut rx, &mut buf[..len])? {
                let received = pipeline::monotonic_ns();
                let mut wbuf = [0u8; 512];
                write_record(&mut out, &forward_state(&s, seq, received), &mut wbuf)?;
                seq += 1;
            }
        }
        Role::Sink => {
            let mut rx = accept(dir, Role::Sink)?;
            let len = encoded_len::<PressureCommand>()?;
            let mut lat = Vec::with_capacity(args.count as usize);
            while let Some(c) = read_record::<PressureCommand>(&mut rx, &mut buf[..len])? {
                let written = pipeline::monotonic_ns();
                lat.push(written.saturating_sub(c.t_camera_publish_ns));
            }
            println!("{}", result_line(&mut lat));
        }
    }
    Ok(())
}

/// A started process of a chain with its stdout lines.
struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// Starts `program args`, places it on `cpus` (if given) and waits up to `timeout` for a line
/// starting with `READY`.
pub fn start_ready(
    program: &Path,
    args: &[String],
    env: &[(String, String)],
    cpus: Option<&CpuList>,
    timeout: Duration,
) -> anyhow::Result<(Child, mpsc::Receiver<String>)> {
    let mut cmd = Command::new(program);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", program.display()))?;
    affinity::place_child(&mut child, cpus)
        .with_context(|| format!("placing {}", program.display()))?;
    let stdout = child.stdout.take().context("stdout")?;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        // Keep reading after the receiver is gone: a closed pipe would fail the child's writes.
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(l) if l.starts_with("READY") => return Ok((child, rx)),
            Ok(_) => {}
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                bail!(
                    "{} printed no READY line within {timeout:?}",
                    program.display()
                );
            }
        }
    }
}

/// What one chain run measured.
#[derive(Debug, Clone, Copy)]
pub struct ChainRun {
    /// "camera publish -> received by the sink".
    pub latency: Percentiles,
    /// Samples the sink received.
    pub samples: u64,
    /// CPU time of the chain's four processes (all their threads), ms per second of the run:
    /// 1000 would be one core kept busy. A process that busy-polls shows here.
    pub cpu_ms_per_s: f64,
    /// Involuntary context switches of the four processes per second of the run (a process
    /// preempted while it still wanted the CPU).
    pub involuntary_per_s: f64,
}

/// CPU time (ns: user and system, all threads, ended ones included, from `/proc/PID/stat`;
/// clock-tick resolution) and involuntary context switches (`/proc/PID/task/*/status`, the
/// live threads) of `pid` so far. Readable until the process is reaped.
pub fn cpu_of(pid: u32) -> anyhow::Result<(u64, u64)> {
    let stat_path = format!("/proc/{pid}/stat");
    let stat =
        std::fs::read_to_string(&stat_path).with_context(|| format!("reading {stat_path}"))?;
    // The command name may hold spaces: the fields follow its closing parenthesis.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest.split_whitespace().collect())
        .unwrap_or_default();
    let field = |n: usize| -> anyhow::Result<u64> {
        fields
            .get(n - 3)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("field {n} of {stat_path}"))
    };
    let ticks = field(14)? + field(15)?;
    // /proc counts in USER_HZ, 100 per second on Linux whatever the kernel's own tick.
    let hz = 100u64;
    let mut invol = 0u64;
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for task in tasks.flatten() {
            // A thread that ended meanwhile is skipped.
            if let Ok(s) = std::fs::read_to_string(task.path().join("status")) {
                invol += s
                    .lines()
                    .find_map(|l| l.strip_prefix("nonvoluntary_ctxt_switches:"))
                    .and_then(|v| v.trim().parse::<u64>().ok())
                    .unwrap_or(0);
            }
        }
    }
    Ok((ticks * 1_000_000_000 / hz, invol))
}

/// Runs a chain of `count` samples at `rate_hz`, every process placed on the critical path's
/// CPUs of `plan` (as the pipeline's camera, estimator, smc and pressure-io are), the window
/// chain's with `window`; returns
/// "camera publish -> sink" percentiles, the number of samples the sink received and the
/// processes' CPU time.
pub fn run_chain(
    transport: Transport,
    count: u64,
    rate_hz: f64,
    plan: &CpuPlan,
    window: SpinWindow,
) -> anyhow::Result<ChainRun> {
    let exe = std::env::current_exe().context("the softarm executable")?;
    let cfg = RunConfig::unique("chain");
    let dir = std::env::temp_dir().join(format!("softarm-chain-{}", cfg.prefix()));
    std::fs::create_dir_all(&dir)?;
    let env = vec![(PREFIX_ENV.to_string(), cfg.prefix().to_string())];
    let result = (|| {
        let mut procs: Vec<Proc> = Vec::new();
        for role in ROLES {
            let args: Vec<String> = [
                "bench-hop",
                "--transport",
                transport.name(),
                "--role",
                role_name(role),
                "--count",
                &count.to_string(),
                "--rate-hz",
                &rate_hz.to_string(),
                "--dir",
                &dir.display().to_string(),
                "--wait-window-us",
                &window.to_string(),
            ]
            .iter()
            .map(ToString::to_string)
            .collect();
            let cpus = plan.for_stage(CRITICAL_STAGES[0]);
            let (child, lines) = start_ready(&exe, &args, &env, cpus, Duration::from_secs(30))?;
            procs.push(Proc { child, lines });
        }
        let t_start = Instant::now();
        let mut cpu0 = Vec::new();
        for p in &procs {
            cpu0.push(cpu_of(p.child.id())?);
        }
        // The sink reports when it has every sample, or 2 s after the last one.
        let hang_guard = Duration::from_secs_f64(count as f64 / rate_hz.max(1.0) + 30.0);
        let line = procs[0]
            .lines
            .recv_timeout(hang_guard)
            .context("the chain's sink reported nothing")?;
        let v: Vec<u64> = line
            .strip_prefix("RESULT ")
            .context("the sink's report")?
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        anyhow::ensure!(v.len() == 5, "the sink's report `{line}`");
        // The forwarders are still running; the sink has just ended (its /proc entry stays
        // until it is reaped, below).
        let wall = t_start.elapsed().as_secs_f64().max(1e-9);
        let (mut cpu_ns, mut invol) = (0u64, 0u64);
        for (p, (ns0, inv0)) in procs.iter().zip(&cpu0) {
            if let Ok((ns, inv)) = cpu_of(p.child.id()) {
                cpu_ns += ns.saturating_sub(*ns0);
                invol += inv.saturating_sub(*inv0);
            }
        }
        // Stop the forwarders (SIGTERM; they end cleanly) and reap everything.
        for p in &procs {
            let _ = Command::new("kill")
                .args(["-TERM", &p.child.id().to_string()])
                .status();
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        for p in &mut procs {
            while matches!(p.child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        Ok(ChainRun {
            latency: Percentiles {
                p50_ns: v[1],
                p99_ns: v[2],
                p999_ns: v[3],
                max_ns: v[4],
            },
            samples: v[0],
            cpu_ms_per_s: cpu_ns as f64 / 1e6 / wall,
            involuntary_per_s: invol as f64 / wall,
        })
    })();
    let _ = std::fs::remove_dir_all(&dir);
    let _ = cleanup_prefix(cfg.prefix());
    result
}
