//! A CAN bus that reopens its link when the link is lost.

use crate::address::CanAddress;
use crate::bus::CanBus;
use crate::error::TransportError;
use crate::interface::CanInterface;
use protocols::can::CanFrame;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::Mutex;

/// Delays between attempts to reopen: `initial`, doubling up to `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// First delay after a failed attempt.
    pub initial: Duration,
    /// Longest delay.
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff {
            initial: Duration::from_millis(50),
            max: Duration::from_secs(2),
        }
    }
}

impl Backoff {
    /// The wait after `failures` failed attempts in a row (0 and 1: `initial`), doubling up to
    /// `max`.
    pub fn delay(&self, failures: u32) -> Duration {
        let doublings = failures.saturating_sub(1).min(31);
        self.initial.saturating_mul(1 << doublings).min(self.max)
    }
}

/// Failed attempts in a row, counted against a [`Backoff`]: how long to wait before the next
/// one. Sans-IO (the caller sleeps); every retry loop of the workspace counts with it.
#[derive(Debug, Clone, Default)]
pub struct Retry {
    backoff: Backoff,
    failures: u32,
}

impl Retry {
    /// No failure yet.
    pub fn new(backoff: Backoff) -> Retry {
        Retry {
            backoff,
            failures: 0,
        }
    }

    /// An attempt failed: the wait before the next one.
    pub fn failed(&mut self) -> Duration {
        self.failures = self.failures.saturating_add(1);
        self.backoff.delay(self.failures)
    }

    /// An attempt succeeded: the next failure waits `initial` again.
    pub fn succeeded(&mut self) {
        self.failures = 0;
    }

    /// Failed attempts since the last success.
    pub fn failures(&self) -> u32 {
        self.failures
    }
}

/// A [`CanBus`] that opens its address lazily and reopens it, with [`Backoff`], whenever the
/// link is lost ([`TransportError::is_link_lost`]: a serial port unplugged, a TCP connection
/// closed) or cannot be opened yet (device absent, connection refused).
///
/// `send` and `recv` wait for the link to come back, indefinitely: bound them with
/// `tokio::time::timeout` where that matters. Frames sent while the link is down are not
/// queued; a `send` that failed because the link was lost is retried once on the new link. A
/// handshake refused by a socketcand server (an unknown bus) is returned, not retried.
#[derive(Debug)]
pub struct Reconnecting {
    address: CanAddress,
    backoff: Backoff,
    current: Mutex<Option<Arc<CanBus>>>,
    opens: AtomicU64,
}

fn retryable_open(e: &TransportError) -> bool {
    matches!(
        e,
        TransportError::SerialOpen { .. }
            | TransportError::SocketCanOpen { .. }
            | TransportError::Connect { .. }
            | TransportError::Timeout { .. }
            | TransportError::Io { .. }
    ) || e.is_link_lost()
}

impl Reconnecting {
    /// A reconnecting bus for `address`; nothing is opened until the first `send` or `recv`
    /// (or [`connect`](Reconnecting::connect)).
    pub fn new(address: CanAddress, backoff: Backoff) -> Self {
        Reconnecting {
            address,
            backoff,
            current: Mutex::new(None),
            opens: AtomicU64::new(0),
        }
    }

    /// Parses `address` and wraps it with the default backoff.
    pub fn from_address(address: &str) -> Result<Self, TransportError> {
        Ok(Self::new(address.parse()?, Backoff::default()))
    }

    /// The address it (re)opens.
    pub fn address(&self) -> &CanAddress {
        &self.address
    }

    /// How many times the link was opened (1 after the first open, 2 after one reconnect).
    pub fn opens(&self) -> u64 {
        self.opens.load(Ordering::Relaxed)
    }

    /// Opens the link now if it is not open, waiting with backoff until it is.
    pub async fn connect(&self) -> Result<(), TransportError> {
        self.link().await.map(|_| ())
    }

    async fn link(&self) -> Result<Arc<CanBus>, TransportError> {
        let mut current = self.current.lock().await;
        if let Some(bus) = &*current {
            return Ok(bus.clone());
        }
        let mut retry = Retry::new(self.backoff);
        loop {
            match CanBus::open_address(&self.address).await {
                Ok(bus) => {
                    let bus = Arc::new(bus);
                    *current = Some(bus.clone());
                    self.opens.fetch_add(1, Ordering::Relaxed);
                    return Ok(bus);
                }
                Err(e) if retryable_open(&e) => {
                    tokio::time::sleep(retry.failed()).await;
                }
                Err(e) => return Err(e),
            }
        }
    }

    async fn lost(&self, bus: &Arc<CanBus>) {
        let mut current = self.current.lock().await;
        if current.as_ref().is_some_and(|c| Arc::ptr_eq(c, bus)) {
            *current = None;
        }
    }
}

impl Reconnecting {
    /// Sends several frames in order, on the socketcand backend in one write (see
    /// [`CanBus::send_batch`]); retried once on a new link as [`send`](CanInterface::send) is
    /// (a batch cut by a lost link may then have reached the bus in part twice).
    pub async fn send_batch(&self, frames: &[CanFrame]) -> Result<(), TransportError> {
        self.sent_once_more(|bus| async move { bus.send_batch(frames).await })
            .await
    }

    /// Sends with `send` on the link, and once more on a new link if that one was lost (what
    /// the lost link had taken may then reach the bus twice); a second loss is the error.
    async fn sent_once_more<F, Fut>(&self, send: F) -> Result<(), TransportError>
    where
        F: Fn(Arc<CanBus>) -> Fut,
        Fut: Future<Output = Result<(), TransportError>>,
    {
        let mut retried = false;
        loop {
            let bus = self.link().await?;
            match send(bus.clone()).await {
                Err(e) if e.is_link_lost() => {
                    self.lost(&bus).await;
                    if retried {
                        return Err(e);
                    }
                    retried = true;
                }
                other => return other,
            }
        }
    }
}

impl CanInterface for Reconnecting {
    async fn send(&self, frame: &CanFrame) -> Result<(), TransportError> {
        self.sent_once_more(|bus| async move { bus.send(frame).await })
            .await
    }

    async fn recv(&self) -> Result<CanFrame, TransportError> {
        loop {
            let bus = self.link().await?;
            match bus.recv().await {
                Err(e) if e.is_link_lost() => self.lost(&bus).await,
                other => return other,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wait_doubles_from_initial_up_to_max_and_a_success_starts_over() {
        let mut r = Retry::new(Backoff {
            initial: Duration::from_millis(50),
            max: Duration::from_millis(300),
        });
        let waits: Vec<u128> = (0..5).map(|_| r.failed().as_millis()).collect();
        assert_eq!(waits, [50, 100, 200, 300, 300]);
        assert_eq!(r.failures(), 5);
        r.succeeded();
        assert_eq!(r.failed(), Duration::from_millis(50));
        assert_eq!(Backoff::default().delay(u32::MAX), Duration::from_secs(2));
    }
}
