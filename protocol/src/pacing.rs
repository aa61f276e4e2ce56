//! A process's stop request and the clock its loops are paced by, on a tokio runtime: the
//! signals (SIGINT, SIGTERM, SIGHUP) are tokio signal streams waited for by a task, and a
//! loop that must act at a given instant (a virtual camera's next frame, a proxy's next
//! delayed delivery) sleeps on tokio's timer until that absolute deadline or the stop,
//! whichever comes first: no polling in slices, and a schedule that never drifts, since
//! every wait is to a deadline rather than for a duration.
//!
//! The loops themselves stay synchronous (a detector or a scenario's plan is CPU work on a
//! thread of its own, as the fusion center's filter is); they block on the runtime only to
//! wait. tokio's timer has a resolution of 1 ms, so a wait ends up to 1 ms after its
//! deadline.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A stop request shared by a process's loops, its signal task and its tests.
#[derive(Debug, Default)]
pub struct Stop {
    requested: AtomicBool,
    notify: tokio::sync::Notify,
}

impl Stop {
    /// A stop not yet requested.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// A stop already requested (a run that must end before it starts).
    pub fn requested_now() -> Arc<Self> {
        let s = Self::new();
        s.request();
        s
    }

    /// Requests the stop and wakes every waiter; idempotent.
    pub fn request(&self) {
        self.requested.store(true, Ordering::SeqCst);
        self.notify.notify_waiters();
    }

    /// Whether the stop was requested.
    pub fn is_requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    /// Resolves once the stop is requested (at once if it already was).
    pub async fn requested(&self) {
        loop {
            let notified = self.notify.notified();
            tokio::pin!(notified);
            // Registered before the flag is read, so a request in between is not missed.
            notified.as_mut().enable();
            if self.is_requested() {
                return;
            }
            notified.await;
        }
    }
}

/// Why a [`Pacer`] could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PacingError {
    /// The runtime or the signal streams could not be set up.
    #[error("starting the tokio runtime or its signal handling: {0}")]
    Io(#[from] std::io::Error),
}

/// The signal streams a service stops on: SIGINT, SIGTERM and SIGHUP.
#[derive(Debug)]
pub struct StopSignals([(tokio::signal::unix::Signal, &'static str); 3]);

impl StopSignals {
    /// Installs the three streams at once (so that a signal right after the start is not
    /// lost); call inside a tokio runtime.
    pub fn install() -> std::io::Result<Self> {
        use tokio::signal::unix::{signal, SignalKind};
        Ok(Self([
            (signal(SignalKind::interrupt())?, "SIGINT"),
            (signal(SignalKind::terminate())?, "SIGTERM"),
            (signal(SignalKind::hangup())?, "SIGHUP"),
        ]))
    }

    /// Waits for the first of the signals; its name.
    pub async fn first(self) -> &'static str {
        let [(mut int, a), (mut term, b), (mut hup, c)] = self.0;
        tokio::select! {
            _ = int.recv() => a,
            _ = term.recv() => b,
            _ = hup.recv() => c,
        }
    }
}

/// How [`Pacer::run_for`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ran<T> {
    /// The future ended with this output.
    Done(T),
    /// The time limit passed first.
    TimedOut,
    /// The stop was requested first.
    Stopped,
}

/// The tokio runtime a process's loops wait on, with the process's [`Stop`].
pub struct Pacer {
    runtime: tokio::runtime::Runtime,
    stop: Arc<Stop>,
}

impl std::fmt::Debug for Pacer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pacer")
            .field("stop", &self.stop)
            .finish_non_exhaustive()
    }
}

