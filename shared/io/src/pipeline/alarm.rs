//! Deadlines for a stage that sleeps on one semaphore listener ([`crate::services::Sem`]).
//!
//! A semaphore has no file descriptor, so such a stage cannot put a timer beside its listener
//! in a WaitSet, and iceoryx2 0.10's timed wait on a semaphore spins (see [`Sem`]). Instead,
//! an [`Alarm`] is a small thread that sleeps in the kernel until an absolute
//! `CLOCK_MONOTONIC` deadline and then notifies the stage's own listener with the event id
//! [`ALARM`]: the stage has one blocking wait ([`Receiver::wait_blocking`]) for its samples and
//! its deadlines, and tells them apart by the event id.
//!
//! The stage arms the alarm with [`Alarm::set`] (an absolute deadline, replacing the previous
//! one): a watchdog re-arms it at every sample (`last sample + timeout`), a periodic tick at
//! `previous deadline + period` (no drift). Moving a deadline later costs one uncontended lock:
//! the thread wakes at the old deadline, finds the new one and sleeps again; only a deadline
//! moved earlier wakes the thread at once. The thread sleeps with a timer slack of 1 ns (the
//! default 50 us would make every deadline up to 50 us late) and leaves SIGINT and SIGTERM to
//! the stage's thread. They do not end its blocking wait (iceoryx2's handler is installed with
//! `SA_RESTART`, and Linux restarts `sem_wait` and a socket's `recv` after it), so the alarm
//! also looks at the stop latch ([`super::stop_requested`]) every [`STOP_CHECK`] and notifies
//! once when a stop was requested: the stage finds the latch set when it wakes.
//!
//! The alarm notifies with the events the run gives its service
//! ([`Bus::events_of`](crate::services::Bus::events_of)): the same code serves a stage on
//! semaphore and on socket events.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use softarm::pipeline::alarm::{ALARM, Alarm};
//! use softarm::services::{Bus, CommandService, RunConfig, Sem};
//! let cfg = RunConfig::from_env()?;
//! let bus = Bus::<Sem>::create("sink", &cfg)?;
//! let commands = bus.open_receiver::<CommandService>()?;
//! let alarm = Alarm::new::<CommandService, Sem>("sink-alarm", &cfg)?;
//! alarm.set(softarm::pipeline::monotonic_ns() + 5_000_000);
//! let mut fired = false;
//! commands.wait_blocking(|id| fired |= id == ALARM)?;
//! # Ok(()) }
//! ```
//!
//! [`Sem`]: crate::services::Sem
//! [`Receiver::wait_blocking`]: crate::services::Receiver::wait_blocking

use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::EventId;
use iceoryx2::service::Service as IoxService;

use super::{PipelineError, Result, monotonic_ns, stop_requested};
use crate::services::{Bus, Receiver, RunConfig, ServiceSpec};

/// The event id an [`Alarm`] notifies with (the samples' notifications use iceoryx2's default
/// id, 0).
pub const ALARM: EventId = EventId::new(7);

/// How often the alarm thread looks at the stop latch (see the module docs): what the
/// WaitSets of the other stages do, with the same period.
pub const STOP_CHECK: Duration = Duration::from_millis(200);

