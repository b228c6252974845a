//! The services by name, for tools that handle any of them (`softarm list`, `echo`, `hz`,
//! `top`, `export --mcap`): the one place that maps a service's name to its [`ServiceSpec`],
//! and so to its payload type.
//!
//! A tool does not match on names itself: it looks a name up with [`Topic::from_name`] and
//! hands a [`TopicVisitor`] to [`Topic::visit`], which calls the visitor's generic method with
//! the service's type; a recorded sample is handed to a [`SampleVisitor`] with its type by
//! [`visit_record`].
//!
//! ```
//! use softarm::services::ServiceSpec;
//! use softarm::topics::{Topic, TopicVisitor};
//!
//! struct Size;
//! impl TopicVisitor for Size {
//!     type Output = usize;
//!     fn visit<S: ServiceSpec>(self) -> usize
//!     where
//!         S::Payload: softarm::topics::TopicPayload,
//!     {
//!         size_of::<S::Payload>()
//!     }
//! }
//! let t = Topic::from_name("softarm/marker").expect("a service");
//! assert_eq!(t.visit(Size), 88);
//! assert_eq!(Topic::from_name("marker"), Some(t)); // the `softarm/` may be left out
//! ```

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::msg::Stamped;
use crate::record::Record;
use crate::services::{
    AppliedService, CommandService, GoalService, GoalStatusService, HeartbeatService,
    LatencyService, MarkerService, RigService, ServiceInfo, ServiceSpec, SetpointService,
    StateService,
};

/// What a tool may do with every payload: serialise it (JSON, MCAP), parse it back, and make a
/// zero value of it (the shape of its JSON schema).
pub trait TopicPayload: Serialize + DeserializeOwned + Default + Stamped {}
impl<T: Serialize + DeserializeOwned + Default + Stamped> TopicPayload for T {}

/// One softarm service, as a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `softarm/marker` ([`MarkerService`]).
    Marker,
    /// `softarm/state` ([`StateService`]).
    State,
    /// `softarm/setpoint` ([`SetpointService`]).
    Setpoint,
    /// `softarm/command` ([`CommandService`]).
    Command,
    /// `softarm/applied` ([`AppliedService`]).
    Applied,
    /// `softarm/rig` ([`RigService`]).
    Rig,
    /// `softarm/latency` ([`LatencyService`]).
    Latency,
    /// `softarm/heartbeat` ([`HeartbeatService`]).
    Heartbeat,
    /// `softarm/goal` ([`GoalService`]).
    Goal,
    /// `softarm/goal-status` ([`GoalStatusService`]).
    GoalStatus,
}

/// Something done with a service's type: [`Topic::visit`] calls [`TopicVisitor::visit`] with
/// the [`ServiceSpec`] of its topic.
pub trait TopicVisitor {
    /// What the visit returns.
    type Output;
    /// Called with the service's type.
    fn visit<S: ServiceSpec>(self) -> Self::Output
    where
        S::Payload: TopicPayload;
}

/// Something done with one typed sample: [`visit_record`] calls [`SampleVisitor::sample`].
pub trait SampleVisitor {
    /// What the visit returns.
    type Output;
    /// Called with the sample's topic, its service's type and the sample.
    fn sample<S: ServiceSpec>(self, topic: Topic, payload: &S::Payload) -> Self::Output
    where
        S::Payload: TopicPayload;
}

struct Info;
impl TopicVisitor for Info {
    type Output = ServiceInfo;
    fn visit<S: ServiceSpec>(self) -> ServiceInfo
    where
        S::Payload: TopicPayload,
    {
        ServiceInfo::of::<S>()
    }
}

impl Topic {
    /// Every topic, in the order of [`crate::services::SERVICES`].
    pub const ALL: [Topic; 10] = [
        Topic::Marker,
        Topic::State,
        Topic::Setpoint,
        Topic::Command,
        Topic::Applied,
        Topic::Rig,
        Topic::Latency,
        Topic::Heartbeat,
        Topic::Goal,
        Topic::GoalStatus,
    ];

