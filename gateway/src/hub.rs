//! The MAVLink hub: one tokio task owning the sans-IO [`Router`], each link's [`LinkSigning`],
//! the [`Commander`] and the gateway's own [`Sequence`]. Link drivers (the board's serial
//! port, forwarding endpoints, Zenoh `mavlink/in`) send it what they receive; it answers by
//! writing frames to the links' writer queues.
//!
//! Every received frame was admitted by its link's [`crate::trust::Gate`] in the driver, before
//! anything else saw it (a refused frame never reaches the hub); it comes with its
//! [`Origin`]. The hub gives it to [`Router::route`], then to [`LinkSigning::forward`] per
//! destination; a frame for the gateway itself ([`crate::route::Route::local`]) goes to
//! [`Commander::on_frame`] only when it is the board's own word ([`Origin::board`]: from the
//! board's link, authenticated where that link signs). The commander's frames are routed from
//! the gateway's own link (to the links where the board was seen) and signed with
//! [`LinkSigning::own`]. The hub's [`LinkSigning`]s only sign and forward; the gates check.
//!
//! The hub never waits on a link: each link's writer is a [`crate::queue`] (the gateway's own
//! frames first, each with its attempt's deadline; forwarded traffic bounded, oldest dropped),
//! so a slow or dead link cannot stop routing, Zenoh or the recording, nor delay a command.

use crate::cancel::Cancel;
use crate::command::{Commander, Event, Outcome, SalvageCommand, Sequence, Ticket};
use crate::health::Health;
use crate::queue::{QueueRx, QueueTx, Taken};
use crate::route::{LinkFilters, LinkId, Router};
use crate::signing::LinkSigning;
use crate::trust::Origin;
use protocols::mavlink::RawFrame;
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};

/// What a link driver or the Zenoh side tells the hub.
// Frames, the hot path, stay inline (no allocation per frame); the rare variants are small.
#[allow(clippy::large_enum_variant)]
pub enum ToHub {
    /// A frame received on a link, admitted by the link's gate.
    Frame(LinkId, RawFrame, Origin),
    /// A salvage command to send to the board; the answer comes back on the channel.
    Command(SalvageCommand, oneshot::Sender<Result<Outcome, String>>),
    /// A link that came up while running (a client accepted by a TCP server endpoint): the
    /// hub adds it to the router and answers with its id and write queue.
    AddLink(
        Box<NewLink>,
        oneshot::Sender<Result<(LinkId, QueueRx), String>>,
    ),
    /// A link that went away (its client disconnected): nothing is routed to it any more.
    RemoveLink(LinkId),
}

/// A link added while the hub runs ([`ToHub::AddLink`]).
pub struct NewLink {
    /// Its name in the router (unique: e.g. the endpoint's name and the peer address).
    pub router_name: String,
    /// The health entry its counts go to (several links may share one: the endpoint's).
    pub health_name: String,
    /// Its kind in the health status.
    pub kind: &'static str,
    /// Routing filters.
    pub filters: LinkFilters,
    /// Signing of what is written to it (the gateway's frames signed, peers' forwarded).
    pub signing: LinkSigning,
    /// Whether its commands may reach the board (`[command] commands_from`).
    pub may_command: bool,
}

/// A link as the hub sees it.
struct HubLink {
    id: LinkId,
    name: String,
    kind: &'static str,
    signing: LinkSigning,
    /// The driver's write queue; `None` for links nothing is written to.
    writer: Option<QueueTx>,
    /// Whether messages acting on the board from this link are routed to it.
    may_command: bool,
}

/// Builds the hub before the drivers start.
pub struct HubBuilder {
    router: Router,
    links: Vec<HubLink>,
    own: LinkId,
    tx: mpsc::Sender<ToHub>,
    rx: mpsc::Receiver<ToHub>,
    board: Option<u8>,
    health: Health,
}

/// Capacity of each link's write queue for forwarded frames (the oldest is dropped beyond it).
pub const WRITE_QUEUE: usize = 4096;

/// Capacity of the channel drivers send to the hub.
const TO_HUB: usize = 4096;

/// A link's write queue, its expired commands counted in its health entry.
fn queue_for(health: &Health, name: &str, kind: &'static str) -> (QueueTx, QueueRx) {
    let (health, name) = (health.clone(), name.to_owned());
    crate::queue::link_queue(WRITE_QUEUE, move || {
        health.link(&name, kind, |s| s.commands_unwritten += 1)
    })
}

/// A command waiting for its answer.
struct Waiting {
    reply: oneshot::Sender<Result<Outcome, String>>,
    /// Its attempts written to a link.
    taken: Taken,
    /// Whether any attempt had a link to go to.
    routed: bool,
}

