//! The service's I/O on a tokio runtime: the Zenoh session, subscriber and publishers
//! (declared with the async API), the timers (status, snapshot, idleness, duration), the
//! signals and the live view's server. The filter keeps a thread of its own (the caller's, in
//! [`super::run`]), and the stateless checks of every sample one beside it ([`intake`]); the
//! filter thread blocks until a sample or a [`Control`] event arrives ([`Input`]), so nothing
//! sleeps to pace itself.
//!
//! The filter thread puts the track itself, right after the update. Zenoh's async put is the
//! same call (`IntoFuture` for a put is `std::future::ready(self.wait())`), and with
//! `CongestionControl::Drop` it never waits for the network; handing the track to a publisher
//! task instead would only add a thread wake to every track (in the demo it read p50 363 µs
//! against 341–366 µs without it: no gain to pay for).

use super::{Prepared, Received};
use crate::service::fusion::Intake;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::time::MissedTickBehavior;
use zenoh::sample::Sample;

/// Worker threads of the service's runtime: the timers, the signals and the live view's
/// sockets share it (Zenoh runs its own).
pub(super) const IO_THREADS: usize = 1;

/// Period of the idleness check for `--exit-when-idle`: each tick with no sample since the
/// previous one counts as at most this much idle time (see [`super::idle::IdleTime`]).
pub(super) const IDLE_TICK: Duration = Duration::from_millis(50);

/// What wakes the filter thread: it blocks on one queue of these.
// Moved once per sample, never stored: boxing the sample would cost an allocation per sample.
#[allow(clippy::large_enum_variant)]
pub(super) enum Input {
    /// A received sample, checked.
    Sample(Received),
    /// A [`Control`] event is waiting.
    Wake,
    /// The intake thread ended: the subscriber is gone.
    Closed,
}

/// How the tasks tell the filter thread something: the event goes on the control queue,
/// which the filter thread looks at before every sample, and a [`Input::Wake`] on its input
/// queue wakes it when it waits. A full input queue means that it is busy and sees the event
/// at its next sample, so the wake is then left out (never waited for).
#[derive(Clone)]
pub(super) struct Notify {
    pub control: flume::Sender<Control>,
    pub input: flume::Sender<Input>,
}

impl Notify {
    /// Sends `event`; false once the filter thread has ended.
    fn send(&self, event: Control) -> bool {
        if self.control.send(event).is_err() {
            return false;
        }
        !matches!(
            self.input.try_send(Input::Wake),
            Err(flume::TrySendError::Disconnected(_))
        )
    }
}

/// What the timers and the signals tell the filter thread.
#[derive(Debug)]
pub(super) enum Control {
    /// Publish the status (once a second).
    Status,
    /// Offer a snapshot to its writer (every `snapshot.every_s`).
    Snapshot,
    /// A tick of the idleness clock, at this instant.
    IdleTick(Instant),
    /// Stop: a signal (its name) or the configured duration ran out.
    Stop(&'static str),
}

/// The intake thread: runs the stateless checks (signature, decoding: [`Intake`]) of every
/// sample in arrival order, beside the filter thread, and queues it for the filter thread.
/// Zenoh's receive threads only stamp the arrival (the fusion center's clock) and queue the
/// sample in `raw` ([`stamp`]). A full queue to the filter thread holds this thread; a full
/// `raw` does not hold Zenoh's receive thread: [`stamp`] sheds its oldest sample, counted.
/// The checks are CPU work, so they run on a thread, not on the runtime's workers
/// (as a tokio task, the demo's arrival → track p50 read 341–366 µs against 309–319 µs with
/// this thread: a task wake per sample).
pub(super) fn intake(raw: flume::Receiver<Raw>, intake: Arc<Intake>, queue: flume::Sender<Input>) {
    for (arrival, arrived, key, payload) in raw.iter() {
        let prepared: Prepared = intake.prepare(&key, &payload);
        let received = Received {
            arrival,
            arrived,
            key,
            payload,
            prepared,
        };
        if queue.send(Input::Sample(received)).is_err() {
            return; // the filter thread has ended
        }
    }
    let _ = queue.send(Input::Closed);
}

/// A received sample as queued by [`stamp`]: arrival (ns, the fusion center's wall clock, as
/// recorded), arrival on the monotonic clock (for how long it waits: a clock step must not
/// shed a queue, or keep one), key, payload.
pub(super) type Raw = (i64, Instant, String, Vec<u8>);

/// The subscriber's callback, on Zenoh's receive thread: stamps the arrival, copies key and
/// payload out of Zenoh's receive buffer (a queued `Sample` would keep its buffer for as long
/// as it waits), counts the sample in `in_flight` (received, not yet taken by the filter
/// thread, which takes it off) and queues it for [`intake`]. It never blocks: with the queue
/// full (the fusion center is `RECEIVE_QUEUE` samples behind) the oldest waiting
/// sample is shed and counted in `shed` (as the filter thread sheds what waited longer than
/// `max_queue_wait_s`), so that a fusion center that falls behind loses its stalest input,
/// logged and counted, instead of holding up Zenoh's receive path (and, with blocking
/// publishers, the senders' sessions).
pub(super) fn stamp(
    queue: (flume::Sender<Raw>, flume::Receiver<Raw>),
    in_flight: Arc<AtomicUsize>,
    shed: Arc<AtomicU64>,
) -> impl Fn(Sample) + Send + Sync + 'static {
    let (raw, oldest) = queue;
    move |sample| {
        let (arrival, arrived) = (super::now_ns(), Instant::now());
        in_flight.fetch_add(1, Ordering::SeqCst);
        let key = sample.key_expr().as_str().to_string();
        let payload = sample.payload().to_bytes().to_vec();
        let mut item = (arrival, arrived, key, payload);
        loop {
            match raw.try_send(item) {
                Ok(()) => return,
                // Not while this callback holds a receiver; kept for completeness.
                Err(flume::TrySendError::Disconnected(_)) => return,
                Err(flume::TrySendError::Full(back)) => {
                    item = back;
                    // The intake thread may have taken it meanwhile: then there is room.
                    if let Ok((_, _, key, _)) = oldest.try_recv() {
                        in_flight.fetch_sub(1, Ordering::SeqCst);
                        count_shed(&shed, &key, "the receive queue is full");
                    }
                }
            }
        }
    }
}

