//! The catalogue: every softarm service with its name, payload type, wire type name and QoS,
//! and [`SERVICES`], the same facts as values. The names come from
//! [`crate::msg::service_names`].

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::{
    AppliedPressure, Goal, GoalStatus, LatencySummary, LauncherHeartbeat, MarkerSample,
    PressureCommand, RigState, Setpoint, Stamped, StateEstimate, service_names,
};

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

/// The seal of [`ServiceSpec`]: nameable inside `services` only (its tests' specs).
pub(super) mod sealed {
    /// Only the catalogue (and the tests of `services`) defines services.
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
    /// use the run's [`Events`](super::Events) mechanism; otherwise they are always sockets ([`Ipc`](super::Ipc)).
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
    /// The events follow the run's [`Events`](super::Events) (else they are sockets).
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::wire_doc;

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
    /// events follow the run's [`Events`](super::Events) (the critical path), and they are the critical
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