    /// Calls `v` with this topic's service type: the only place that maps a topic to its type.
    pub fn visit<V: TopicVisitor>(self, v: V) -> V::Output {
        match self {
            Topic::Marker => v.visit::<MarkerService>(),
            Topic::State => v.visit::<StateService>(),
            Topic::Setpoint => v.visit::<SetpointService>(),
            Topic::Command => v.visit::<CommandService>(),
            Topic::Applied => v.visit::<AppliedService>(),
            Topic::Rig => v.visit::<RigService>(),
            Topic::Latency => v.visit::<LatencyService>(),
            Topic::Heartbeat => v.visit::<HeartbeatService>(),
            Topic::Goal => v.visit::<GoalService>(),
            Topic::GoalStatus => v.visit::<GoalStatusService>(),
        }
    }

    /// The facts of the service (name, type name, size, QoS).
    pub fn info(self) -> ServiceInfo {
        self.visit(Info)
    }

    /// The service name, e.g. `softarm/marker`.
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// The payload's type name on the wire, e.g. `MarkerSample`.
    pub fn type_name(self) -> &'static str {
        self.info().type_name
    }

    /// The service name's last part, without the `softarm/`, e.g. `marker`.
    pub fn short_name(self) -> &'static str {
        let name = self.name();
        name.rsplit_once('/').map_or(name, |(_, last)| last)
    }

    /// The topic of the service `name` (`softarm/marker`, or `marker` without the
    /// `softarm/`), if softarm has it.
    pub fn from_name(name: &str) -> Option<Topic> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == name || (!name.contains('/') && t.short_name() == name))
    }

    /// Every service name, comma-separated (for error messages).
    pub fn names() -> String {
        Self::ALL.map(Topic::name).join(", ")
    }
}

impl std::fmt::Display for Topic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Calls `v` with the sample a log record holds and its service's type; `None` for the records
/// that hold no sample (header, ticks of an in-process run, settings, loss counts).
pub fn visit_record<V: SampleVisitor>(record: &Record, v: V) -> Option<V::Output> {
    Some(match record {
        Record::Marker(p) => v.sample::<MarkerService>(Topic::Marker, p),
        Record::State(p) => v.sample::<StateService>(Topic::State, p),
        Record::Setpoint(p) => v.sample::<SetpointService>(Topic::Setpoint, p),
        Record::Command(p) => v.sample::<CommandService>(Topic::Command, p),
        Record::Applied(p) => v.sample::<AppliedService>(Topic::Applied, p),
        Record::Rig(p) => v.sample::<RigService>(Topic::Rig, p),
        Record::Latency(p) => v.sample::<LatencyService>(Topic::Latency, p),
        Record::Header(_)
        | Record::Tick(_)
        | Record::Pipeline(_)
        | Record::Losses(_)
        | Record::Decimation(_) => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{MarkerSample, PressureCommand};
    use crate::services::SERVICES;

    #[test]
    fn topics_are_the_services_in_order() {
        let infos: Vec<ServiceInfo> = Topic::ALL.iter().map(|t| t.info()).collect();
        assert_eq!(infos, SERVICES.to_vec());
        for t in Topic::ALL {
            assert_eq!(Topic::from_name(t.name()), Some(t));
            let short = t.name().trim_start_matches("softarm/");
            assert_eq!(t.short_name(), short);
            assert_eq!(Topic::from_name(short), Some(t));
        }
        assert_eq!(Topic::from_name("softarm/nope"), None);
        assert_eq!(Topic::from_name("other/marker"), None);
        assert!(Topic::names().contains("softarm/heartbeat"));
    }

    struct Seq;
    impl SampleVisitor for Seq {
        type Output = (Topic, u64, &'static str);
        fn sample<S: ServiceSpec>(self, topic: Topic, p: &S::Payload) -> Self::Output
        where
            S::Payload: TopicPayload,
        {
            (topic, p.seq(), S::TYPE_NAME)
        }
    }

    #[test]
    fn records_are_visited_with_their_type() {
        let m = Record::Marker(MarkerSample::new(7, 1, 2, 3, [0.0; 3]));
        assert_eq!(
            visit_record(&m, Seq),
            Some((Topic::Marker, 7, "MarkerSample"))
        );
        let c = Record::Command(PressureCommand {
            seq: 9,
            ..PressureCommand::default()
        });
        assert_eq!(
            visit_record(&c, Seq),
            Some((Topic::Command, 9, "PressureCommand"))
        );
        assert_eq!(visit_record(&Record::Decimation(2), Seq), None);
    }
}