/// Counts a shed sample; logs the 1st, 2nd, 4th, 8th, … (a fusion center that falls behind
/// sheds thousands a second: every one logged would slow it further).
pub(super) fn count_shed(shed: &AtomicU64, key: &str, why: &str) {
    let n = shed.fetch_add(1, Ordering::SeqCst) + 1;
    if n.is_power_of_two() {
        tracing::warn!(shed = n, key, "shedding received samples: {why}");
    }
}

/// Sends `event` to the filter thread every `period` (the first after one period) until the
/// filter thread has ended. A tick missed while the process was stopped is not made up.
pub(super) async fn every(period: Duration, notify: Notify, event: impl Fn(Instant) -> Control) {
    let mut interval = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    interval.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        let t = interval.tick().await;
        if !notify.send(event(t.into_std())) {
            break;
        }
    }
}

/// Tells the filter thread to stop after `duration`.
pub(super) async fn stop_after(duration: Duration, notify: Notify) {
    tokio::time::sleep(duration).await;
    notify.send(Control::Stop("duration"));
}

/// Waits for the first of the signals and tells the filter thread to stop.
pub(super) async fn stop_on_signal(signals: protocol::pacing::StopSignals, notify: Notify) {
    let name = signals.first().await;
    tracing::info!("{name}: stopping");
    notify.send(Control::Stop(name));
}

#[cfg(test)]
mod tests {
    use super::*;
    use zenoh::Wait;

    /// Issue 13 (overload): a full receive queue sheds its oldest samples, counted, and the
    /// callback does not block; what stays queued is the newest, in order, and `in_flight`
    /// counts only those. (A blocking send would hang this test's puts.)
    #[test]
    fn a_full_receive_queue_sheds_the_oldest_and_counts_them() {
        let session = protocol::transport::ZenohArgs::loopback(&[], &[])
            .open()
            .unwrap();
        let (tx, rx) = flume::bounded::<Raw>(2);
        let in_flight = Arc::new(AtomicUsize::new(0));
        let shed = Arc::new(AtomicU64::new(0));
        let _subscriber = session
            .declare_subscriber("shed/test/**")
            .callback(stamp((tx, rx.clone()), in_flight.clone(), shed.clone()))
            .wait()
            .unwrap();
        for k in 0..5u8 {
            session
                .put(format!("shed/test/{k}"), vec![k])
                .wait()
                .unwrap();
        }
        // Local delivery runs the callback within each put.
        let kept: Vec<(String, Vec<u8>)> = rx.try_iter().map(|(_, _, k, p)| (k, p)).collect();
        assert_eq!(
            kept,
            vec![
                ("shed/test/3".to_string(), vec![3]),
                ("shed/test/4".to_string(), vec![4])
            ]
        );
        assert_eq!(shed.load(Ordering::SeqCst), 3);
        assert_eq!(in_flight.load(Ordering::SeqCst), 2);
    }
}