impl Waiting {
    /// The answer: a timeout of a command none of whose attempts was written says so.
    fn answer(self, outcome: Outcome) {
        let outcome = match outcome {
            Outcome::Timeout { attempts } if self.taken.count() == 0 => Outcome::NotWritten {
                attempts,
                reason: if self.routed {
                    "the board's link took none of the attempts before its deadline (link down \
                     or blocked)"
                        .into()
                } else {
                    "no link has seen the board yet".into()
                },
            },
            o => o,
        };
        let _ = self.reply.send(Ok(outcome));
    }
}

impl HubBuilder {
    /// A hub whose commands go out as `sysid`/`compid`, counting into `health`.
    pub fn new(sysid: u8, compid: u8, health: Health) -> HubBuilder {
        let mut router = Router::new();
        router.add_local(sysid, compid);
        let own = router
            .add_link("gateway", LinkFilters::default())
            .expect("default filters are valid");
        let (tx, rx) = mpsc::channel(TO_HUB);
        HubBuilder {
            router,
            links: Vec::new(),
            own,
            tx,
            rx,
            board: None,
            health,
        }
    }

    /// Guards the board of system id `sysid`: messages acting on it
    /// ([`crate::trust::acts_on_the_vehicle`]) from links not allowed to command
    /// ([`HubBuilder::allow_commands`]) are not routed, and counted (`commands_denied`).
    pub fn guard_board(&mut self, sysid: u8) {
        self.board = Some(sysid);
    }

    /// Lets link `id`'s commands reach the board.
    pub fn allow_commands(&mut self, id: LinkId) {
        if let Some(l) = self.links.iter_mut().find(|l| l.id == id) {
            l.may_command = true;
        }
    }

    /// The channel drivers send to.
    pub fn sender(&self) -> mpsc::Sender<ToHub> {
        self.tx.clone()
    }

    /// Adds a link; with `writable`, the receiver its driver writes from.
    pub fn add_link(
        &mut self,
        name: &str,
        kind: &'static str,
        filters: LinkFilters,
        signing: LinkSigning,
        writable: bool,
    ) -> Result<(LinkId, Option<QueueRx>), crate::route::FilterError> {
        let id = self.router.add_link(name, filters)?;
        let (writer, rx) = if writable {
            let (t, r) = queue_for(&self.health, name, kind);
            (Some(t), Some(r))
        } else {
            (None, None)
        };
        self.links.push(HubLink {
            id,
            name: name.to_owned(),
            kind,
            signing,
            writer,
            may_command: false,
        });
        Ok((id, rx))
    }

