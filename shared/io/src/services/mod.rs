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
//!
//! The module's parts: [`catalogue`] (the services: names, payloads, QoS), [`run`] (a run's
//! prefix and event mechanism), [`bus`] (the node, the ports and the two service flavours)
//! and [`cleanup`] (what dead nodes and finished runs leave behind). Their items are
//! re-exported here: `softarm::services::Bus`, `softarm::services::MarkerService`, ...

use std::path::PathBuf;

use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

pub mod bus;
pub mod catalogue;
pub mod cleanup;
pub mod run;

pub use bus::{
    Bus, EventListener, EventNotifier, Ipc, ListenerOf, PublisherOf, Receiver, SEM_NODE_SUFFIX,
    Sem, Sender, SubscriberOf, Subscription,
};
pub use catalogue::{
    AppliedService, CommandService, GoalService, GoalStatusService, HeartbeatService,
    LatencyService, MarkerService, Qos, RigService, SERVICES, ServiceInfo, ServiceSpec,
    SetpointService, StateService,
};
pub use cleanup::{
    SHM_DIR, cleanup_prefix, files_of_prefix, live_nodes, remove_dead_nodes, restrict_to_owner,
};
pub use run::{DEFAULT_PREFIX, Events, PREFIX_ENV, RunConfig};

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

/// What the tests of the parts share.
#[cfg(test)]
mod testing {
    use std::time::Duration;

    use super::cleanup_prefix;

    pub const TIMEOUT: Duration = Duration::from_secs(10);

    /// Removes a test run's files when the test ends, failed or not.
    pub struct PrefixGuard(pub String);
    impl Drop for PrefixGuard {
        fn drop(&mut self) {
            let _ = cleanup_prefix(&self.0);
        }
    }

    /// Kills and reaps a child process when the test ends, failed or not.
    pub struct ChildGuard(pub std::process::Child);
    impl Drop for ChildGuard {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}
