//! A latest-value slot: a producer overwrites, a consumer waits for a value newer than the
//! last it saw and takes the newest, dropping any older ones (counted).

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::sync::lock;

/// The newest value a producer has put, for a consumer that only ever wants the newest.
pub struct LatestSlot<T> {
    state: Mutex<SlotState<T>>,
    changed: Condvar,
}

struct SlotState<T> {
    value: Option<T>,
    /// Values put so far; a consumer asks for one newer than the last it saw.
    sequence: u64,
    /// Values overwritten before anyone took them.
    overwritten: u64,
    /// Set when the producer has stopped for good.
    ended: Option<String>,
    /// Why the producer's latest frame was not put (cleared by the next one put).
    skipped: Option<String>,
    taken: bool,
}

impl<T: Clone> Default for LatestSlot<T> {
    fn default() -> Self {
        LatestSlot {
            state: Mutex::new(SlotState {
                value: None,
                sequence: 0,
                overwritten: 0,
                ended: None,
                skipped: None,
                taken: true,
            }),
            changed: Condvar::new(),
        }
    }
}

/// What a consumer got from a slot.
#[derive(Debug, Clone, PartialEq)]
pub enum Latest<T> {
    /// A value newer than the one asked past, with its sequence number.
    New(u64, T),
    /// Nothing newer within the timeout.
    Stale,
    /// The producer has stopped, and why.
    Ended(String),
}

impl<T: Clone> LatestSlot<T> {
    pub fn put(&self, value: T) {
        let mut s = lock(&self.state);
        if !s.taken {
            s.overwritten += 1;
        }
        s.value = Some(value);
        s.sequence += 1;
        s.taken = false;
        s.skipped = None;
        self.changed.notify_all();
    }

    /// The producer dropped a value, and why (shown until it puts one).
    pub fn skip(&self, why: String) {
        lock(&self.state).skipped = Some(why);
    }

    /// Why the producer's latest value was dropped, if it was.
    pub fn skipped(&self) -> Option<String> {
        lock(&self.state).skipped.clone()
    }

    pub fn end(&self, why: String) {
        lock(&self.state).ended = Some(why);
        self.changed.notify_all();
    }

    /// The newest value with a sequence number above `after`, waiting up to `timeout`.
    pub fn newer_than(&self, after: u64, timeout: Duration) -> Latest<T> {
        let deadline = Instant::now() + timeout;
        let mut s = lock(&self.state);
        loop {
            if s.sequence > after
                && let Some(v) = s.value.clone()
            {
                s.taken = true;
                return Latest::New(s.sequence, v);
            }
            if let Some(why) = &s.ended {
                return Latest::Ended(why.clone());
            }
            let now = Instant::now();
            if now >= deadline {
                return Latest::Stale;
            }
            s = self
                .changed
                .wait_timeout(s, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }

    /// Values overwritten before they were taken.
    pub fn overwritten(&self) -> u64 {
        lock(&self.state).overwritten
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;

    #[test]
    fn a_slow_consumer_always_gets_the_newest_value() {
        let slot = Arc::new(LatestSlot::default());
        let producer = {
            let slot = slot.clone();
            std::thread::spawn(move || {
                for i in 1..=2000u64 {
                    slot.put(i);
                    if i % 100 == 0 {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                }
                slot.end("done".into());
            })
        };
        let (mut seen, mut last) = (0, 0);
        let mut takes = 0;
        loop {
            match slot.newer_than(seen, Duration::from_secs(5)) {
                Latest::New(sequence, value) => {
                    assert!(sequence > seen && value > last, "newer each time");
                    assert_eq!(sequence, value, "the newest at the time");
                    (seen, last) = (sequence, value);
                    takes += 1;
                    std::thread::sleep(Duration::from_millis(3));
                }
                Latest::Ended(why) => {
                    assert_eq!(why, "done");
                    break;
                }
                Latest::Stale => panic!("stale while producing"),
            }
        }
        producer.join().unwrap();
        assert_eq!(last, 2000, "the last value is never lost");
        assert!(takes < 2000 && slot.overwritten() > 0);
        assert_eq!(slot.overwritten() + takes, 2000);
    }
}
