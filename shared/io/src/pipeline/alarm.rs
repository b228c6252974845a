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
//! [`Input`] is a stage's receiver with its alarm. With `--wait window`
//! ([`WaitPolicy::Window`], [`super::window`]) it also polls: around each camera frame's
//! expected arrival its wait takes the listener's notifications without blocking, yielding the
//! CPU between polls, and returns at the stage's deadline itself when that falls in the window
//! (never later than the alarm would, never earlier than set); outside the window the alarm
//! wakes it at the window's start or the deadline, whichever is first.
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

use std::cell::Cell;
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::EventId;
use iceoryx2::service::Service as IoxService;

use super::window::{Arrivals, SpinWindow, WaitPolicy};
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
    /// The alarm fired (its deadline may have been moved since: compare the time). With
    /// [`WaitPolicy::Window`] only when the deadline has passed.
    pub alarm: bool,
}

/// The one input a stage on the critical path sleeps on: a receiver and the alarm that
/// notifies its listener at the stage's next deadline. The same for both [`Events`]
/// mechanisms, in lockstep and in real time.
///
/// With [`WaitPolicy::Window`] (`--wait window`, real time) the stage tells it each frame it
/// took ([`Self::saw_frame`]), and [`Self::wait_until`] polls the listener without blocking
/// in a window around the next frame's expected arrival ([`super::window`]).
///
/// [`Events`]: crate::services::Events
#[derive(Debug)]
pub struct Input<S: ServiceSpec> {
    rx: Receiver<S>,
    alarm: Alarm,
    policy: WaitPolicy,
    arrivals: Cell<Arrivals>,
    stats: Cell<WindowStats>,
}

/// What the polls of [`WaitPolicy::Window`] did ([`Input::window_stats`]; logged when the input
/// is dropped).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WindowStats {
    /// Polls started (each ends with a notification, the deadline or the window's end).
    pub polls: u64,
    /// Polls that ended with a sample's notification: a sample taken without a wake-up.
    pub caught: u64,
    /// Polls that ended at the stage's deadline.
    pub deadlines: u64,
}

impl<S: ServiceSpec> Input<S> {
    /// Opens the receiver of `S` on `bus` and starts its alarm (its node named `alarm_name`);
    /// it waits with [`WaitPolicy::Block`].
    pub fn open(bus: &Bus, alarm_name: &str) -> Result<Self> {
        let rx = bus.open_receiver::<S>()?;
        let alarm = Alarm::new::<S, crate::services::Ipc>(alarm_name, bus.run())?;
        Ok(Self {
            rx,
            alarm,
            policy: WaitPolicy::Block,
            arrivals: Cell::new(Arrivals::new(Duration::from_secs(1))),
            stats: Cell::new(WindowStats::default()),
        })
    }

    /// This input waiting with `policy`, its frames expected every `frame_period` (the
    /// configured camera rate) after the last one it saw.
    pub fn with_wait(mut self, policy: WaitPolicy, frame_period: Duration) -> Self {
        self.policy = policy;
        self.arrivals = Cell::new(Arrivals::new(frame_period));
        self
    }

    /// The receiver.
    pub fn receiver(&self) -> &Receiver<S> {
        &self.rx
    }

    /// How it waits.
    pub fn policy(&self) -> WaitPolicy {
        self.policy
    }

    /// What the polls of the wait window did so far.
    pub fn window_stats(&self) -> WindowStats {
        self.stats.get()
    }

    /// The stage took a sample of the camera frame `frame_seq` at `t_ns`: the next frame is
    /// expected a frame period later (a repeated `frame_seq` changes nothing; see
    /// [`Arrivals::saw`]). Only [`WaitPolicy::Window`] uses it.
    pub fn saw_frame(&self, frame_seq: u64, t_ns: u64) {
        let mut a = self.arrivals.get();
        a.saw(frame_seq, t_ns);
        self.arrivals.set(a);
    }

    /// Sleeps until a notification comes or `deadline_ns` (`CLOCK_MONOTONIC`; `None`: no
    /// deadline) passes; `None` when the process should stop. Samples are then taken from
    /// [`Self::receiver`].
    ///
    /// With [`WaitPolicy::Window`], inside the window around the next frame's expected arrival
    /// it polls instead: a non-blocking wait on the listener, the clock and
    /// [`std::thread::yield_now`], until a notification, the deadline (it returns at the
    /// deadline itself, [`Woke::alarm`], not later) or the window's end; outside it, it blocks
    /// with the alarm at the deadline or the next window's start, whichever comes first.
    pub fn wait_until(&self, deadline_ns: Option<u64>) -> Result<Option<Woke>> {
        match self.policy {
            WaitPolicy::Block => self.block_until(deadline_ns),
            WaitPolicy::Window(w) => self.window_until(&w, deadline_ns),
        }
    }