#[derive(Debug, Default)]
struct State {
    /// The armed deadline, `CLOCK_MONOTONIC` ns.
    deadline_ns: Option<u64>,
    stop: bool,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // The state is two plain fields: a panic elsewhere cannot leave it inconsistent.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A thread that notifies the event companion of a service at an absolute deadline (see the
/// module docs). Dropping it stops the thread.
#[derive(Debug)]
pub struct Alarm {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<()>>>,
}

impl Alarm {
    /// Starts the alarm thread of the listener(s) of `S`'s event companion in the run `cfg`,
    /// from a bus of the flavour `T` (with the events the run gives `S`); the thread's node is
    /// called `node_name`. Disarmed until [`Self::set`].
    pub fn new<S: ServiceSpec, T: IoxService + 'static>(
        node_name: &str,
        cfg: &RunConfig,
    ) -> Result<Self> {
        let shared = Arc::new(Shared::default());
        let (ready_tx, ready_rx) = mpsc::channel();
        let name = node_name.to_string();
        let cfg = cfg.clone();
        let thread_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || run::<S, T>(&name, &cfg, &thread_shared, &ready_tx))
            .map_err(|e| PipelineError::Invalid(format!("cannot start the alarm thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => Err(match thread.join() {
                Ok(Err(e)) => e,
                _ => PipelineError::Invalid("the alarm thread ended at its start".into()),
            }),
        }
    }

    /// Arms the alarm for `deadline_ns` (`CLOCK_MONOTONIC`), replacing the armed deadline. A
    /// deadline already past fires at once.
    pub fn set(&self, deadline_ns: u64) {
        let mut st = self.shared.lock();
        let earlier = st.deadline_ns.is_none_or(|d| deadline_ns < d);
        st.deadline_ns = Some(deadline_ns);
        drop(st);
        if earlier {
            self.shared.changed.notify_one();
        }
    }

    /// Disarms the alarm (an alarm already sent stays in the listener).
    pub fn clear(&self) {
        self.shared.lock().deadline_ns = None;
    }

    /// The armed deadline, if any.
    pub fn deadline_ns(&self) -> Option<u64> {
        self.shared.lock().deadline_ns
    }
}

impl Drop for Alarm {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.changed.notify_one();
        if let Some(t) = self.thread.take()
            && let Ok(Err(e)) = t.join()
        {
            tracing::warn!(error = %e, "the alarm thread failed");
        }
    }
}

fn run<S: ServiceSpec, T: IoxService>(
    name: &str,
    cfg: &RunConfig,
    shared: &Shared,
    ready: &mpsc::Sender<Result<()>>,
) -> Result<()> {
    let setup = || -> Result<_> {
        // Signals go to the stage's thread, whose blocking wait they interrupt.
        let mut stops = nix::sys::signal::SigSet::empty();
        stops.add(nix::sys::signal::Signal::SIGINT);
        stops.add(nix::sys::signal::Signal::SIGTERM);
        nix::sys::signal::pthread_sigmask(
            nix::sys::signal::SigmaskHow::SIG_BLOCK,
            Some(&stops),
            None,
        )
        .map_err(|e| PipelineError::Invalid(format!("alarm thread: sigmask: {}", e.desc())))?;
        nix::sys::prctl::set_timerslack(1).map_err(|e| {
            PipelineError::Invalid(format!("alarm thread: timer slack: {}", e.desc()))
        })?;
        let bus = Bus::<T>::create(name, cfg)?;
        let notifier = bus.open_event_notifier::<S>()?;
        Ok((bus, notifier))
    };
    let (_bus, notifier) = match setup() {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return Ok(());
        }
    };
    let mut stop_sent = false;
    loop {
        let mut st = shared.lock();
        loop {
            if st.stop {
                return Ok(());
            }
            if !stop_sent && stop_requested() {
                stop_sent = true;
                break;
            }
            let now = monotonic_ns();
            let sleep = match st.deadline_ns {
                Some(d) if now >= d => {
                    st.deadline_ns = None;
                    break;
                }
                Some(d) => Duration::from_nanos(d - now).min(STOP_CHECK),
                None => STOP_CHECK,
            };
            st = shared
                .changed
                .wait_timeout(st, sleep)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        drop(st);
        notifier
            .notify_with_custom_event_id(ALARM)
            .map_err(|e| PipelineError::Invalid(format!("the alarm cannot notify: {e:?}")))?;
    }
}

/// What woke a stage from [`Input::wait_until`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Woke {
    /// A sample's notification came.
    pub notified: bool,
    /// The alarm fired (its deadline may have been moved since: compare the time).
    pub alarm: bool,
}