    /// Runs the hub until cancelled.
    pub async fn run(self, mut commander: Commander, mut cancel: Cancel) {
        let HubBuilder {
            mut router,
            mut links,
            own,
            tx,
            mut rx,
            board,
            health,
        } = self;
        drop(tx);
        let started = Instant::now();
        let mono_ns = move || u64::try_from(started.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let window = commander.attempt_window();
        let mut seq = Sequence::default();
        let mut waiting: HashMap<Ticket, Waiting> = HashMap::new();
        for l in &links {
            let signed = l.signing.is_signed();
            health.link(&l.name, l.kind, |s| {
                if signed {
                    s.signing = Some(Default::default());
                }
            });
        }

        // Queues one of the gateway's own frames (an attempt of a command) for wherever the
        // router sends it, to be written within `window` or never; whether it had anywhere to go.
        fn send_own(
            router: &mut Router,
            links: &mut [HubLink],
            own: LinkId,
            frame: RawFrame,
            window: Duration,
            taken: &Taken,
            health: &Health,
        ) -> bool {
            let dests: Vec<LinkId> = router.route(own, frame.as_frame()).links.to_vec();
            let deadline = tokio::time::Instant::now() + window;
            let mut routed = false;
            for d in dests {
                let Some(l) = links.iter_mut().find(|l| l.id == d) else {
                    continue;
                };
                let Ok(signed) = l.signing.own(frame.clone(), crate::clock::now_ns() / 1000) else {
                    continue;
                };
                let Some(w) = &l.writer else { continue };
                routed = true;
                let queued = w.push_urgent(signed, deadline, taken).is_ok();
                let counts = l.signing.counts();
                let is_signed = l.signing.is_signed();
                health.link(&l.name, l.kind, |s| {
                    if queued {
                        s.forwarded += 1;
                    } else {
                        s.commands_unwritten += 1;
                    }
                    if is_signed {
                        s.signing.get_or_insert_default().set_outgoing(&counts);
                    }
                });
            }
            routed
        }

        loop {
            let deadline = commander.next_deadline();
            let sleep = async {
                match deadline {
                    Some(d) => {
                        let now = mono_ns();
                        tokio::time::sleep(Duration::from_nanos(d.saturating_sub(now))).await
                    }
                    None => std::future::pending().await,
                }
            };
            let msg = tokio::select! {
                m = rx.recv() => match m { Some(m) => m, None => return },
                _ = sleep => {
                    for e in commander.poll(mono_ns(), &mut seq) {
                        match e {
                            Event::Send(t, f) => {
                                let taken = waiting.get(&t).map(|w| w.taken.clone()).unwrap_or_default();
                                let routed = send_own(&mut router, &mut links, own, f, window, &taken, &health);
                                if let Some(w) = waiting.get_mut(&t) {
                                    w.routed |= routed;
                                }
                            }
                            Event::Done(t, o) => {
                                if let Some(w) = waiting.remove(&t) {
                                    w.answer(o);
                                }
                            }
                            Event::Progress(..) => {}
                        }
                    }
                    continue;
                }
                _ = cancel.cancelled() => return,
            };
            match msg {
                ToHub::Command(cmd, reply) => match commander.submit(cmd, mono_ns(), &mut seq) {
                    Ok((ticket, frame)) => {
                        let taken = Taken::default();
                        let routed =
                            send_own(&mut router, &mut links, own, frame, window, &taken, &health);
                        waiting.insert(
                            ticket,
                            Waiting {
                                reply,
                                taken,
                                routed,
                            },
                        );
                    }
                    Err(e) => {
                        let _ = reply.send(Err(e.to_string()));
                    }
                },
                ToHub::AddLink(new, reply) => {
                    let new = *new;
                    let answer = match router.add_link(new.router_name, new.filters) {
                        Ok(id) => {
                            let (t, r) = queue_for(&health, &new.health_name, new.kind);
                            if new.signing.is_signed() {
                                let counts = new.signing.counts();
                                health.link(&new.health_name, new.kind, |s| {
                                    s.signing.get_or_insert(counts);
                                });
                            }
                            links.push(HubLink {
                                id,
                                name: new.health_name,
                                kind: new.kind,
                                signing: new.signing,
                                writer: Some(t),
                                may_command: new.may_command,
                            });
                            Ok((id, r))
                        }
                        Err(e) => Err(e.to_string()),
                    };
                    if let Err(Ok((id, _))) = reply.send(answer) {
                        // Nobody waits for the link any more: take it away again.
                        router.remove_link(id);
                        links.retain(|l| l.id != id);
                    }
                }
                ToHub::RemoveLink(id) => {
                    router.remove_link(id);
                    links.retain(|l| l.id != id);
                }
                ToHub::Frame(from, frame, origin) => {
                    let Some(src) = links.iter().find(|l| l.id == from) else {
                        continue;
                    };
                    // Deny by default: what acts on the board comes only from links allowed
                    // to command (a target the dialects do not know counts as the board).
                    if let Some(b) = board
                        && !src.may_command
                        && crate::trust::acts_on_the_vehicle(frame.as_frame().msgid())
                        && crate::route::target_of(frame.as_frame())
                            .is_none_or(|(sys, _)| sys == b || sys == 0)
                    {
                        health.link(&src.name, src.kind, |s| s.commands_denied += 1);
                        continue;
                    }
                    let authenticated = origin.authenticated;
                    let route = router.route(from, frame.as_frame());
                    let local = route.local;
                    let dests: Vec<LinkId> = route.links.to_vec();
                    for d in dests {
                        if d == own {
                            continue;
                        }
                        let Some(l) = links.iter_mut().find(|l| l.id == d) else {
                            continue;
                        };
                        let Some(out) = l.signing.forward(frame.as_frame(), authenticated) else {
                            continue;
                        };
                        let Some(w) = &l.writer else { continue };
                        let dropped = w.push(out.to_owned());
                        let (is_signed, counts) = (l.signing.is_signed(), l.signing.counts());
                        health.link(&l.name, l.kind, |s| {
                            s.forwarded += 1;
                            if dropped {
                                s.forward_dropped += 1;
                            }
                            if is_signed {
                                s.signing.get_or_insert_default().set_outgoing(&counts);
                            }
                        });
                    }
                    // Only the board's own word completes a command (a spoofed ACK from
                    // another link never reaches the commander).
                    if local
                        && origin.board
                        && let Some(Event::Done(t, o)) =
                            commander.on_frame(frame.as_frame(), mono_ns())
                        && let Some(w) = waiting.remove(&t)
                    {
                        w.answer(o);
                    }
                }
            }
        }
    }
}
