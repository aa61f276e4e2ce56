//! Tests of the run loop's failure handling.

use super::*;

/// Poisons `m` by panicking on another thread while holding it.
fn poison<T: Send>(m: &Mutex<T>) {
    std::thread::scope(|s| {
        let _ = s
            .spawn(|| {
                let _held = m.lock();
                panic!("poisoning the lock on purpose");
            })
            .join();
    });
    assert!(m.is_poisoned());
}

/// Issue 13: a poisoned pose lock read as "no pose" for ever; it is recovered, logged and
/// counted, and the lock works again.
#[test]
fn a_poisoned_pose_lock_is_recovered_and_counted() {
    let poses = Mutex::new(vec![1, 2, 3]);
    poison(&poses);
    let recovered = AtomicU64::new(0);
    assert_eq!(*lock_recovering(&poses, "test", &recovered), vec![1, 2, 3]);
    assert_eq!(recovered.load(Ordering::Relaxed), 1);
    assert!(!poses.is_poisoned(), "the poison is cleared");
    lock_recovering(&poses, "test", &recovered).push(4);
    assert_eq!(
        recovered.load(Ordering::Relaxed),
        1,
        "a healthy lock is not counted"
    );
    assert_eq!(poses.lock().map(|p| p.len()).ok(), Some(4));
}

/// Issue 13: a grabber that panicked (holding the mailbox, or not) is an error, not "no
/// frame" for ever.
#[test]
fn a_dead_grabber_is_an_error_not_an_empty_mailbox() {
    let mut status = EdgeStatus::default();
    let mailbox = FrameSlot::default();
    mailbox.mailbox.lock().unwrap().grabbed = 5;
    assert!(next_frame(&mailbox, false, &mut status).unwrap().is_none());
    assert_eq!(status.frames_grabbed, 5);
    let err = next_frame(&mailbox, true, &mut status)
        .unwrap_err()
        .to_string();
    assert!(err.contains("grabber thread stopped"), "{err}");
    poison(&mailbox.mailbox);
    let err = next_frame(&mailbox, false, &mut status)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("panicked while holding the frame mailbox"),
        "{err}"
    );
}

/// Issue 14: the detector loop sleeps on the mailbox, not in a polling loop: a frame put by
/// the grabber wakes a wait that would otherwise last 30 s, and a waiting frame makes the
/// wait return at once.
#[test]
fn a_grabbed_frame_wakes_the_waiting_detector_loop() {
    let slot = Arc::new(FrameSlot::default());
    let grabber = {
        let slot = slot.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            slot.mailbox.lock().unwrap().frame = Some((opencv::core::Mat::default(), 7));
            slot.notify();
        })
    };
    let start = Instant::now();
    slot.wait(Duration::from_secs(30));
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );
    grabber.join().unwrap();
    let mut status = EdgeStatus::default();
    let again = Instant::now();
    slot.wait(Duration::from_secs(30));
    assert!(
        again.elapsed() < Duration::from_secs(1),
        "a waiting frame: no wait"
    );
    let frame = next_frame(&slot, false, &mut status).unwrap();
    assert_eq!(frame.map(|(_, t)| t), Some(7));
}