    fn block_until(&self, deadline_ns: Option<u64>) -> Result<Option<Woke>> {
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

    fn window_until(&self, w: &SpinWindow, deadline_ns: Option<u64>) -> Result<Option<Woke>> {
        let deadline = deadline_ns.unwrap_or(u64::MAX);
        loop {
            if stop_requested() {
                return Ok(None);
            }
            let now = monotonic_ns();
            if now >= deadline {
                let mut notified = false;
                self.rx.poll_events(|id| notified |= id != ALARM)?;
                return Ok(Some(Woke {
                    notified,
                    alarm: true,
                }));
            }
            let window = self.arrivals.get().window(w, now);
            match window {
                Some((start, end)) if start <= now => {
                    // The alarm would only wake this thread's core for nothing: the poll
                    // watches the deadline itself.
                    self.alarm.clear();
                    if let Some(woke) = self.poll_until(end, deadline)? {
                        return Ok(Some(woke));
                    }
                    // The window closed empty: the next one, or a blocking wait.
                }
                _ => {
                    let wake = window.map_or(deadline, |(start, _)| start.min(deadline));
                    if wake == u64::MAX {
                        self.alarm.clear();
                    } else {
                        self.alarm.set(wake);
                    }
                    let mut notified = false;
                    let waited = self.rx.wait_blocking(|id| notified |= id != ALARM);
                    if stop_requested() {
                        return Ok(None);
                    }
                    waited?;
                    let alarm = monotonic_ns() >= deadline;
                    if notified || alarm {
                        return Ok(Some(Woke { notified, alarm }));
                    }
                    // The window's start (or an alarm of a deadline since replaced): poll.
                }
            }
        }
    }

    /// Polls the listener until a notification (`Some`), `deadline` (`Some`, with
    /// [`Woke::alarm`]) or `end` (`None`), yielding the CPU between polls.
    fn poll_until(&self, end: u64, deadline: u64) -> Result<Option<Woke>> {
        let mut stats = self.stats.get();
        stats.polls += 1;
        loop {
            let mut notified = false;
            self.rx.poll_events(|id| notified |= id != ALARM)?;
            let now = monotonic_ns();
            let alarm = now >= deadline;
            if notified || alarm {
                stats.caught += u64::from(notified);
                stats.deadlines += u64::from(alarm);
                self.stats.set(stats);
                return Ok(Some(Woke { notified, alarm }));
            }
            // No look at the stop latch here: a window is at most 10 ms (`SpinWindow::MAX_US`
            // each side) and the caller looks after it.
            if now >= end {
                self.stats.set(stats);
                return Ok(None);
            }
            std::thread::yield_now();
        }
    }
}

impl<S: ServiceSpec> Drop for Input<S> {
    fn drop(&mut self) {
        if let WaitPolicy::Window(w) = self.policy {
            let st = self.stats.get();
            tracing::info!(
                service = S::NAME,
                window_us = %w,
                polls = st.polls,
                caught = st.caught,
                deadlines = st.deadlines,
                "wait window"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::{CommandService, Events, Ipc, Sem, cleanup_prefix};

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

    /// `--wait window`: an input that polls around each sample's expected arrival delivers
    /// every sample of a source with a 5 ms period (jittered by up to 100 us, every 7th frame
    /// lost), in order, and returns at every deadline of a 3 ms tick (inside and outside the
    /// windows, until 5 ticks after the last sample) no earlier than it; samples are caught by
    /// the polls.
    fn window_delivers_every_sample_and_deadline(events: Events, tag: &str) {
        const N: u64 = 60;
        const PERIOD_NS: u64 = 5_000_000;
        const TICK_NS: u64 = 3_000_000;
        let cfg = RunConfig::unique(tag).with_events(events);
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let bus = Bus::new("stage", &cfg).expect("bus");
        let window = SpinWindow {
            before: Duration::from_micros(300),
            after: Duration::from_micros(300),
        };
        let input = Input::<CommandService>::open(&bus, "stage-alarm")
            .expect("input")
            .with_wait(WaitPolicy::Window(window), Duration::from_nanos(PERIOD_NS));
        let source_cfg = cfg.clone();
        let (ready_tx, ready_rx) = mpsc::channel();
        let source = std::thread::spawn(move || {
            let bus = Bus::new("source", &source_cfg).expect("bus");
            let tx = bus.open_sender::<CommandService>().expect("sender");
            ready_tx.send(()).expect("ready");
            let t0 = monotonic_ns();
            let mut frame = 0;
            for seq in 0..N {
                frame += if seq % 7 == 6 { 2 } else { 1 };
                let due = t0 + frame * PERIOD_NS + (seq * 37 % 11) * 10_000;
                let now = monotonic_ns();
                if due > now {
                    std::thread::sleep(Duration::from_nanos(due - now));
                }
                let c = crate::msg::PressureCommand {
                    seq,
                    frame_seq: frame,
                    ..crate::msg::PressureCommand::default()
                };
                tx.send(c).expect("send");
            }
        });
        ready_rx.recv().expect("the source started");
        let start = monotonic_ns();
        let hang_guard = start + 10_000_000_000;
        let mut deadline = start + TICK_NS;
        let (mut got, mut served, mut late_max) = (Vec::new(), 0u64, 0u64);
        let mut end = u64::MAX;
        while deadline <= end && monotonic_ns() < hang_guard {
            let woke = input
                .wait_until(Some(deadline))
                .expect("wait")
                .expect("no stop was requested");
            let now = monotonic_ns();
            if woke.alarm {
                assert!(now >= deadline, "woke {} ns early", deadline - now);
            }
            while let Some(c) = input.receiver().try_receive().expect("receive") {
                input.saw_frame(c.frame_seq, monotonic_ns());
                got.push(c.seq);
                if got.len() as u64 == N {
                    end = monotonic_ns() + 5 * TICK_NS;
                }
            }
            if now >= deadline {
                late_max = late_max.max(now - deadline);
                served += 1;
                deadline += TICK_NS;
            }
        }
        source.join().expect("the source");
        assert!(
            monotonic_ns() < hang_guard,
            "hung: {served} deadlines, {got:?}"
        );
        assert_eq!(got, (0..N).collect::<Vec<_>>(), "every sample, in order");
        // Every deadline up to 5 ticks after the last sample was served (the loop's end).
        assert_eq!(served, (deadline - start) / TICK_NS - 1);
        let stats = input.window_stats();
        assert!(
            stats.polls > 0 && stats.caught > 0 && stats.deadlines > 0,
            "{stats:?}"
        );
        eprintln!(
            "{}: {stats:?}, {served} deadlines, the latest {late_max} ns after its time",
            events.name()
        );
    }

    #[test]
    fn a_window_delivers_every_sample_and_deadline_on_semaphores() {
        window_delivers_every_sample_and_deadline(Events::Semaphore, "win-sem");
    }

    #[test]
    fn a_window_delivers_every_sample_and_deadline_on_sockets() {
        window_delivers_every_sample_and_deadline(Events::Socket, "win-uds");
    }

    /// Without a frame, or more than three frame periods after the last, a window input polls
    /// nothing: it blocks until its deadline, as `--wait block` does.
    #[test]
    fn an_idle_window_input_only_blocks() {
        let cfg = RunConfig::unique("win-idle");
        let _guard = PrefixGuard(cfg.prefix().to_string());
        let bus = Bus::new("stage", &cfg).expect("bus");
        let input = Input::<CommandService>::open(&bus, "stage-alarm")
            .expect("input")
            .with_wait(
                WaitPolicy::Window(SpinWindow::DEFAULT),
                Duration::from_millis(2),
            );
        let t0 = monotonic_ns();
        let woke = input.wait_until(Some(t0 + 10_000_000)).expect("wait");
        assert_eq!(
            woke,
            Some(Woke {
                notified: false,
                alarm: true
            })
        );
        assert!(monotonic_ns() >= t0 + 10_000_000);
        assert_eq!(
            input.window_stats(),
            WindowStats::default(),
            "no frame: no poll"
        );
        // A frame, then none: three windows at most (one per period), then a blocking wait.
        let t1 = monotonic_ns();
        input.saw_frame(1, t1);
        let woke = input.wait_until(Some(t1 + 20_000_000)).expect("wait");
        assert!(woke.is_some_and(|w| w.alarm && !w.notified));
        assert!(monotonic_ns() >= t1 + 20_000_000);
        let stats = input.window_stats();
        assert!(stats.polls <= 3 && stats.caught == 0, "{stats:?}");
    }
}
