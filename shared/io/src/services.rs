//! Every shared-memory service of softarm, defined once: name, payload, QoS, event companion,
//! and the helpers through which every process and test opens them.
//!
//! A service is a type implementing the sealed trait [`ServiceSpec`]; only this module can
//! implement it, so a port can only be opened with the payload and the QoS defined here:
//!
//! ```no_run
//! # use softarm::services::{Bus, MarkerService, RunConfig};
//! # use softarm::msg::MarkerSample;
//! # fn main() -> Result<(), softarm::services::BusError> {
//! let cfg = RunConfig::from_env()?; // SOFTARM_IOX2_PREFIX, or the default prefix
//! let bus = Bus::new("camera", &cfg)?;
//! let marker = bus.open_sender::<MarkerService>()?; // publisher + notifier
//! marker.send(MarkerSample::new(0, 0, 0, 0, [0.0, 0.0, 0.56]))?;
//! # Ok(()) }
//! ```
//!
//! Each publish-subscribe service has an event companion of the same name (`.event()`): a
//! publisher's `send` wakes nobody, so [`Sender::send`] notifies after sending and a consumer
//! waits on the [`Receiver`]'s listener (directly or in a WaitSet).
//!
//! Runs are isolated by the iceoryx2 file prefix of [`RunConfig`]; [`cleanup_prefix`] removes
//! what a run leaves behind in `/dev/shm` and `/tmp/iceoryx2` (a `global_mgmt` file that nothing
//! removes, and the files of processes killed with SIGKILL).

use std::cell::{Cell, OnceCell};
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    EventId, FileName, MessagingPattern, Node, NodeBuilder, NodeName, SemanticString, ServiceName,
    ZeroCopySend, ipc,
};
use iceoryx2::service::Service as IoxService;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;

use crate::msg::{
    AppliedPressure, Goal, GoalStatus, LatencySummary, LauncherHeartbeat, LossCounter,
    MarkerSample, PressureCommand, RigState, Setpoint, Stamped, StateEstimate, service_names,
};

/// The default iceoryx2 service flavour of softarm's ports: inter-process, single-threaded
/// ports, events over Unix datagram sockets (a WaitSet can wait on them).
pub type Ipc = ipc::Service;
/// A publisher of the service `S` (of the flavour `T`).
pub type PublisherOf<S, T = Ipc> = Publisher<T, <S as ServiceSpec>::Payload, ()>;
/// A subscriber of the service `S` (of the flavour `T`).
pub type SubscriberOf<S, T = Ipc> = Subscriber<T, <S as ServiceSpec>::Payload, ()>;
/// A listener of an event companion (of the flavour `T`).
pub type ListenerOf<T = Ipc> = Listener<T>;

/// The flavour of [`Ipc`] with semaphore events: everything else (shared memory, connections,
/// node monitoring, file names) is `ipc::Service`'s, but a notifier posts a process-shared
/// POSIX semaphore in the event's shared memory instead of sending a datagram.
///
/// Why: the wake-up, not the copy, is the cost of a hop (`softarm bench`). A semaphore has no
/// file descriptor, so a WaitSet cannot wait on such a listener; a stage waits on its one
/// listener with [`Listener::blocking_wait`] (`sem_wait`, a futex sleep in the kernel), and its
/// deadlines come from [`crate::pipeline::alarm`], a thread that notifies the same listener.
/// Never `timed_wait` on it: in iceoryx2 0.10 a timed wait on a semaphore with
/// `CLOCK_MONOTONIC` is an adaptive wait (`iceoryx2-bb-posix` `semaphore.rs` `timed_wait` ->
/// `AdaptiveWait`): it yields in a loop, then sleeps in 100 us steps, which busy-polls the CPU.
///
/// All ends of a service must use the same flavour: a port of the other flavour fails to open
/// or is never woken. The Python bindings open `ipc::Service` only. Which services use it in
/// a run is the run's [`Events`] (the critical path's three hops, by default); a [`Bus`] of
/// the default flavour opens those through a `Sem` companion node.
#[derive(Debug, Clone)]
pub struct Sem {}

impl iceoryx2::service::Service for Sem {
    type StaticStorage = <Ipc as iceoryx2::service::Service>::StaticStorage;
    type ConfigSerializer = <Ipc as iceoryx2::service::Service>::ConfigSerializer;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::PersistentDynamicStorage<T>;
    type Bag = <Ipc as iceoryx2::service::Service>::Bag;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::DynamicStorage<T>;
    type ServiceNameHasher = <Ipc as iceoryx2::service::Service>::ServiceNameHasher;
    type SharedMemory = <Ipc as iceoryx2::service::Service>::SharedMemory;
    type ResizableSharedMemory = <Ipc as iceoryx2::service::Service>::ResizableSharedMemory;
    type Connection = <Ipc as iceoryx2::service::Service>::Connection;
    type Event = iceoryx2_cal::event::SemaphoreShmCountingBitSet;
    type Monitoring = <Ipc as iceoryx2::service::Service>::Monitoring;
    type Reactor = <Ipc as iceoryx2::service::Service>::Reactor;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> =
        <Ipc as iceoryx2::service::Service>::ArcThreadSafetyPolicy<T>;
    type BlackboardMgmt<K: Send + Sync + Debug + ZeroCopySend + 'static> =
        <Ipc as iceoryx2::service::Service>::BlackboardMgmt<K>;
    type BlackboardPayload = <Ipc as iceoryx2::service::Service>::BlackboardPayload;
    type UniqueId = <Ipc as iceoryx2::service::Service>::UniqueId;
}

impl iceoryx2::service::internal::ServiceInternal<Sem> for Sem {}

/// How the events of the critical path's services ([`ServiceSpec::CRITICAL_PATH`]:
/// `softarm/marker`, `softarm/state`, `softarm/command`) are delivered in a run: every end of
/// those event services must use the same mechanism, so the run's [`RunConfig`] carries it and
/// every [`Bus`] opens their notifiers and listeners with it. Every other service's events are
/// always sockets ([`Ipc`]): their stages (recorder, feedforward, rig-sim) wait on WaitSets
/// with timers and other file descriptors, and the Python client opens `ipc::Service` only.
///
/// The critical path's stages wait the same way with either mechanism: one blocking wait on
/// their one listener, their deadlines notified to it by a [`crate::pipeline::alarm::Alarm`]
/// (a semaphore has no file descriptor, so a WaitSet cannot wait on it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Events {
    /// Semaphore events ([`Sem`]): a notification posts a process-shared semaphore, the
    /// listener sleeps in `sem_wait` (a futex). The faster (`softarm bench`), the default.
    #[default]
    Semaphore,
    /// `ipc::Service`'s events: a datagram on a Unix socket.
    Socket,
}

impl Events {
    /// The name used on the command line (`--events`) and in reports.
    pub const fn name(self) -> &'static str {
        match self {
            Events::Semaphore => "semaphore",
            Events::Socket => "socket",
        }
    }
}

/// Environment variable through which a launcher hands the run's prefix to its processes.
pub const PREFIX_ENV: &str = "SOFTARM_IOX2_PREFIX";
/// Prefix used when none is given: isolates softarm from other iceoryx2 users on the machine.
pub const DEFAULT_PREFIX: &str = "softarm_";
/// Directory of POSIX shared memory on Linux, where iceoryx2 keeps its segments.
pub const SHM_DIR: &str = "/dev/shm";