/// The one input a stage on the critical path sleeps on: a receiver and the alarm that
/// notifies its listener at the stage's next deadline. The same for both [`Events`]
/// mechanisms, in lockstep and in real time.
///
/// [`Events`]: crate::services::Events
#[derive(Debug)]
pub struct Input<S: ServiceSpec> {
    rx: Receiver<S>,
    alarm: Alarm,
}

impl<S: ServiceSpec> Input<S> {
    /// Opens the receiver of `S` on `bus` and starts its alarm (its node named `alarm_name`).
    pub fn open(bus: &Bus, alarm_name: &str) -> Result<Self> {
        let rx = bus.open_receiver::<S>()?;
        let alarm = Alarm::new::<S, crate::services::Ipc>(alarm_name, bus.run())?;
        Ok(Self { rx, alarm })
    }

    /// The receiver.
    pub fn receiver(&self) -> &Receiver<S> {
        &self.rx
    }

    /// Sleeps until a notification comes or `deadline_ns` (`CLOCK_MONOTONIC`; `None`: no
    /// deadline) passes; `None` when the process should stop. Samples are then taken from
    /// [`Self::receiver`].
    pub fn wait_until(&self, deadline_ns: Option<u64>) -> Result<Option<Woke>> {
        match deadline_ns {
            Some(d) => self.alarm.set(d),
            None => self.alarm.clear(),
        }
        let mut woke = Woke::default();
        let waited = self.rx.wait_blocking(|id| {
            if id == ALARM {
                woke.alarm = true;
            } else {
                woke.notified = true;
            }
        });
        if stop_requested() {
            return Ok(None);
        }
        waited?;
        Ok(Some(woke))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::{CommandService, Ipc, Sem, cleanup_prefix};

    struct PrefixGuard(String);
    impl Drop for PrefixGuard {
        fn drop(&mut self) {
            let _ = cleanup_prefix(&self.0);
        }
    }

    /// An alarm wakes a stage blocked on its semaphore listener no earlier than the deadline,
    /// with the alarm's id; a deadline moved later is kept (the first one does not fire), and a
    /// sample's notification comes with the default id, not the alarm's.
    fn alarm_wakes_the_listener<T: IoxService + 'static>(tag: &str) {
        let cfg = RunConfig::unique(tag);
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let bus = Bus::<T>::create("stage", &cfg).expect("bus");
        let rx = bus.open_receiver::<CommandService>().expect("receiver");
        let tx = bus.open_sender::<CommandService>().expect("sender");
        let alarm = Alarm::new::<CommandService, T>("stage-alarm", &cfg).expect("alarm");

        let t0 = monotonic_ns();
        alarm.set(t0 + 20_000_000);
        alarm.set(t0 + 40_000_000);
        let mut ids = Vec::new();
        rx.wait_blocking(|id| ids.push(id)).expect("wait");
        let woke = monotonic_ns();
        assert_eq!(ids, vec![ALARM]);
        assert!(
            woke >= t0 + 40_000_000,
            "woke {} ns early",
            t0 + 40_000_000 - woke
        );
        assert_eq!(alarm.deadline_ns(), None, "a fired alarm is disarmed");

        tx.send(crate::msg::PressureCommand::default())
            .expect("send");
        let mut ids = Vec::new();
        rx.wait_blocking(|id| ids.push(id)).expect("wait");
        assert_eq!(ids, vec![EventId::new(0)]);
        assert!(rx.try_receive().expect("receive").is_some());
    }

    #[test]
    fn an_alarm_wakes_a_semaphore_listener_at_its_deadline() {
        alarm_wakes_the_listener::<Sem>("alarm-sem");
    }

    #[test]
    fn an_alarm_wakes_a_socket_listener_at_its_deadline() {
        alarm_wakes_the_listener::<Ipc>("alarm-uds");
    }
}
