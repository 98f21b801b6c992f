//! One link's write queue: what the hub has for a link, waiting for the link's
//! driver to write it.
//!
//! Two lanes. The gateway's own frames (commands) go in the urgent lane, ahead of everything
//! forwarded, each with a deadline: one the driver has not taken by then is dropped and counted,
//! never written late (after an outage the querier was already answered; a retry is a new
//! command). Forwarded traffic goes in a bounded lane that drops its oldest frame to make room.
//! Nothing here waits for room: a slow or dead link can never block the hub, nor through it
//! another link.
//!
//! The hub holds the [`QueueTx`], the driver the [`QueueRx`]; dropping the `QueueTx` ends the
//! queue (the driver's [`QueueRx::recv`] returns `None` once the queue is empty).

use protocols::mavlink::RawFrame;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::Notify;
use tokio::time::Instant;

/// Room in the urgent lane: the gateway's own frames waiting at once on one link (at most one
/// attempt per pending command; a full lane means the link takes nothing).
pub const URGENT: usize = 16;

/// How many frames of a command reached the link's writer, shared between the hub (which
/// answers the querier) and the queues its attempts went to.
#[derive(Debug, Clone, Default)]
pub struct Taken(Arc<AtomicU32>);

impl Taken {
    /// Attempts the links' drivers took before their deadline.
    pub fn count(&self) -> u32 {
        self.0.load(Ordering::Relaxed)
    }
}

/// What the queue counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueCounts {
    /// Forwarded frames dropped, oldest first, because the lane was full.
    pub dropped: u64,
    /// The gateway's own frames dropped at their deadline, not taken by the driver.
    pub expired: u64,
}

/// The urgent lane was full: the frame was not queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the link's queue for the gateway's own frames is full ({URGENT} waiting)")]
pub struct UrgentFull;

struct Urgent {
    frame: RawFrame,
    deadline: Instant,
    taken: Taken,
}

struct Lanes {
    urgent: VecDeque<Urgent>,
    bulk: VecDeque<RawFrame>,
    capacity: usize,
    counts: QueueCounts,
    closed: bool,
}

struct Shared {
    lanes: Mutex<Lanes>,
    ready: Notify,
    on_expired: Box<dyn Fn() + Send + Sync>,
}

impl Shared {
    fn lanes(&self) -> std::sync::MutexGuard<'_, Lanes> {
        // A panic while holding the lock leaves the lanes consistent (each change is one call).
        self.lanes.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A queue for one link holding up to `capacity` forwarded frames (at least 1); `on_expired` is
/// called for each of the gateway's own frames dropped at its deadline (the driver's task calls
/// it: keep it short).
pub fn link_queue(
    capacity: usize,
    on_expired: impl Fn() + Send + Sync + 'static,
) -> (QueueTx, QueueRx) {
    let shared = Arc::new(Shared {
        lanes: Mutex::new(Lanes {
            urgent: VecDeque::new(),
            bulk: VecDeque::new(),
            capacity: capacity.max(1),
            counts: QueueCounts::default(),
            closed: false,
        }),
        ready: Notify::new(),
        on_expired: Box::new(on_expired),
    });
    (
        QueueTx {
            shared: shared.clone(),
        },
        QueueRx { shared },
    )
}

/// The hub's end of a link's queue.
pub struct QueueTx {
    shared: Arc<Shared>,
}

impl QueueTx {
    /// Queues a forwarded frame. When the lane is full its oldest frame is dropped to make
    /// room (counted); returns whether one was.
    pub fn push(&self, frame: RawFrame) -> bool {
        let dropped = {
            let mut l = self.shared.lanes();
            let dropped = l.bulk.len() >= l.capacity;
            if dropped {
                l.bulk.pop_front();
                l.counts.dropped += 1;
            }
            l.bulk.push_back(frame);
            dropped
        };
        self.shared.ready.notify_one();
        dropped
    }

    /// Queues one of the gateway's own frames ahead of all forwarded traffic, to be taken by
    /// the driver before `deadline` or never; `taken` counts it when it is.
    pub fn push_urgent(
        &self,
        frame: RawFrame,
        deadline: Instant,
        taken: &Taken,
    ) -> Result<(), UrgentFull> {
        {
            let mut l = self.shared.lanes();
            if l.urgent.len() >= URGENT {
                return Err(UrgentFull);
            }
            l.urgent.push_back(Urgent {
                frame,
                deadline,
                taken: taken.clone(),
            });
        }
        self.shared.ready.notify_one();
        Ok(())
    }

    /// What the queue counted so far.
    pub fn counts(&self) -> QueueCounts {
        self.shared.lanes().counts
    }
}

impl Drop for QueueTx {
    fn drop(&mut self) {
        self.shared.lanes().closed = true;
        self.shared.ready.notify_one();
    }
}

/// The driver's end of a link's queue.
pub struct QueueRx {
    shared: Arc<Shared>,
}

impl QueueRx {
    /// The next frame to write: the gateway's own first (those past their deadline dropped),
    /// then forwarded ones in order. `None` once the hub let go of the queue and it is empty.
    /// Cancel-safe: a frame is only taken when this returns it.
    pub async fn recv(&mut self) -> Option<RawFrame> {
        loop {
            if let Some(f) = self.try_recv() {
                return Some(f);
            }
            if self.shared.lanes().closed {
                return None;
            }
            // One consumer: a push between the check and here leaves a permit, so no wake-up
            // is lost.
            self.shared.ready.notified().await;
        }
    }