/// Errors of opening nodes, services and ports, and of cleaning up a run.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The prefix is not a valid iceoryx2 file name.
    #[error(
        "invalid iceoryx2 prefix `{prefix}`: {reason} (use ASCII letters, digits and `_`, \
         at most 64 bytes)"
    )]
    InvalidPrefix {
        /// The prefix given.
        prefix: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The node name is not a valid iceoryx2 node name.
    #[error("invalid iceoryx2 node name `{name}`")]
    InvalidNodeName {
        /// The name given.
        name: String,
    },
    /// The node could not be created.
    #[error("cannot create iceoryx2 node `{name}` with prefix `{prefix}`: {source}")]
    Node {
        /// Node name.
        name: String,
        /// The run's prefix.
        prefix: String,
        /// What iceoryx2 reported.
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// A service name of this module is not a valid iceoryx2 service name (a build defect).
    #[error("invalid iceoryx2 service name `{service}`")]
    InvalidServiceName {
        /// The name.
        service: &'static str,
    },
    /// The service exists with another payload type, size or alignment.
    #[error(
        "service `{service}` exists with payload {existing}, but this process uses `{type_name}` \
         (size {size}, alignment {align}): the processes were built from different versions of \
         softarm::msg, or a client declares the type differently (see docs/wire-format.md)"
    )]
    IncompatibleTypes {
        /// Service name.
        service: &'static str,
        /// Type name this process uses.
        type_name: &'static str,
        /// Size of that type, bytes.
        size: usize,
        /// Alignment of that type, bytes.
        align: usize,
        /// The existing service's payload (type name, size, alignment), or `unknown`.
        existing: String,
    },
    /// The service exists with QoS settings weaker than (or different from) the ones defined here.
    #[error(
        "service `{service}` ({type_name}) exists with a QoS incompatible with softarm's \
         ({reason}): existing {existing}, required {required:?}; it was created by a process \
         of another build or a client with other settings"
    )]
    IncompatibleQos {
        /// Service name.
        service: &'static str,
        /// Payload type name.
        type_name: &'static str,
        /// Which setting disagrees.
        reason: &'static str,
        /// The existing service's settings, or `unknown`.
        existing: String,
        /// The settings softarm requires.
        required: Box<Qos>,
    },
    /// Any other failure of opening or creating a publish-subscribe service.
    #[error("cannot open or create service `{service}` ({type_name}): {source}")]
    PublishSubscribe {
        /// Service name.
        service: &'static str,
        /// Payload type name.
        type_name: &'static str,
        /// What iceoryx2 reported.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The event companion could not be opened or created.
    #[error("cannot open or create the event service `{service}`: {source}")]
    Event {
        /// Service name.
        service: &'static str,
        /// What iceoryx2 reported.
        source: EventOpenOrCreateError,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create a {port} on `{service}`: {source}")]
    Port {
        /// Service name.
        service: &'static str,
        /// Kind of port.
        port: &'static str,
        /// What iceoryx2 reported.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Sending, notifying, receiving or waiting failed.
    #[error("{operation} on `{service}` failed: {source}")]
    Transfer {
        /// Service name.
        service: &'static str,
        /// What was done: `send`, `notify`, `receive`, `wait`.
        operation: &'static str,
        /// What iceoryx2 reported.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A leftover file of a run could not be listed or removed.
    #[error("cleanup of prefix `{prefix}`: cannot remove or list {}: {source}", path.display())]
    Cleanup {
        /// The run's prefix.
        prefix: String,
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, BusError>;

/// Quality of service of a publish-subscribe service and of its event companion.
///
/// When a service is opened, iceoryx2 treats these as minimums; softarm opens every service
/// with the one QoS of its [`ServiceSpec`], so all processes agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a publisher keeps for subscribers that connect later.
    pub history_size: usize,
    /// Samples a subscriber's buffer holds; sized so that its slowest reader loses nothing.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber can hold borrowed at once.
    pub subscriber_max_borrowed_samples: usize,
    /// When a subscriber's buffer is full, the oldest sample is replaced by the newest.
    pub enable_safe_overflow: bool,
    /// Publishers at once: 2, so that a restarted process reconnects while the old one is being
    /// cleaned up.
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Nodes (processes) that may open the service at once.
    pub max_nodes: usize,
    /// Notifiers of the event companion (as many as publishers).
    pub max_notifiers: usize,
    /// Listeners of the event companion (as many as subscribers).
    pub max_listeners: usize,
    /// Nodes that may open the event companion at once.
    pub event_max_nodes: usize,
}

impl Qos {
    /// The QoS of a stream published at up to 1 kHz: a 1024-sample buffer holds one second, so
    /// a recorder that stalls for less than that loses nothing. No history: a restarted
    /// consumer must not act on old samples.
    pub const STREAM_1KHZ: Qos = Qos {
        history_size: 0,
        subscriber_max_buffer_size: 1024,
        subscriber_max_borrowed_samples: 2,
        enable_safe_overflow: true,
        max_publishers: 2,
        max_subscribers: 8,
        max_nodes: 20,
        max_notifiers: 2,
        max_listeners: 8,
        event_max_nodes: 20,
    };

    /// This QoS with another history size.
    pub const fn with_history(self, history_size: usize) -> Qos {
        Qos {
            history_size,
            ..self
        }
    }

    /// This QoS with another subscriber buffer size.
    pub const fn with_buffer(self, subscriber_max_buffer_size: usize) -> Qos {
        Qos {
            subscriber_max_buffer_size,
            ..self
        }
    }
}

mod sealed {
    /// Only `services.rs` defines services.
    pub trait Sealed {}
}

/// A softarm service: its name, payload and QoS, fixed at compile time.
///
/// Sealed: the impls in this module are the complete list, so no process can open a service
/// with another payload or QoS. Code outside this module cannot add one:
///
/// ```compile_fail
/// use softarm::{msg::MarkerSample, services::{Qos, ServiceSpec}};
/// struct MyMarker;
/// impl ServiceSpec for MyMarker {
///     const NAME: &'static str = "softarm/marker";
///     const TYPE_NAME: &'static str = "MarkerSample";
///     const QOS: Qos = Qos::STREAM_1KHZ; // buffer 1024 instead of 256
///     type Payload = MarkerSample;
/// }
/// ```
pub trait ServiceSpec: sealed::Sealed + 'static {
    /// Service name, e.g. `softarm/marker`; the event companion has the same name.
    const NAME: &'static str;
    /// The `#[type_name("...")]` of the payload: the name clients in other languages must use.
    const TYPE_NAME: &'static str;
    /// The service's QoS.
    const QOS: Qos;
    /// The payload type.
    type Payload: Debug + Copy + ZeroCopySend + Stamped + 'static;
    /// On the critical path (camera -> estimator -> smc -> pressure-io): the service's events
    /// use the run's [`Events`] mechanism; otherwise they are always sockets ([`Ipc`]).
    const CRITICAL_PATH: bool = false;
}

macro_rules! service {
    ($(#[$doc:meta])* $svc:ident, $name:expr, $payload:ty, $type_name:literal, $qos:expr
     $(, critical_path = $critical:literal)?) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub struct $svc;
        impl sealed::Sealed for $svc {}
        impl ServiceSpec for $svc {
            const NAME: &'static str = $name;
            const TYPE_NAME: &'static str = $type_name;
            const QOS: Qos = $qos;
            type Payload = $payload;
            $(const CRITICAL_PATH: bool = $critical;)?
        }
    };
}

service!(
    /// `softarm/marker`: camera -> estimator, one [`MarkerSample`] per frame (120 Hz nominal);
    /// 256 samples (2 s at 120 Hz, 0.25 s at 1 kHz).
    MarkerService,
    service_names::MARKER,
    MarkerSample,
    "MarkerSample",
    Qos::STREAM_1KHZ.with_buffer(256),
    critical_path = true
);
service!(
    /// `softarm/state`: estimator -> smc, [`StateEstimate`] at up to 1 kHz.
    StateService,
    service_names::STATE,
    StateEstimate,
    "StateEstimate",
    Qos::STREAM_1KHZ,
    critical_path = true
);
service!(
    /// `softarm/setpoint`: feedforward -> smc, [`Setpoint`]s at 1 kHz published ahead of their
    /// time. History 512: a restarted smc receives the setpoints already prepared for it. The
    /// feedforward must lead by fewer than 1024 samples, or overflow drops the nearest ones.
    SetpointService,
    service_names::SETPOINT,
    Setpoint,
    "Setpoint",
    Qos::STREAM_1KHZ.with_history(512)
);
service!(
    /// `softarm/command`: smc -> pressure-io, one [`PressureCommand`] per control tick (1 kHz).
    CommandService,
    service_names::COMMAND,
    PressureCommand,
    "PressureCommand",
    Qos::STREAM_1KHZ,
    critical_path = true
);
service!(
    /// `softarm/applied`: pressure-io -> rig-sim and recorder, one [`AppliedPressure`] per
    /// tick (1 kHz).
    AppliedService,
    service_names::APPLIED,
    AppliedPressure,
    "AppliedPressure",
    Qos::STREAM_1KHZ
);
service!(
    /// `softarm/rig`: rig-sim -> camera-sim and recorder, [`RigState`] at up to 1 kHz; in
    /// lockstep it is the clock. History 1: a late camera-sim starts from the current truth.
    RigService,
    service_names::RIG,
    RigState,
    "RigState",
    Qos::STREAM_1KHZ.with_history(1)
);
service!(
    /// `softarm/latency`: pressure-io -> monitors, a [`LatencySummary`] about once a second.
    /// History 1: a monitor shows the last summary at once.
    LatencyService,
    service_names::LATENCY,
    LatencySummary,
    "LatencySummary",
    Qos::STREAM_1KHZ.with_buffer(64).with_history(1)
);

service!(
    /// `softarm/heartbeat`: launcher -> pressure-io, a [`LauncherHeartbeat`] every 10 ms of a
    /// real-time run. Buffer 16, no history: pressure-io reads the newest one every few ms,
    /// and a restarted pressure-io must not take an old beat for a live launcher.
    HeartbeatService,
    service_names::HEARTBEAT,
    LauncherHeartbeat,
    "LauncherHeartbeat",
    Qos::STREAM_1KHZ.with_buffer(16)
);

service!(
    /// `softarm/goal`: clients -> feedforward, [`Goal`]s of an external run (a few a second at
    /// most). Up to 8 clients publish at once; buffer 64, no history: a goal is acted on only
    /// by the feedforward that is running when it is sent.
    GoalService,
    service_names::GOAL,
    Goal,
    "Goal",
    Qos {
        max_publishers: 8,
        max_notifiers: 8,
        ..Qos::STREAM_1KHZ.with_buffer(64)
    }
);
service!(
    /// `softarm/goal-status`: feedforward -> clients, one [`GoalStatus`] per goal received.
    /// Buffer 64; history 16: a client that subscribes just after sending still reads its reply.
    GoalStatusService,
    service_names::GOAL_STATUS,
    GoalStatus,
    "GoalStatus",
    Qos::STREAM_1KHZ.with_buffer(64).with_history(16)
);

/// The facts of one service, as a value (for documentation, tests and tools).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name.
    pub name: &'static str,
    /// Payload type name on the wire.
    pub type_name: &'static str,
    /// Payload size, bytes.
    pub size: usize,
    /// Payload alignment, bytes.
    pub align: usize,
    /// The QoS.
    pub qos: Qos,
    /// The events follow the run's [`Events`] (else they are sockets).
    pub critical_path: bool,
}

impl ServiceInfo {
    /// The facts of the service `S`.
    pub const fn of<S: ServiceSpec>() -> ServiceInfo {
        ServiceInfo {
            name: S::NAME,
            type_name: S::TYPE_NAME,
            size: size_of::<S::Payload>(),
            align: align_of::<S::Payload>(),
            qos: S::QOS,
            critical_path: S::CRITICAL_PATH,
        }
    }
}

/// Every softarm service.
pub const SERVICES: [ServiceInfo; 10] = [
    ServiceInfo::of::<MarkerService>(),
    ServiceInfo::of::<StateService>(),
    ServiceInfo::of::<SetpointService>(),
    ServiceInfo::of::<CommandService>(),
    ServiceInfo::of::<AppliedService>(),
    ServiceInfo::of::<RigService>(),
    ServiceInfo::of::<LatencyService>(),
    ServiceInfo::of::<HeartbeatService>(),
    ServiceInfo::of::<GoalService>(),
    ServiceInfo::of::<GoalStatusService>(),
];

/// The iceoryx2 configuration of one run: above all its file prefix, which isolates the run's
/// services from every other run on the machine.
#[derive(Debug, Clone)]
pub struct RunConfig {
    iceoryx: Config,
    prefix: String,
    events: Events,
}

impl RunConfig {
    /// A configuration with the prefix `prefix` (ASCII letters, digits, `_`, `-`; 1 to 64 bytes)
    /// and iceoryx2's defaults otherwise.
    pub fn with_prefix(prefix: &str) -> Result<Self> {
        let invalid = |reason| BusError::InvalidPrefix {
            prefix: prefix.to_string(),
            reason,
        };
        if prefix.is_empty() || prefix.len() > 64 {
            return Err(invalid("length must be 1 to 64 bytes"));
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(invalid(
                "contains a character other than a-z, A-Z, 0-9, `_`, `-`",
            ));
        }
        let name = FileName::new(prefix.as_bytes())
            .map_err(|_| invalid("iceoryx2 refuses it as a file name"))?;
        let mut iceoryx = Config::default();
        iceoryx.global.prefix = name;
        Ok(Self {
            iceoryx,
            prefix: prefix.to_string(),
            events: Events::default(),
        })
    }

    /// A prefix no other run uses: `tag` (letters and digits, at most 8 kept), the process id,
    /// a per-process counter and the wall-clock time, e.g. `rt_3f2a_0_k9x2ab_`.
    pub fn unique(tag: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let mut tag: String = tag
            .chars()
            .filter(char::is_ascii_alphanumeric)
            .take(8)
            .collect::<String>()
            .to_ascii_lowercase();
        if tag.is_empty() {
            tag.push_str("sa");
        }
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let micros = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros());
        // Six base-36 digits of the microsecond clock: wraps every 2.2e9 us (36 min).
        let time = base36((micros % 36u128.pow(6)) as u64);
        let prefix = format!("{tag}_{:x}_{n:x}_{time}_", std::process::id());
        match Self::with_prefix(&prefix) {
            Ok(cfg) => cfg,
            // Built from [a-z0-9_] only and at most 8 + 1 + 8 + 1 + 8 + 1 + 6 + 1 bytes.
            Err(e) => unreachable!("generated prefix is invalid: {e}"),
        }
    }

    /// The prefix named by the environment variable [`PREFIX_ENV`], or [`DEFAULT_PREFIX`].
    pub fn from_env() -> Result<Self> {
        match std::env::var(PREFIX_ENV) {
            Ok(p) => Self::with_prefix(&p),
            Err(_) => Self::with_prefix(DEFAULT_PREFIX),
        }
    }

    /// The run's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// This configuration with the critical path's events on `events` (default
    /// [`Events::Semaphore`]).
    pub fn with_events(mut self, events: Events) -> Self {
        self.events = events;
        self
    }

    /// How the critical path's events are delivered in this run.
    pub fn events(&self) -> Events {
        self.events
    }

    /// The iceoryx2 configuration (`global.prefix` is the run's prefix).
    pub fn iceoryx(&self) -> &Config {
        &self.iceoryx
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8_lossy(&out).into_owned()
}

/// One process's connection to the run: an iceoryx2 node with the run's prefix, and the only
/// way softarm code opens ports.
#[derive(Debug)]
pub struct Bus<T: IoxService = Ipc> {
    node: Node<T>,
    /// The node of the [`Sem`] flavour for the critical path's events of a run on
    /// [`Events::Semaphore`] (a node has one flavour), created with the first such port.
    sem: OnceCell<Node<Sem>>,
    /// The node's name as given.
    name: String,
    prefix: String,
    /// For the cleanup of dead nodes when this one is dropped.
    run: RunConfig,
}

impl<T: IoxService> Drop for Bus<T> {
    fn drop(&mut self) {
        // What iceoryx2 does when a node goes (`cleanup_dead_nodes_on_destruction`), with each
        // dead node's flavour.
        remove_dead_nodes(&self.run);
    }
}

/// A publisher with its notifier: [`Sender::send`] publishes and wakes the listeners.
#[derive(Debug)]
pub struct Sender<S: ServiceSpec, T: IoxService = Ipc> {
    publisher: PublisherOf<S, T>,
    notifier: EventNotifier<T>,
}

/// A subscriber with a loss counter over the sequence numbers it receives, without a listener:
/// for a reader that polls on its own timer (the recorder), so that publishers do not wake it
/// at every sample.
#[derive(Debug)]
pub struct Subscription<S: ServiceSpec, T: IoxService = Ipc> {
    subscriber: SubscriberOf<S, T>,
    // A `Cell`, so that samples can be taken through `&self` while a listener is borrowed by
    // a WaitSet attachment.
    loss: Cell<LossCounter>,
}

/// A subscriber with its listener and a loss counter over the sequence numbers it receives.
#[derive(Debug)]
pub struct Receiver<S: ServiceSpec, T: IoxService = Ipc> {
    subscription: Subscription<S, T>,
    listener: EventListener<T>,
}

/// A notifier of the bus's own flavour `T`, or of [`Sem`] (a critical-path service of a run on
/// [`Events::Semaphore`]).
#[derive(Debug)]
pub enum EventNotifier<T: IoxService> {
    /// The bus's own flavour.
    Own(Notifier<T>),
    /// Semaphore events (boxed: a semaphore port is large).
    Sem(Box<Notifier<Sem>>),
}

/// A listener of the bus's own flavour `T`, or of [`Sem`] (see [`EventNotifier`]).
#[derive(Debug)]
pub enum EventListener<T: IoxService> {
    /// The bus's own flavour.
    Own(Listener<T>),
    /// Semaphore events (boxed: a semaphore port is large).
    Sem(Box<Listener<Sem>>),
}

impl<T: IoxService> EventNotifier<T> {
    /// Wakes the listeners with the default event id.
    pub fn notify(
        &self,
    ) -> std::result::Result<usize, iceoryx2::port::notifier::NotifierNotifyError> {
        match self {
            Self::Own(n) => n.notify(),
            Self::Sem(n) => n.notify(),
        }
    }

    /// Wakes the listeners with the event id `id`.
    pub fn notify_with_custom_event_id(
        &self,
        id: EventId,
    ) -> std::result::Result<usize, iceoryx2::port::notifier::NotifierNotifyError> {
        match self {
            Self::Own(n) => n.notify_with_custom_event_id(id),
            Self::Sem(n) => n.notify_with_custom_event_id(id),
        }
    }
}

impl<T: IoxService> EventListener<T> {
    fn try_wait(
        &self,
        mut f: impl FnMut(EventId),
    ) -> std::result::Result<u64, iceoryx2::port::listener::ListenerWaitError> {
        match self {
            Self::Own(l) => l.try_wait(|a| f(a.id)),
            Self::Sem(l) => l.try_wait(|a| f(a.id)),
        }
    }

    fn timed_wait(
        &self,
        mut f: impl FnMut(EventId),
        timeout: Duration,
    ) -> std::result::Result<u64, iceoryx2::port::listener::ListenerWaitError> {
        match self {
            Self::Own(l) => l.timed_wait(|a| f(a.id), timeout),
            Self::Sem(l) => l.timed_wait(|a| f(a.id), timeout),
        }
    }

    fn blocking_wait(
        &self,
        mut f: impl FnMut(EventId),
    ) -> std::result::Result<u64, iceoryx2::port::listener::ListenerWaitError> {
        match self {
            Self::Own(l) => l.blocking_wait(|a| f(a.id)),
            Self::Sem(l) => l.blocking_wait(|a| f(a.id)),
        }
    }
}

impl Bus {
    /// Creates the node `node_name` (e.g. `estimator`) in the run `cfg`, with the default
    /// flavour [`Ipc`].
    pub fn new(node_name: &str, cfg: &RunConfig) -> Result<Self> {
        Self::create(node_name, cfg)
    }
}

impl<T: IoxService> Bus<T> {
    /// Creates the node `node_name` in the run `cfg`, of the flavour `T` ([`Ipc`] or
    /// [`Sem`]). Creating a node also removes the resources of the run's dead nodes
    /// (iceoryx2's default), with `T`'s event mechanism.
    ///
    /// A node of the [`Sem`] flavour is named `node_name` + [`SEM_NODE_SUFFIX`], so that the
    /// cleanup of a dead node can use its flavour ([`remove_dead_nodes`]).
    pub fn create(node_name: &str, cfg: &RunConfig) -> Result<Self> {
        let full_name = if is_sem::<T>() {
            format!("{node_name}{SEM_NODE_SUFFIX}")
        } else {
            node_name.to_string()
        };
        let name = NodeName::new(&full_name).map_err(|_| BusError::InvalidNodeName {
            name: full_name.clone(),
        })?;
        // iceoryx2's own cleanup of dead nodes (at a node's creation and destruction) uses the
        // flavour of the node doing it: a socket node leaves a dead semaphore listener's
        // `.event_mgmt` behind, and the other way round. Ours picks each dead node's flavour.
        remove_dead_nodes(cfg);
        let mut config = cfg.iceoryx().clone();
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<T>()
            .map_err(|source| BusError::Node {
                name: node_name.to_string(),
                prefix: cfg.prefix().to_string(),
                source,
            })?;
        // iceoryx2 creates its global management segment world-writable: restrict it.
        restrict_to_owner(cfg.prefix());
        Ok(Self {
            node,
            sem: OnceCell::new(),
            name: node_name.to_string(),
            prefix: cfg.prefix().to_string(),
            run: cfg.clone(),
        })
    }

    /// How the events of `S` go in this bus's run: the run's [`Events`] for a service on the
    /// critical path, sockets otherwise; a bus of the [`Sem`] flavour uses semaphores for all.
    pub fn events_of<S: ServiceSpec>(&self) -> Events {
        if is_sem::<T>() || (S::CRITICAL_PATH && self.run.events() == Events::Semaphore) {
            Events::Semaphore
        } else {
            Events::Socket
        }
    }

    /// Whether the ports of `S`'s event companion come from the [`Sem`] companion node.
    fn on_sem_companion<S: ServiceSpec>(&self) -> bool {
        !is_sem::<T>() && self.events_of::<S>() == Events::Semaphore
    }

    /// The [`Sem`] node beside this one (`name` + [`SEM_NODE_SUFFIX`]), created at first use.
    fn sem_node(&self) -> Result<&Node<Sem>> {
        if let Some(n) = self.sem.get() {
            return Ok(n);
        }
        let full_name = format!("{}{SEM_NODE_SUFFIX}", self.name);
        let name = NodeName::new(&full_name).map_err(|_| BusError::InvalidNodeName {
            name: full_name.clone(),
        })?;
        let mut config = self.run.iceoryx().clone();
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<Sem>()
            .map_err(|source| BusError::Node {
                name: full_name,
                prefix: self.prefix.clone(),
                source,
            })?;
        Ok(self.sem.get_or_init(|| node))
    }

    /// Opens (or creates) the event companion of `S` and a notifier on it, with the events of
    /// [`Self::events_of`].
    pub fn open_event_notifier<S: ServiceSpec>(&self) -> Result<EventNotifier<T>> {
        if self.on_sem_companion::<S>() {
            let n = open_event_on::<S, Sem>(self.sem_node()?)?
                .notifier_builder()
                .create()
                .map_err(|e| port_error::<S>("notifier", e))?;
            Ok(EventNotifier::Sem(Box::new(n)))
        } else {
            Ok(EventNotifier::Own(self.open_notifier::<S>()?))
        }
    }

    /// Opens (or creates) the event companion of `S` and a listener on it, with the events of
    /// [`Self::events_of`].
    pub fn open_event_listener<S: ServiceSpec>(&self) -> Result<EventListener<T>> {
        if self.on_sem_companion::<S>() {
            let l = open_event_on::<S, Sem>(self.sem_node()?)?
                .listener_builder()
                .create()
                .map_err(|e| port_error::<S>("listener", e))?;
            Ok(EventListener::Sem(Box::new(l)))
        } else {
            Ok(EventListener::Own(self.open_listener::<S>()?))
        }
    }

    /// The iceoryx2 node (for `node.wait(period)` and WaitSets).
    pub fn node(&self) -> &Node<T> {
        &self.node
    }

    /// The run's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The run's configuration (its prefix and its [`Events`]).
    pub fn run(&self) -> &RunConfig {
        &self.run
    }

    fn service_name<S: ServiceSpec>() -> Result<ServiceName> {
        ServiceName::new(S::NAME).map_err(|_| BusError::InvalidServiceName { service: S::NAME })
    }

    fn open_pubsub<S: ServiceSpec>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<T, S::Payload, ()>>
    {
        let q = S::QOS;
        self.node
            .service_builder(&Self::service_name::<S>()?)
            .publish_subscribe::<S::Payload>()
            .history_size(q.history_size)
            .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
            .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
            .enable_safe_overflow(q.enable_safe_overflow)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
            .open_or_create()
            .map_err(|e| self.pubsub_error::<S>(e))
    }

    fn open_event<S: ServiceSpec>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<T>> {
        open_event_on::<S, T>(&self.node)
    }

    /// Turns iceoryx2's terse error into one that names the service, both types or the
    /// disagreeing setting (iceoryx2 logs the reason only at debug level).
    fn pubsub_error<S: ServiceSpec>(&self, e: PublishSubscribeOpenOrCreateError) -> BusError {
        use PublishSubscribeOpenError as O;
        let existing = self.existing_pubsub(S::NAME);
        let reason = match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => match o {
                O::IncompatibleTypes => {
                    return BusError::IncompatibleTypes {
                        service: S::NAME,
                        type_name: S::TYPE_NAME,
                        size: size_of::<S::Payload>(),
                        align: align_of::<S::Payload>(),
                        existing: existing.map_or_else(|| "unknown".into(), |x| x.0),
                    };
                }
                O::DoesNotSupportRequestedMinBufferSize => "subscriber buffer too small",
                O::DoesNotSupportRequestedMinHistorySize => "history too small",
                O::DoesNotSupportRequestedMinSubscriberBorrowedSamples => {
                    "too few borrowed samples"
                }
                O::DoesNotSupportRequestedAmountOfPublishers => "too few publishers",
                O::DoesNotSupportRequestedAmountOfSubscribers => "too few subscribers",
                O::DoesNotSupportRequestedAmountOfNodes => "too few nodes",
                O::IncompatibleOverflowBehavior => "other overflow behaviour",
                _ => "",
            },
            _ => "",
        };
        if reason.is_empty() {
            BusError::PublishSubscribe {
                service: S::NAME,
                type_name: S::TYPE_NAME,
                source: e,
            }
        } else {
            BusError::IncompatibleQos {
                service: S::NAME,
                type_name: S::TYPE_NAME,
                reason,
                existing: existing.map_or_else(|| "unknown".into(), |x| x.1),
                required: Box::new(S::QOS),
            }
        }
    }

    /// The payload and the QoS of an existing publish-subscribe service, described in words.
    fn existing_pubsub(&self, name: &str) -> Option<(String, String)> {
        let name = ServiceName::new(name).ok()?;
        let details = T::details(
            &name,
            self.node.config(),
            MessagingPattern::PublishSubscribe,
        )
        .ok()??;
        match details.static_details.messaging_pattern() {
            StaticPattern::PublishSubscribe(c) => {
                let p = &c.message_type_details().payload;
                let payload = format!(
                    "`{}` (size {}, alignment {})",
                    p.type_name(),
                    p.size(),
                    p.alignment()
                );
                let qos = format!(
                    "{{ history_size: {}, subscriber_max_buffer_size: {}, \
                     subscriber_max_borrowed_samples: {}, enable_safe_overflow: {}, \
                     max_publishers: {}, max_subscribers: {}, max_nodes: {} }}",
                    c.history_size(),
                    c.subscriber_max_buffer_size(),
                    c.subscriber_max_borrowed_samples(),
                    c.has_safe_overflow(),
                    c.max_publishers(),
                    c.max_subscribers(),
                    c.max_nodes()
                );
                Some((payload, qos))
            }
            _ => None,
        }
    }

    /// Opens (or creates) the service `S` and a publisher on it.
    pub fn open_publisher<S: ServiceSpec>(&self) -> Result<PublisherOf<S, T>> {
        self.open_pubsub::<S>()?
            .publisher_builder()
            .create()
            .map_err(|e| port_error::<S>("publisher", e))
    }

    /// Opens (or creates) the service `S` and a subscriber on it, with the service's full
    /// buffer.
    pub fn open_subscriber<S: ServiceSpec>(&self) -> Result<SubscriberOf<S, T>> {
        self.open_pubsub::<S>()?
            .subscriber_builder()
            .create()
            .map_err(|e| port_error::<S>("subscriber", e))
    }

    /// Opens (or creates) the event companion of `S` and a notifier on it, of this bus's own
    /// flavour `T` (whatever the run's [`Events`]; see [`Self::open_event_notifier`]).
    pub fn open_notifier<S: ServiceSpec>(&self) -> Result<Notifier<T>> {
        self.open_event::<S>()?
            .notifier_builder()
            .create()
            .map_err(|e| port_error::<S>("notifier", e))
    }

    /// Opens (or creates) the event companion of `S` and a listener on it, of this bus's own
    /// flavour `T` (whatever the run's [`Events`]; see [`Self::open_event_listener`]).
    pub fn open_listener<S: ServiceSpec>(&self) -> Result<Listener<T>> {
        self.open_event::<S>()?
            .listener_builder()
            .create()
            .map_err(|e| port_error::<S>("listener", e))
    }

    /// A publisher and a notifier of `S` (the notifier with the events of
    /// [`Self::events_of`]).
    pub fn open_sender<S: ServiceSpec>(&self) -> Result<Sender<S, T>> {
        Ok(Sender {
            publisher: self.open_publisher::<S>()?,
            notifier: self.open_event_notifier::<S>()?,
        })
    }

    /// A subscriber and a listener of `S` (the listener with the events of
    /// [`Self::events_of`]).
    pub fn open_receiver<S: ServiceSpec>(&self) -> Result<Receiver<S, T>> {
        Ok(Receiver {
            subscription: self.open_subscription::<S>()?,
            listener: self.open_event_listener::<S>()?,
        })
    }

    /// A subscriber of `S` without a listener (nobody notifies it: poll it).
    pub fn open_subscription<S: ServiceSpec>(&self) -> Result<Subscription<S, T>> {
        Ok(Subscription {
            subscriber: self.open_subscriber::<S>()?,
            loss: Cell::new(LossCounter::default()),
        })
    }

    /// The number of publishers and subscribers connected to the service `S` now (opening or
    /// creating it if needed). A process opens its subscribers before its publishers, so a
    /// publisher on a service means its process has its inputs connected: the lockstep start
    /// barrier uses this.
    pub fn port_counts<S: ServiceSpec>(&self) -> Result<(usize, usize)> {
        use iceoryx2::prelude::PortFactory as _;
        let factory = self.open_pubsub::<S>()?;
        let dynamic = factory.dynamic_config();
        Ok((
            dynamic.number_of_publishers(),
            dynamic.number_of_subscribers(),
        ))
    }
}

/// Opens (or creates) the event companion of `S` on `node`, with `S`'s QoS.
fn open_event_on<S: ServiceSpec, U: IoxService>(
    node: &Node<U>,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<U>> {
    let q = S::QOS;
    let name =
        ServiceName::new(S::NAME).map_err(|_| BusError::InvalidServiceName { service: S::NAME })?;
    node.service_builder(&name)
        .event()
        .max_notifiers(q.max_notifiers)
        .max_listeners(q.max_listeners)
        .max_nodes(q.event_max_nodes)
        .open_or_create()
        .map_err(|source| BusError::Event {
            service: S::NAME,
            source,
        })
}

fn port_error<S: ServiceSpec>(
    port: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> BusError {
    BusError::Port {
        service: S::NAME,
        port,
        source: Box::new(e),
    }
}

fn transfer_error<S: ServiceSpec>(
    operation: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> BusError {
    BusError::Transfer {
        service: S::NAME,
        operation,
        source: Box::new(e),
    }
}

impl<S: ServiceSpec, T: IoxService> Sender<S, T> {
    /// Publishes a copy of `payload` and notifies the listeners; returns how many subscribers
    /// received it.
    pub fn send(&self, payload: S::Payload) -> Result<usize> {
        let n = self
            .publisher
            .send_copy(payload)
            .map_err(|e| transfer_error::<S>("send", e))?;
        self.notifier
            .notify()
            .map_err(|e| transfer_error::<S>("notify", e))?;
        Ok(n)
    }

    /// The publisher.
    pub fn publisher(&self) -> &PublisherOf<S, T> {
        &self.publisher
    }

    /// The notifier.
    pub fn notifier(&self) -> &EventNotifier<T> {
        &self.notifier
    }
}

impl<S: ServiceSpec, T: IoxService> Subscription<S, T> {
    /// Takes the oldest buffered sample, if any, and counts sequence gaps before it.
    pub fn try_receive(&self) -> Result<Option<S::Payload>> {
        match self
            .subscriber
            .receive()
            .map_err(|e| transfer_error::<S>("receive", e))?
        {
            Some(sample) => {
                let payload = *sample.payload();
                let mut loss = self.loss.get();
                loss.observe(payload.seq());
                self.loss.set(loss);
                Ok(Some(payload))
            }
            None => Ok(None),
        }
    }

    /// Takes every buffered sample and returns the newest (the others are counted, not lost).
    pub fn latest(&self) -> Result<Option<S::Payload>> {
        let mut last = None;
        while let Some(p) = self.try_receive()? {
            last = Some(p);
        }
        Ok(last)
    }

    /// The subscriber.
    pub fn subscriber(&self) -> &SubscriberOf<S, T> {
        &self.subscriber
    }

    /// Samples lost, received and publisher restarts seen so far.
    pub fn loss(&self) -> LossCounter {
        self.loss.get()
    }
}

impl<S: ServiceSpec> Receiver<S> {
    /// Waits up to `timeout` for a notification and consumes all pending ones; returns whether
    /// there was one. Samples are then taken with [`Self::try_receive`]. For tools and tests:
    /// on semaphore events this wait polls (see [`Sem`]); a stage uses
    /// [`Self::wait_blocking`] with an alarm.
    pub fn wait(&self, timeout: Duration) -> Result<bool> {
        let n = self
            .listener
            .timed_wait(|_| {}, timeout)
            .map_err(|e| transfer_error::<S>("wait", e))?;
        Ok(n > 0)
    }
}

impl<S: ServiceSpec, T: IoxService> Receiver<S, T> {
    /// Takes the oldest buffered sample, if any, and counts sequence gaps before it.
    pub fn try_receive(&self) -> Result<Option<S::Payload>> {
        self.subscription.try_receive()
    }

    /// Takes every buffered sample and returns the newest (the others are counted, not lost).
    pub fn latest(&self) -> Result<Option<S::Payload>> {
        self.subscription.latest()
    }

    /// Sleeps until a notification comes, then consumes all pending ones and passes their
    /// event ids to `on_event` (an [`crate::pipeline::alarm::Alarm`]'s id among them). No
    /// timeout: with [`Sem`] this is the one wait that blocks in the kernel (see [`Sem`]).
    /// Err on a signal (SIGINT/SIGTERM).
    pub fn wait_blocking(&self, mut on_event: impl FnMut(EventId)) -> Result<u64> {
        self.listener
            .blocking_wait(&mut on_event)
            .map_err(|e| transfer_error::<S>("wait", e))
    }

    /// Consumes pending notifications without blocking (call it in a WaitSet callback, or the
    /// WaitSet spins).
    pub fn drain_notifications(&self) -> Result<u64> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| transfer_error::<S>("wait", e))
    }

    /// The subscriber.
    pub fn subscriber(&self) -> &SubscriberOf<S, T> {
        self.subscription.subscriber()
    }

    /// The subscription (subscriber and loss counter) alone.
    pub fn subscription(&self) -> &Subscription<S, T> {
        &self.subscription
    }

    /// The listener, to attach to a WaitSet: `None` when it is on semaphore events (a
    /// critical-path service of a run on [`Events::Semaphore`]), which a WaitSet cannot wait
    /// on.
    pub fn listener(&self) -> Option<&Listener<T>> {
        match &self.listener {
            EventListener::Own(l) => Some(l),
            EventListener::Sem(_) => None,
        }
    }

    /// Samples lost, received and publisher restarts seen so far.
    pub fn loss(&self) -> LossCounter {
        self.subscription.loss()
    }
}

/// The end of the name of every node of the [`Sem`] flavour (added by [`Bus::create`]): it tells
/// [`remove_dead_nodes`] which event mechanism a dead node's listeners used.
pub const SEM_NODE_SUFFIX: &str = "+sem";

fn is_sem<T>() -> bool {
    std::any::type_name::<T>() == std::any::type_name::<Sem>()
}

/// Removes the resources of the dead nodes of the run `cfg` (processes killed without their
/// cleanup), each node with its own flavour: [`Sem`] for a node named `...`
/// [`SEM_NODE_SUFFIX`], [`Ipc`] otherwise. Best effort (a node that cannot be cleaned up now is
/// left for the next try, or for [`cleanup_prefix`] at the end of the run). Every
/// [`Bus::create`] calls it first, and every [`Bus`] when it is dropped.
pub fn remove_dead_nodes(cfg: &RunConfig) {
    sweep_dead::<Sem>(cfg, true);
    sweep_dead::<Ipc>(cfg, false);
}

fn sweep_dead<T: IoxService>(cfg: &RunConfig, sem: bool) {
    use iceoryx2::node::{NodeState, NodeView as _};
    let listed = Node::<T>::list(cfg.iceoryx(), |state| {
        if let NodeState::Dead(view) = state {
            let tagged = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().ends_with(SEM_NODE_SUFFIX));
            if tagged == sem
                && let Err(e) = view.try_remove_stale_resources()
            {
                tracing::debug!(error = ?e, "cannot remove a dead node's resources yet");
            }
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::debug!(error = ?e, prefix = cfg.prefix(), "cannot list the run's nodes");
    }
}

/// Removes the group and other permission bits of every file of `prefix` in `/dev/shm` that
/// has them. iceoryx2 0.10 creates its shared memory and files with mode 0600 (0400 for
/// static service descriptions) except the per-prefix global management segment
/// `<prefix>iox2_..._node....global_mgmt`, which it creates with global access (0666,
/// `iceoryx2/src/node/global_management_segment.rs`, `.enable_global_access(true)`; no
/// setting of its `Config` changes that). Every process of a run is the same user, so 0600
/// changes nothing for them. Best effort: a file removed meanwhile is skipped.
pub fn restrict_to_owner(prefix: &str) {
    use std::os::unix::fs::PermissionsExt as _;
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return;
    };
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        if let Ok(m) = e.metadata()
            && m.is_file()
            && m.permissions().mode() & 0o077 != 0
        {
            let mode = m.permissions().mode() & 0o700;
            let _ = std::fs::set_permissions(e.path(), std::fs::Permissions::from_mode(mode));
        }
    }
}

/// The files a run with `prefix` left in `/dev/shm` and under iceoryx2's root directory
/// (`/tmp/iceoryx2`): every file whose name starts with the prefix.
pub fn files_of_prefix(prefix: &str) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    if prefix.is_empty() {
        return Ok(found);
    }
    collect(Path::new(SHM_DIR), prefix, false, &mut found)?;
    collect(&iceoryx_root(), prefix, true, &mut found)?;
    found.sort();
    Ok(found)
}

