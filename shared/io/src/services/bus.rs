//! The bus: one process's iceoryx2 node in a run, the only way softarm code opens ports, and
//! the ports it opens ([`Sender`], [`Receiver`], [`Subscription`]), generic over the service
//! flavour: [`Ipc`] (socket events) or [`Sem`] (semaphore events).

use std::cell::{Cell, OnceCell};
use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    EventId, MessagingPattern, Node, NodeBuilder, NodeName, ServiceName, ZeroCopySend, ipc,
};
use iceoryx2::service::Service as IoxService;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;

use super::{
    BusError, Events, Result, RunConfig, ServiceSpec, remove_dead_nodes, restrict_to_owner,
};
use crate::msg::{LossCounter, Stamped as _};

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
/// The critical path uses no WaitSet with either flavour: a WaitSet would need socket events
/// (an epoll round and a datagram per hop, the slower wake-up), and each of its stages has one
/// input whose deadlines the alarm delivers, so one blocking wait does. The wake-up that remains
/// is the kernel's (futex wake, context switch, a halted CPU's return): what the figures of
/// issue 18 did not pay, since iceoryx2's adaptive timed wait kept their receivers running.
/// `--wait window` ([`crate::pipeline::window`]) keeps a stage running only when its input is
/// due: in a bounded window around each camera frame's expected arrival it polls its listener
/// with [`Listener::try_wait`] and yields between polls, and blocks as above outside it.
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

    pub(super) fn open_event<S: ServiceSpec>(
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

    /// Consumes pending notifications without blocking and passes their event ids to
    /// `on_event`; returns how many there were (the poll of
    /// [`crate::pipeline::alarm::Input`]'s wait window).
    pub fn poll_events(&self, mut on_event: impl FnMut(EventId)) -> Result<u64> {
        self.listener
            .try_wait(&mut on_event)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{
        AppliedPressure, LatencySummary, MarkerSample, PressureCommand, RigState, Setpoint,
        StateEstimate,
    };
    use crate::services::catalogue::sealed;
    use crate::services::testing::{PrefixGuard, TIMEOUT};
    use crate::services::{
        AppliedService, CommandService, LatencyService, MarkerService, Qos, RigService, SHM_DIR,
        SetpointService, StateService, cleanup_prefix, files_of_prefix,
    };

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

    /// A descriptor with another payload under the marker's name (possible only inside
    /// `services`: the trait is sealed).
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
}