impl Pacer {
    /// A runtime of one worker thread (timers and signals need no more) for `stop`.
    pub fn new(stop: Arc<Stop>) -> Result<Self, PacingError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("tiltfuse-io")
            .enable_time()
            .enable_io()
            .build()?;
        Ok(Self { runtime, stop })
    }

    /// A pacer whose stop is also requested by SIGINT, SIGTERM or SIGHUP (the streams are
    /// installed before this returns, so a signal right after it is not lost).
    pub fn with_signals(stop: Arc<Stop>) -> Result<Self, PacingError> {
        let pacer = Self::new(stop)?;
        let signals = {
            let _guard = pacer.runtime.enter();
            StopSignals::install()?
        };
        let stop = pacer.stop.clone();
        pacer.runtime.spawn(async move {
            let name = signals.first().await;
            tracing::info!("{name}: stopping");
            stop.request();
        });
        Ok(pacer)
    }

    /// The stop this pacer ends its waits on.
    pub fn stop(&self) -> &Arc<Stop> {
        &self.stop
    }

    /// Whether the stop was requested.
    pub fn stopped(&self) -> bool {
        self.stop.is_requested()
    }

    /// Waits until `deadline` (at once if it has passed); false if the stop was requested
    /// before or during the wait. Call from a thread outside the runtime.
    pub fn sleep_until(&self, deadline: Instant) -> bool {
        if self.stop.is_requested() {
            return false;
        }
        if deadline <= Instant::now() {
            return true;
        }
        let stop = &self.stop;
        self.runtime.block_on(async {
            tokio::select! {
                biased;
                _ = stop.requested() => false,
                _ = tokio::time::sleep_until(deadline.into()) => true,
            }
        })
    }

    /// Waits for `duration`; false if the stop was requested before or during the wait.
    pub fn sleep(&self, duration: Duration) -> bool {
        self.sleep_until(Instant::now() + duration)
    }

    /// Runs `future` on the runtime until it ends or the stop is requested (`None`).
    pub fn run_until_stopped<F: std::future::Future>(&self, future: F) -> Option<F::Output> {
        let stop = &self.stop;
        self.runtime.block_on(async {
            tokio::select! {
                biased;
                _ = stop.requested() => None,
                out = future => Some(out),
            }
        })
    }

    /// Runs `future` on the runtime until it ends, `limit` passes, or the stop is requested.
    pub fn run_for<F: std::future::Future>(&self, limit: Duration, future: F) -> Ran<F::Output> {
        let stop = &self.stop;
        self.runtime.block_on(async {
            tokio::select! {
                biased;
                _ = stop.requested() => Ran::Stopped,
                out = future => Ran::Done(out),
                _ = tokio::time::sleep(limit) => Ran::TimedOut,
            }
        })
    }

    /// A handle to spawn tasks on the runtime.
    pub fn handle(&self) -> &tokio::runtime::Handle {
        self.runtime.handle()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wait ends at its deadline, not before, and within the timer's resolution after it.
    #[test]
    fn a_wait_ends_at_its_deadline() {
        let pacer = Pacer::new(Stop::new()).unwrap();
        let start = Instant::now();
        let deadline = start + Duration::from_millis(30);
        assert!(pacer.sleep_until(deadline));
        let now = Instant::now();
        assert!(now >= deadline, "woke {:?} early", deadline - now);
        // A deadline in the past returns at once.
        assert!(pacer.sleep_until(start));
        assert!(Instant::now() - now < Duration::from_secs(1));
    }

    /// A stop requested from another thread ends a long wait at once, and every later wait
    /// returns false without waiting.
    #[test]
    fn a_stop_ends_the_wait() {
        let stop = Stop::new();
        let pacer = Pacer::new(stop.clone()).unwrap();
        let s = stop.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            s.request();
        });
        let start = Instant::now();
        assert!(!pacer.sleep(Duration::from_secs(30)));
        assert!(start.elapsed() < Duration::from_secs(5));
        t.join().unwrap();
        assert!(pacer.stopped());
        let again = Instant::now();
        assert!(!pacer.sleep(Duration::from_secs(30)));
        assert!(again.elapsed() < Duration::from_secs(1));
        assert_eq!(pacer.run_until_stopped(async { 1 }), None);
    }

    /// SIGHUP sent to this process requests the stop (the handler replaces the default
    /// action, so the test process lives on).
    #[test]
    fn a_signal_requests_the_stop() {
        let stop = Stop::new();
        let pacer = Pacer::with_signals(stop.clone()).unwrap();
        let status = std::process::Command::new("kill")
            .args(["-HUP", &std::process::id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let start = Instant::now();
        assert!(
            !pacer.sleep(Duration::from_secs(30)),
            "the signal ends the wait"
        );
        assert!(start.elapsed() < Duration::from_secs(10));
        assert!(stop.is_requested());
    }

    /// A future that ends before the stop gives its output.
    #[test]
    fn a_future_runs_to_its_end() {
        let pacer = Pacer::new(Stop::new()).unwrap();
        let out = pacer.run_until_stopped(async {
            tokio::time::sleep(Duration::from_millis(5)).await;
            7
        });
        assert_eq!(out, Some(7));
        let ran = pacer.run_for(Duration::from_secs(30), async { 8 });
        assert_eq!(ran, Ran::Done(8));
        let ran = pacer.run_for(Duration::from_millis(10), std::future::pending::<()>());
        assert_eq!(ran, Ran::TimedOut);
        pacer.stop().request();
        let ran = pacer.run_for(Duration::from_secs(30), std::future::pending::<()>());
        assert_eq!(ran, Ran::Stopped);
    }
}
