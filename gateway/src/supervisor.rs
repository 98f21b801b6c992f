//! One link's life, for every input driver: open the link, run a session on it until it ends,
//! report the link up and down in the health, wait transport's back-off ([`Retry`] with
//! [`Backoff`], the one back-off of the workspace) after a failure, open again; until
//! cancelled. A driver provides only its open and its session ([`Driver`]).

use crate::cancel::Cancel;
use crate::health::{Health, LinkStatus};
use transport::{Backoff, Retry};

/// How a session on an open link ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Ended {
    /// The link failed or closed (`why`, for the health): reopened after the back-off, which
    /// starts again from its shortest wait when `reset` (the session worked).
    Lost {
        /// The reason, the link's `last_error`.
        why: String,
        /// The session worked: the back-off starts again from its shortest wait.
        reset: bool,
    },
    /// Reopen at once, without waiting (the serial probe's next baud rate); the reason is the
    /// link's `last_error` meanwhile.
    Again(String),
}

/// An input driver: its link's name and kind in the health, its open and its session.
pub(crate) trait Driver {
    /// What an open gives (a port, a socket, a bus).
    type Link;
    /// The link's kind in the health (`mavlink_serial`, ...).
    const KIND: &'static str;

    /// The link's name in the health.
    fn name(&self) -> &str;

    /// Opens the link; the error as the health shows it.
    async fn open(&mut self) -> Result<Self::Link, String>;

    /// What an open sets in the health beyond `open` and `opens` (the serial baud rate).
    fn opened(&self, _status: &mut LinkStatus) {}

    /// Reads (and writes) the open link until it ends. Cancellation is the supervisor's: the
    /// session is dropped when the gateway is cancelled.
    async fn session(&mut self, link: Self::Link) -> Ended;
}

/// Runs `driver` until `cancel`: open, session, and after each failure (an open, a lost link)
/// the back-off's wait. The health has the link `open` while a session runs, `opens` counted,
/// and the last failure's reason in `last_error`.
pub(crate) async fn supervise<D: Driver>(driver: D, health: Health, cancel: Cancel) {
    supervise_with(Backoff::default(), driver, health, cancel).await
}

async fn supervise_with<D: Driver>(
    backoff: Backoff,
    mut driver: D,
    health: Health,
    mut cancel: Cancel,
) {
    let mut retry = Retry::new(backoff);
    loop {
        let opened = tokio::select! {
            o = driver.open() => o,
            _ = cancel.cancelled() => return,
        };
        let (why, wait) = match opened {
            Ok(link) => {
                health.link(driver.name(), D::KIND, |l| {
                    l.open = true;
                    l.opens += 1;
                    driver.opened(l);
                });
                let ended = tokio::select! {
                    e = driver.session(link) => e,
                    _ = cancel.cancelled() => return,
                };
                match ended {
                    Ended::Lost { why, reset } => {
                        if reset {
                            retry.succeeded();
                        }
                        (why, true)
                    }
                    Ended::Again(why) => (why, false),
                }
            }
            Err(why) => (why, true),
        };
        health.link(driver.name(), D::KIND, |l| {
            l.open = false;
            l.last_error = Some(why);
        });
        if wait && !wait_after_failure(&mut retry, &mut cancel).await {
            return;
        }
    }
}

/// Counts a failure in `retry` and waits its back-off; false when cancelled meanwhile. For the
/// retry loops that are not a link's (a listening socket, the Zenoh session).
pub(crate) async fn wait_after_failure(retry: &mut Retry, cancel: &mut Cancel) -> bool {
    let d = retry.failed();
    tokio::select! {
        _ = tokio::time::sleep(d) => true,
        _ = cancel.cancelled() => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// Fails to open `fail` times, then runs sessions that end as `ends` says, in turn.
    struct Scripted {
        fail: u32,
        ends: Vec<Ended>,
        log: Vec<(&'static str, tokio::time::Instant)>,
    }

    impl Driver for Scripted {
        type Link = ();
        const KIND: &'static str = "test";
        fn name(&self) -> &str {
            "l"
        }
        async fn open(&mut self) -> Result<(), String> {
            self.log.push(("open", tokio::time::Instant::now()));
            if self.fail > 0 {
                self.fail -= 1;
                return Err("refused".into());
            }
            Ok(())
        }
        fn opened(&self, l: &mut LinkStatus) {
            l.baud = Some(9600);
        }
        async fn session(&mut self, (): ()) -> Ended {
            match self.ends.pop() {
                Some(e) => e,
                None => std::future::pending().await,
            }
        }
    }

    // On tokio's paused clock: the waits are the back-off's to the nanosecond, whatever the
    // machine's load.
    #[tokio::test(start_paused = true)]
    async fn opens_reports_waits_the_back_off_and_stops_when_cancelled() {
        let health = Health::new("gw");
        let (_stop, rx) = tokio::sync::watch::channel(false);
        let mut d = Scripted {
            fail: 2,
            // Popped from the end: lost (no reset), again, lost (reset), then a session that
            // lasts.
            ends: vec![
                Ended::Lost {
                    why: "gone".into(),
                    reset: true,
                },
                Ended::Again("probe".into()),
                Ended::Lost {
                    why: "eof".into(),
                    reset: false,
                },
            ],
            log: Vec::new(),
        };
        let ms = Duration::from_millis;
        let backoff = Backoff {
            initial: ms(200),
            max: ms(10_000),
        };
        let run = supervise_with(backoff, &mut d, health.clone(), Cancel(rx));
        tokio::select! {
            _ = run => panic!("ended before it was cancelled"),
            _ = tokio::time::sleep(ms(2500)) => {}
        }
        let l = health.peek().links["l"].clone();
        assert!(l.open);
        assert_eq!(l.opens, 4);
        assert_eq!(l.baud, Some(9600));
        assert_eq!(l.last_error.as_deref(), Some("gone"));
        // Two failed opens (200, 400 ms), a lost session (800 ms), the probe's reopen at once,
        // a lost session after a reset (200 ms again, not 1600).
        let t: Vec<_> = d.log.iter().map(|(_, t)| *t).collect();
        assert_eq!(t.len(), 6, "{:?}", d.log);
        let gap = |i: usize| t[i + 1] - t[i];
        let gaps: Vec<_> = (0..5).map(gap).collect();
        assert_eq!(gaps, [ms(200), ms(400), ms(800), ms(0), ms(200)]);
        let mut d2 = Scripted {
            fail: u32::MAX,
            ends: Vec::new(),
            log: Vec::new(),
        };
        let (_, rx) = tokio::sync::watch::channel(true);
        // Cancelled: it ends (during its wait or before its open).
        supervise_with(backoff, &mut d2, health, Cancel(rx)).await;
        assert!(d2.log.len() <= 1);
    }

    impl<D: Driver> Driver for &mut D {
        type Link = D::Link;
        const KIND: &'static str = D::KIND;
        fn name(&self) -> &str {
            (**self).name()
        }
        async fn open(&mut self) -> Result<D::Link, String> {
            (**self).open().await
        }
        fn opened(&self, l: &mut LinkStatus) {
            (**self).opened(l)
        }
        async fn session(&mut self, link: D::Link) -> Ended {
            (**self).session(link).await
        }
    }
}