/// Removes every file a run with `prefix` left behind (see [`files_of_prefix`]), and the
/// per-node directories under `/tmp/iceoryx2/nodes` that this leaves empty (they are named by
/// node id, without the prefix); returns how many files were removed. Call it only when no
/// process of the run is alive any more: it also removes the files of live nodes.
pub fn cleanup_prefix(prefix: &str) -> Result<usize> {
    let files = files_of_prefix(prefix)?;
    let root = iceoryx_root();
    let mut parents: Vec<PathBuf> = Vec::new();
    let mut removed = 0;
    for path in files {
        if let Some(parent) = path.parent()
            && parent.starts_with(&root)
            && parent != root
            && !parents.iter().any(|p| p == parent)
        {
            parents.push(parent.to_path_buf());
        }
        let result = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match result {
            Ok(()) => removed += 1,
            // Removed concurrently (e.g. by iceoryx2's own dead-node cleanup): fine.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(BusError::Cleanup {
                    prefix: prefix.to_string(),
                    path,
                    source,
                });
            }
        }
    }
    // A node's directory, emptied: remove it. `remove_dir` refuses a directory that still
    // holds files (of another run), and iceoryx2's own `nodes` and `services` directories stay.
    let keep = [root.join("nodes"), root.join("services")];
    for dir in parents {
        if !keep.contains(&dir) {
            let _ = std::fs::remove_dir(&dir);
        }
    }
    Ok(removed)
}