    /// The next frame if one waits (see [`QueueRx::recv`]).
    pub fn try_recv(&mut self) -> Option<RawFrame> {
        let now = Instant::now();
        let mut expired = 0;
        let got = {
            let mut l = self.shared.lanes();
            let mut got = None;
            while let Some(u) = l.urgent.pop_front() {
                if u.deadline <= now {
                    l.counts.expired += 1;
                    expired += 1;
                    continue;
                }
                u.taken.0.fetch_add(1, Ordering::Relaxed);
                got = Some(u.frame);
                break;
            }
            got.or_else(|| l.bulk.pop_front())
        };
        for _ in 0..expired {
            (self.shared.on_expired)();
        }
        got
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::{Header, Version};
    use std::sync::atomic::AtomicU64;
    use std::time::Duration;

    fn frame(seq: u8) -> RawFrame {
        let h = Header {
            seq,
            sysid: 1,
            compid: 1,
        };
        RawFrame::build(Version::V2, h, 0, &[0; 9], 50).expect("a heartbeat-sized frame encodes")
    }

    fn seq(f: &RawFrame) -> u8 {
        f.as_frame().header().seq
    }

    #[tokio::test]
    async fn the_gateways_own_frames_go_before_forwarded_traffic() {
        let (tx, mut rx) = link_queue(8, || {});
        let taken = Taken::default();
        tx.push(frame(1));
        tx.push(frame(2));
        tx.push_urgent(frame(100), Instant::now() + Duration::from_secs(60), &taken)
            .unwrap();
        assert_eq!(rx.recv().await.as_ref().map(seq), Some(100));
        assert_eq!(taken.count(), 1);
        assert_eq!(rx.recv().await.as_ref().map(seq), Some(1));
        assert_eq!(rx.recv().await.as_ref().map(seq), Some(2));
    }

    #[tokio::test]
    async fn a_full_lane_drops_its_oldest_frame_and_counts_it() {
        let (tx, mut rx) = link_queue(3, || {});
        let dropped: Vec<bool> = (0..5).map(|i| tx.push(frame(i))).collect();
        assert_eq!(dropped, [false, false, false, true, true]);
        assert_eq!(tx.counts().dropped, 2);
        let mut got = Vec::new();
        while let Some(f) = rx.try_recv() {
            got.push(seq(&f));
        }
        assert_eq!(got, [2, 3, 4], "the newest frames are kept, in order");
    }

    #[tokio::test]
    async fn a_command_not_taken_by_its_deadline_is_never_written() {
        let expired = Arc::new(AtomicU64::new(0));
        let e = expired.clone();
        let (tx, mut rx) = link_queue(8, move || {
            e.fetch_add(1, Ordering::Relaxed);
        });
        let taken = Taken::default();
        let deadline = Instant::now() + Duration::from_millis(20);
        tx.push_urgent(frame(100), deadline, &taken).unwrap();
        tx.push(frame(1));
        // The link is down past the deadline; then its driver reads again.
        tokio::time::sleep_until(deadline).await;
        assert_eq!(rx.recv().await.as_ref().map(seq), Some(1));
        assert_eq!(rx.try_recv().as_ref().map(seq), None);
        assert_eq!(taken.count(), 0);
        assert_eq!(tx.counts().expired, 1);
        assert_eq!(expired.load(Ordering::Relaxed), 1);
    }

    #[tokio::test]
    async fn the_urgent_lane_refuses_rather_than_waits() {
        let (tx, _rx) = link_queue(8, || {});
        let taken = Taken::default();
        let later = Instant::now() + Duration::from_secs(60);
        for i in 0..URGENT {
            tx.push_urgent(frame(i as u8), later, &taken).unwrap();
        }
        assert_eq!(tx.push_urgent(frame(0), later, &taken), Err(UrgentFull));
    }

    #[tokio::test]
    async fn the_driver_sees_the_end_once_the_hub_lets_go_and_the_queue_is_empty() {
        let (tx, mut rx) = link_queue(8, || {});
        tx.push(frame(7));
        drop(tx);
        assert_eq!(rx.recv().await.as_ref().map(seq), Some(7));
        assert!(rx.recv().await.is_none());
    }

    #[tokio::test]
    async fn a_waiting_driver_wakes_for_a_frame_pushed_later() {
        let (tx, mut rx) = link_queue(8, || {});
        let reader = tokio::spawn(async move { rx.recv().await.map(|f| seq(&f)) });
        tokio::task::yield_now().await;
        tx.push(frame(9));
        assert_eq!(reader.await.unwrap(), Some(9));
    }
}