/// How many nodes of the run `cfg` are alive (processes that hold a node of its prefix; dead
/// nodes, whose process is gone, are not counted).
pub fn live_nodes(cfg: &RunConfig) -> Result<usize> {
    let mut alive = 0;
    Node::<Ipc>::list(cfg.iceoryx(), |state| {
        if matches!(state, iceoryx2::node::NodeState::Alive(_)) {
            alive += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| BusError::Cleanup {
        prefix: cfg.prefix().to_string(),
        path: PathBuf::from(SHM_DIR),
        source: std::io::Error::other(format!("listing the run's nodes: {e:?}")),
    })?;
    Ok(alive)
}

fn iceoryx_root() -> PathBuf {
    let cfg = Config::default();
    PathBuf::from(cfg.global.root_path().to_string())
}

fn collect(dir: &Path, prefix: &str, recurse: bool, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(BusError::Cleanup {
                prefix: prefix.to_string(),
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if matches {
            out.push(path);
        } else if recurse && is_dir {
            collect(&path, prefix, true, out)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::wire_doc;

    const TIMEOUT: Duration = Duration::from_secs(10);

    /// Removes a test run's files when the test ends, failed or not.
    struct PrefixGuard(String);
    impl Drop for PrefixGuard {
        fn drop(&mut self) {
            let _ = cleanup_prefix(&self.0);
        }
    }

    /// Kills and reaps a child process when the test ends, failed or not.
    struct ChildGuard(std::process::Child);
    impl Drop for ChildGuard {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    /// Sends one sample through the raw ports of `S` and one through [`Sender`]/[`Receiver`],
    /// waking the listener each time; then checks that the run leaves no file behind.
    fn round_trip<S: ServiceSpec>(first: S::Payload, second: S::Payload)
    where
        S::Payload: PartialEq,
    {
        let cfg = RunConfig::unique("rt");
        let _guard = PrefixGuard(cfg.prefix().to_string());
        {
            let bus = Bus::new("round-trip", &cfg).expect("node");
            let publisher = bus.open_publisher::<S>().expect("publisher");
            let subscriber = bus.open_subscriber::<S>().expect("subscriber");
            let notifier = bus.open_notifier::<S>().expect("notifier");
            let listener = bus.open_listener::<S>().expect("listener");

            // The service carries the name, type and QoS of its spec.
            let factory = bus.open_pubsub::<S>().expect("service");
            let sc = factory_config(&factory);
            assert_eq!(
                sc.message_type_details().payload.type_name().to_string(),
                S::TYPE_NAME
            );
            assert_eq!(sc.history_size(), S::QOS.history_size);
            assert_eq!(
                sc.subscriber_max_buffer_size(),
                S::QOS.subscriber_max_buffer_size
            );
            assert_eq!(sc.max_publishers(), S::QOS.max_publishers);
            assert_eq!(subscriber.buffer_size(), S::QOS.subscriber_max_buffer_size);

            publisher.send_copy(first).expect("send");
            notifier.notify().expect("notify");
            let mut events = 0;
            listener.timed_wait(|_| events += 1, TIMEOUT).expect("wait");
            assert!(events > 0, "{}: no event within {TIMEOUT:?}", S::NAME);
            let got = subscriber.receive().expect("receive").expect("a sample");
            assert_eq!(*got.payload(), first, "{}", S::NAME);
            drop(got);

            let sender = bus.open_sender::<S>().expect("sender");
            let receiver = bus.open_receiver::<S>().expect("receiver");
            assert!(sender.send(second).expect("send") >= 1);
            assert!(
                receiver.wait(TIMEOUT).expect("wait"),
                "{}: no event",
                S::NAME
            );
            assert_eq!(receiver.try_receive().expect("receive"), Some(second));
            assert_eq!(receiver.try_receive().expect("receive"), None);
            assert_eq!(receiver.loss().received(), 1);
        }
        let left = files_of_prefix(cfg.prefix()).expect("list");
        assert!(
            !left.is_empty(),
            "expected the global_mgmt file to be left behind"
        );
        let removed = cleanup_prefix(cfg.prefix()).expect("cleanup");
        assert_eq!(removed, left.len());
        let after = files_of_prefix(cfg.prefix()).expect("list");
        assert!(after.is_empty(), "left behind: {after:?}");
        let shm_left: Vec<_> = std::fs::read_dir(SHM_DIR)
            .expect("/dev/shm")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(cfg.prefix()))
            .collect();
        assert!(shm_left.is_empty(), "left in /dev/shm: {shm_left:?}");
    }

    fn factory_config(
        f: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<
            Ipc,
            impl Debug + ZeroCopySend,
            (),
        >,
    ) -> iceoryx2::service::static_config::publish_subscribe::StaticConfig {
        use iceoryx2::prelude::PortFactory as _;
        *f.static_config()
    }

    #[test]
    fn marker_round_trip() {
        let mut a = MarkerSample::new(3, 1_000, 3, 900, [0.01, -0.02, 0.55]);
        a.velocity_m_s = [0.1, 0.2, -0.3];
        a.flags |= MarkerSample::FLAG_HAS_VELOCITY;
        let b = MarkerSample::new(4, 2_000, 4, 1_900, [0.0, 0.0, 0.56]);
        round_trip::<MarkerService>(a, b);
    }

    #[test]
    fn state_round_trip() {
        let a = StateEstimate {
            seq: 1,
            t_ns: 10,
            frame_seq: 7,
            t_state_ns: 9,
            q: [0.23, 0.1, -0.1, 0.22, 0.0, 0.3],
            qd: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            innovation_m: 1e-4,
            flags: StateEstimate::FLAG_REJECTED,
            ..StateEstimate::default()
        };
        round_trip::<StateService>(a, StateEstimate { seq: 2, ..a });
    }

    #[test]
    fn setpoint_round_trip() {
        let a = Setpoint {
            seq: 5,
            t_ns: 1,
            t_setpoint_ns: 1_000_000,
            x_d_m: [0.1, 0.0, 0.5],
            p_ff_pa: [1e5, 2e5, 3e5, 4e5, 5e5, 6e5],
            contact: Setpoint::CONTACT,
            contact_segment: 1,
            residual_m: 1e-9,
            ..Setpoint::default()
        };
        round_trip::<SetpointService>(a, Setpoint { seq: 6, ..a });
    }

    #[test]
    fn command_round_trip() {
        let a = PressureCommand {
            seq: 8,
            t_ns: 100,
            frame_seq: 2,
            t_tick_ns: 99,
            t_smc_receive_ns: 98,
            setpoint_seq: 77,
            pressures_pa: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            flags: PressureCommand::FLAG_SATURATED,
            ..PressureCommand::default()
        };
        round_trip::<CommandService>(a, PressureCommand { seq: 9, ..a });
    }

    #[test]
    fn applied_round_trip() {
        let a = AppliedPressure {
            seq: 1,
            command_seq: 8,
            t_written_ns: 123,
            pressures_pa: [6.0, 5.0, 4.0, 3.0, 2.0, 1.0],
            clamp_count: 2,
            flags: AppliedPressure::FLAG_CLAMPED,
            ..AppliedPressure::default()
        };
        round_trip::<AppliedService>(a, AppliedPressure { seq: 2, ..a });
    }

    #[test]
    fn rig_round_trip() {
        let mut q = [0.0; 12];
        for (i, v) in q.iter_mut().enumerate() {
            *v = i as f64 * 0.01;
        }
        let a = RigState {
            seq: 0,
            t_ns: 5_000_000,
            q,
            contact_force_n: [0.0, 1.5, 0.0],
            flags: RigState::FLAG_CONTACT | RigState::FLAG_LOCKSTEP,
            ..RigState::default()
        };
        round_trip::<RigService>(a, RigState { seq: 1, ..a });
    }

    #[test]
    fn latency_round_trip() {
        let mut a = LatencySummary {
            seq: 0,
            t_ns: 1,
            count: 1000,
            missed_deadlines: 1,
            lost_frames: 2,
            ..LatencySummary::default()
        };
        a.stage_ns[5] = [70_000, 180_000, 250_000, 310_000];
        round_trip::<LatencyService>(a, LatencySummary { seq: 1, ..a });
    }

    /// A descriptor with another payload under the marker's name (possible only inside this
    /// module: the trait is sealed).
    struct WrongPayload;
    impl sealed::Sealed for WrongPayload {}
    impl ServiceSpec for WrongPayload {
        const NAME: &'static str = MarkerService::NAME;
        const TYPE_NAME: &'static str = "StateEstimate";
        const QOS: Qos = MarkerService::QOS;
        type Payload = StateEstimate;
    }

    /// A descriptor with the marker's payload but a larger history.
    struct WrongQos;
    impl sealed::Sealed for WrongQos {}
    impl ServiceSpec for WrongQos {
        const NAME: &'static str = MarkerService::NAME;
        const TYPE_NAME: &'static str = MarkerService::TYPE_NAME;
        const QOS: Qos = MarkerService::QOS.with_history(8);
        type Payload = MarkerSample;
    }

    #[test]
    fn wrong_payload_or_qos_is_refused_with_a_readable_error() {
        let cfg = RunConfig::unique("wrong");
        let _guard = PrefixGuard(cfg.prefix().to_string());
        {
            let bus = Bus::new("wrong", &cfg).expect("node");
            let _marker = bus.open_publisher::<MarkerService>().expect("publisher");

            let e = bus
                .open_subscriber::<WrongPayload>()
                .expect_err("must refuse");
            assert!(matches!(e, BusError::IncompatibleTypes { .. }), "{e:?}");
            let msg = e.to_string();
            for part in [
                "softarm/marker",
                "`MarkerSample` (size 88, alignment 8)",
                "StateEstimate",
            ] {
                assert!(msg.contains(part), "`{part}` missing in: {msg}");
            }

            let e = bus.open_subscriber::<WrongQos>().expect_err("must refuse");
            assert!(matches!(e, BusError::IncompatibleQos { .. }), "{e:?}");
            let msg = e.to_string();
            for part in [
                "softarm/marker",
                "history",
                "history_size: 0",
                "history_size: 8",
            ] {
                assert!(msg.contains(part), "`{part}` missing in: {msg}");
            }
        }
        cleanup_prefix(cfg.prefix()).expect("cleanup");
        assert!(files_of_prefix(cfg.prefix()).expect("list").is_empty());
    }

    const CHILD_READY: &str = "SOFTARM-CHILD-READY";

    /// Run as a child process by [`cleanup_removes_what_a_killed_process_left`]: opens ports
    /// in the run named by [`PREFIX_ENV`], reports [`CHILD_READY`] and waits to be killed. Does nothing
    /// without that variable.
    #[test]
    #[ignore = "child process of cleanup_removes_what_a_killed_process_left"]
    fn child_holds_ports_until_killed() {
        if std::env::var(PREFIX_ENV).is_err() {
            return;
        }
        let cfg = RunConfig::from_env().expect("prefix");
        let bus = Bus::new("victim", &cfg).expect("node");
        let _tx = bus.open_sender::<CommandService>().expect("sender");
        let _rx = bus.open_receiver::<CommandService>().expect("receiver");
        println!("{CHILD_READY}");
        use std::io::Write as _;
        std::io::stdout().flush().expect("flush");
        std::thread::sleep(Duration::from_secs(60));
    }

    /// After SIGKILL a process's files stay in /dev/shm and /tmp/iceoryx2; the cleanup of its
    /// prefix removes all of them, its node directory included.
    #[test]
    fn cleanup_removes_what_a_killed_process_left() {
        use std::io::BufRead as _;
        let cfg = RunConfig::unique("kill");
        let exe = std::env::current_exe().expect("test binary");
        // Declared before the child's guard, so dropped after it: cleanup after the kill.
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let child = std::process::Command::new(exe)
            .args([
                "--exact",
                "services::tests::child_holds_ports_until_killed",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(PREFIX_ENV, cfg.prefix())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("spawn child");
        let mut child = ChildGuard(child);
        let stdout = child.0.stdout.take().expect("child stdout");
        let ready = std::io::BufReader::new(stdout)
            .lines()
            .map_while(std::result::Result::ok)
            // libtest prints `test <name> ... ` before the output, on the same line.
            .any(|l| l.contains(CHILD_READY));
        child.0.kill().expect("SIGKILL");
        child.0.wait().expect("reap child");
        assert!(ready, "the child never reported {CHILD_READY}");

        let left = files_of_prefix(cfg.prefix()).expect("list");
        assert!(
            left.iter()
                .any(|p| p.to_string_lossy().contains("node_monitor")),
            "a killed node leaves its files: {left:?}"
        );
        let node_dirs: Vec<PathBuf> = left
            .iter()
            .filter_map(|p| p.parent().map(Path::to_path_buf))
            .filter(|d| d.parent() == Some(&iceoryx_root().join("nodes")))
            .collect();
        assert!(!node_dirs.is_empty(), "no node directory in {left:?}");
        cleanup_prefix(cfg.prefix()).expect("cleanup");
        let after = files_of_prefix(cfg.prefix()).expect("list");
        assert!(after.is_empty(), "left behind: {after:?}");
        for d in node_dirs {
            assert!(!d.exists(), "node directory {} not removed", d.display());
        }
    }

    /// Run as a child process by [`a_killed_semaphore_listener_is_cleaned_up_and_replaced`]:
    /// opens a semaphore-event receiver in the run named by [`PREFIX_ENV`], reports
    /// [`CHILD_READY`] and waits to be killed. Does nothing without that variable.
    #[test]
    #[ignore = "child process of a_killed_semaphore_listener_is_cleaned_up_and_replaced"]
    fn child_holds_a_semaphore_listener_until_killed() {
        if std::env::var(PREFIX_ENV).is_err() {
            return;
        }
        let cfg = RunConfig::from_env().expect("prefix");
        let bus = Bus::<Sem>::create("victim", &cfg).expect("node");
        let _rx = bus.open_receiver::<CommandService>().expect("receiver");
        println!("{CHILD_READY}");
        use std::io::Write as _;
        std::io::stdout().flush().expect("flush");
        std::thread::sleep(Duration::from_secs(60));
    }

    /// A stage on semaphore events killed with SIGKILL: the next node of the run removes every
    /// file the dead one left (its node, its subscriber's connection, its listener's semaphore
    /// state), also when that node is of the other flavour (a recorder or a Python client on
    /// `ipc::Service`), the event service counts no dead listener, and the restarted stage's
    /// listener is woken by the notifier that was there all along.
    #[test]
    fn a_killed_semaphore_listener_is_cleaned_up_and_replaced() {
        killed_semaphore_listener::<Sem>("semkill");
    }

    #[test]
    fn a_killed_semaphore_listener_is_cleaned_up_by_a_socket_node() {
        killed_semaphore_listener::<Ipc>("semkill-ipc");
    }

    fn killed_semaphore_listener<Cleaner: IoxService>(tag: &str) {
        use iceoryx2::prelude::PortFactory as _;
        use std::collections::BTreeSet;
        use std::io::BufRead as _;
        let cfg = RunConfig::unique(tag);
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let upstream = Bus::<Sem>::create("upstream", &cfg).expect("node");
        let tx = upstream.open_sender::<CommandService>().expect("sender");
        let files = || -> BTreeSet<PathBuf> {
            files_of_prefix(cfg.prefix())
                .expect("list")
                .into_iter()
                .collect()
        };
        let before = files();

        let exe = std::env::current_exe().expect("test binary");
        let child = std::process::Command::new(exe)
            .args([
                "--exact",
                "services::tests::child_holds_a_semaphore_listener_until_killed",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(PREFIX_ENV, cfg.prefix())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("spawn child");
        let mut child = ChildGuard(child);
        let stdout = child.0.stdout.take().expect("child stdout");
        let ready = std::io::BufReader::new(stdout)
            .lines()
            .map_while(std::result::Result::ok)
            .any(|l| l.contains(CHILD_READY));
        assert!(ready, "the child never reported {CHILD_READY}");
        let listeners = |bus: &Bus<Sem>| {
            bus.open_event::<CommandService>()
                .expect("event service")
                .dynamic_config()
                .number_of_listeners()
        };
        assert_eq!(listeners(&upstream), 1, "the child's listener");
        let childs: BTreeSet<PathBuf> = files().difference(&before).cloned().collect();
        assert!(
            childs
                .iter()
                .any(|p| p.to_string_lossy().contains("node_monitor")),
            "the child's files: {childs:?}"
        );
        child.0.kill().expect("SIGKILL");
        child.0.wait().expect("reap child");
        assert!(
            childs.iter().all(|p| p.exists()),
            "SIGKILL leaves the files: {childs:?}"
        );

        // The next node of the run cleans up the dead one when it is created.
        let _cleaner = Bus::<Cleaner>::create("cleaner", &cfg).expect("node");
        let left: Vec<&PathBuf> = childs.iter().filter(|p| p.exists()).collect();
        assert!(left.is_empty(), "the dead stage left: {left:?}");
        assert_eq!(listeners(&upstream), 0, "a dead listener is still counted");
        let restarted = Bus::<Sem>::create("victim", &cfg).expect("node");
        let rx = restarted
            .open_receiver::<CommandService>()
            .expect("receiver");
        tx.send(PressureCommand {
            seq: 9,
            ..PressureCommand::default()
        })
        .expect("send");
        assert!(rx.drain_notifications().expect("wait") > 0, "not woken");
        assert_eq!(rx.try_receive().expect("receive").map(|c| c.seq), Some(9));
    }

    /// The two flavours differ only in the event companion: a subscriber of `ipc::Service`
    /// (the recorder, a Python client) reads what a publisher of [`Sem`] sends, and the other
    /// way round; a stray `ipc::Service` listener on a semaphore event service does not stop
    /// the semaphore publisher.
    #[test]
    fn both_flavours_share_the_samples_not_the_events() {
        let cfg = RunConfig::unique("flavours");
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let sem = Bus::<Sem>::create("sem", &cfg).expect("node");
        let ipc = Bus::new("ipc", &cfg).expect("node");
        let tx = sem.open_sender::<MarkerService>().expect("sender");
        let rx = ipc
            .open_subscription::<MarkerService>()
            .expect("subscription");
        tx.send(MarkerSample::new(4, 0, 4, 0, [0.0, 0.0, 0.56]))
            .expect("send");
        assert_eq!(rx.try_receive().expect("receive").map(|m| m.seq), Some(4));
        let tx2 = ipc.open_publisher::<StateService>().expect("publisher");
        let rx2 = sem
            .open_subscription::<StateService>()
            .expect("subscription");
        tx2.send_copy(StateEstimate {
            seq: 5,
            ..StateEstimate::default()
        })
        .expect("send");
        assert_eq!(rx2.try_receive().expect("receive").map(|s| s.seq), Some(5));
        // iceoryx2 does not check the event mechanism: a socket listener opens the semaphore
        // event service, and is never woken by its notifications.
        let stray = ipc.open_listener::<MarkerService>().expect("listener");
        let sent = tx.send(MarkerSample::new(6, 0, 6, 0, [0.0, 0.0, 0.56]));
        assert!(sent.is_ok(), "{sent:?}");
        assert_eq!(stray.try_wait(|_| {}).expect("try_wait"), 0, "woken");
        assert_eq!(rx.try_receive().expect("receive").map(|m| m.seq), Some(6));
    }

    #[test]
    fn unique_prefixes_differ_and_are_valid() {
        let a = RunConfig::unique("Test-1!");
        let b = RunConfig::unique("Test-1!");
        assert_ne!(a.prefix(), b.prefix());
        assert!(a.prefix().starts_with("test1_"), "{}", a.prefix());
        assert!(a.prefix().len() <= 40, "{}", a.prefix());
        assert_eq!(a.iceoryx().global.prefix.to_string(), a.prefix());
        assert!(RunConfig::unique("").prefix().starts_with("sa_"));
    }

    #[test]
    fn invalid_prefixes_are_refused() {
        for bad in ["", "a/b", "x y", &"p".repeat(65)] {
            let e = RunConfig::with_prefix(bad).expect_err(bad);
            assert!(e.to_string().contains("invalid iceoryx2 prefix"), "{e}");
        }
        assert!(files_of_prefix("").expect("empty prefix").is_empty());
    }

    #[test]
    fn service_table_lists_every_service_once() {
        let mut names: Vec<_> = SERVICES.iter().map(|s| s.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), SERVICES.len());
        for s in SERVICES {
            assert!(s.name.starts_with("softarm/"), "{}", s.name);
            assert!(
                s.qos.max_publishers >= 2,
                "{}: a restart needs 2 publishers",
                s.name
            );
            assert!(
                s.qos.history_size <= s.qos.subscriber_max_buffer_size,
                "{}",
                s.name
            );
            assert!(s.qos.enable_safe_overflow, "{}", s.name);
        }
    }

    /// `docs/wire-format.md`'s table of event mechanisms names exactly the services whose
    /// events follow the run's [`Events`] (the critical path), and they are the critical
    /// path's three hops.
    #[test]
    fn wire_format_doc_names_the_services_on_the_runs_events() {
        let critical: Vec<&str> = SERVICES
            .iter()
            .filter(|s| s.critical_path)
            .map(|s| s.name)
            .collect();
        assert_eq!(
            critical,
            ["softarm/marker", "softarm/state", "softarm/command"]
        );
        let row = wire_doc::DOC
            .lines()
            .find(|l| l.starts_with("| the critical path:"))
            .expect("the table of event mechanisms");
        let first = &wire_doc::cells(row)[0];
        let named: Vec<&str> = first
            .split('`')
            .filter(|w| w.starts_with("softarm/"))
            .collect();
        assert_eq!(named, critical, "{row}");
    }

    /// A bus of a run on semaphore events opens the critical path's event ports as [`Sem`]
    /// (on its `+sem` companion node) and every other service's as sockets; on socket events
    /// all are sockets. A sample sent by a socket-flavoured bus of a semaphore run wakes a
    /// [`Sem`] bus's listener (the mechanism is the run's, not the bus's type).
    #[test]
    fn a_run_on_semaphore_events_opens_the_critical_path_as_semaphores() {
        let cfg = RunConfig::unique("evmode");
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let bus = Bus::new("stage", &cfg).expect("node");
        assert_eq!(bus.events_of::<CommandService>(), Events::Semaphore);
        assert_eq!(bus.events_of::<SetpointService>(), Events::Socket);
        let rx = bus.open_receiver::<CommandService>().expect("receiver");
        assert!(
            rx.listener().is_none(),
            "a semaphore listener has no WaitSet use"
        );
        let sp = bus.open_receiver::<SetpointService>().expect("receiver");
        assert!(sp.listener().is_some());
        let sem = Bus::<Sem>::create("upstream", &cfg).expect("node");
        let tx = sem.open_sender::<CommandService>().expect("sender");
        tx.send(PressureCommand {
            seq: 3,
            ..PressureCommand::default()
        })
        .expect("send");
        assert!(rx.drain_notifications().expect("wait") > 0, "not woken");
        assert_eq!(rx.try_receive().expect("receive").map(|c| c.seq), Some(3));
        let names: Vec<String> = live_node_names(&cfg);
        assert!(
            names.iter().any(|n| n == "stage+sem"),
            "the companion node: {names:?}"
        );

        let socket = RunConfig::unique("evsock").with_events(Events::Socket);
        let _guard2 = PrefixGuard(socket.prefix().to_string());
        let bus = Bus::new("stage", &socket).expect("node");
        assert_eq!(bus.events_of::<CommandService>(), Events::Socket);
        let rx = bus.open_receiver::<CommandService>().expect("receiver");
        assert!(rx.listener().is_some());
        let tx = bus.open_sender::<CommandService>().expect("sender");
        tx.send(PressureCommand::default()).expect("send");
        assert!(rx.drain_notifications().expect("wait") > 0, "not woken");
    }

    fn live_node_names(cfg: &RunConfig) -> Vec<String> {
        use iceoryx2::node::{NodeState, NodeView as _};
        let mut names = Vec::new();
        Node::<Ipc>::list(cfg.iceoryx(), |state| {
            if let NodeState::Alive(view) = state
                && let Some(d) = view.details()
            {
                names.push(d.name().as_str().to_string());
            }
            iceoryx2::prelude::CallbackProgression::Continue
        })
        .expect("list");
        names
    }

    fn yes_safe(b: bool) -> &'static str {
        if b { "safe" } else { "none" }
    }

    /// `docs/wire-format.md`'s service table gives every service's type, size, alignment and
    /// QoS as defined here, and each payload section names its service.
    #[test]
    fn wire_format_doc_lists_every_service_with_its_qos() {
        let rows: Vec<Vec<String>> = wire_doc::DOC
            .lines()
            .filter(|l| l.starts_with("| `softarm/"))
            .map(wire_doc::cells)
            .collect();
        assert_eq!(rows.len(), SERVICES.len(), "one row per service");
        let types = wire_doc::types();
        for s in SERVICES {
            let q = s.qos;
            let row = rows
                .iter()
                .find(|r| r[0] == s.name)
                .unwrap_or_else(|| panic!("wire-format.md lacks {}", s.name));
            let want = [
                s.name.to_string(),
                s.type_name.to_string(),
                s.size.to_string(),
                s.align.to_string(),
                q.history_size.to_string(),
                q.subscriber_max_buffer_size.to_string(),
                q.subscriber_max_borrowed_samples.to_string(),
                yes_safe(q.enable_safe_overflow).to_string(),
                q.max_publishers.to_string(),
                q.max_subscribers.to_string(),
                q.max_nodes.to_string(),
                q.max_notifiers.to_string(),
                q.max_listeners.to_string(),
                q.event_max_nodes.to_string(),
            ];
            assert_eq!(
                &row[..want.len()],
                &want[..],
                "wire-format.md row of {}",
                s.name
            );
            let t = types
                .iter()
                .find(|t| t.name == s.type_name)
                .unwrap_or_else(|| panic!("no section for {}", s.type_name));
            assert_eq!(t.service, s.name, "section of {}", s.type_name);
            assert_eq!((t.size, t.align), (s.size, s.align), "{}", s.type_name);
        }
    }
}
