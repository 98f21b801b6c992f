//! The run followed while it goes: one loop over the plant's truth link, the bench's bus
//! member and the children ([`Follow::until_plant_ends`]) until the plant closes its truth link,
//! then the frames still queued for the bench ([`Follow::read_queued`]).

use std::time::Duration;

use anyhow::{Context, bail};
use bench::judge::Judge;
use bench::record::McapSink;
use bench::sink::Sink;
use plant_sim::Truth;
use plant_sim::device::link::{HubReport, Record, Report, Timing};
use plant_sim::device::{DeviceEvent, DeviceStats};
use protocols::time::SimTime;
use transport::CanBus;

use super::Setup;
use super::links::{Links, TruthLink};
use super::observe::{BusView, JudgeFeed, Monitor, read_to_end};
use super::procs::{Procs, wait_child, wait_gateway};
use super::records::topics;

/// What the bench holds while it follows a run, and what it gathers.
pub(super) struct Follow {
    /// The bench's bus member. Dropped (its connection closed) when the bus ends for it: a hub
    /// that ends in order waits for every member to have read to the end and closed.
    pub(super) monitor: Option<Monitor>,
    /// The bench's member as the hosting plant names it in its end report.
    pub(super) bench_peer: Option<String>,
    link: TruthLink,
    pub(super) judge: JudgeFeed,
    pub(super) view: BusView,
    device_ch: logbook::Channel,
    /// Ground truth at the recording rate.
    pub(super) truth: Vec<Truth>,
    /// Fail-safe events.
    pub(super) device_events: Vec<DeviceEvent>,
    /// Steps the truth link carried.
    pub(super) steps: u64,
    /// The plant's end record: its counts, its wall-clock figures, the state at the end.
    pub(super) end: Option<(DeviceStats, Timing, Truth)>,
    /// The bus the plant hosted, as its end record counts it.
    pub(super) hosted_bus: Option<HubReport>,
    bus_open: bool,
    board_alive: bool,
    /// The gateway has not exited.
    pub(super) gateway_alive: bool,
    /// It exited by itself during the run, at this plant time.
    pub(super) gateway_died_at: Option<SimTime>,
}

impl Follow {
    /// The bench's member `monitor` and the plant's truth `link`, with the run's processes
    /// started.
    pub(super) fn new(
        setup: &Setup,
        sink: &mut McapSink,
        monitor: Monitor,
        link: TruthLink,
        procs: &Procs,
    ) -> anyhow::Result<Follow> {
        let bench_peer = match &monitor {
            Monitor::Bus(CanBus::Socketcand(m)) => m.local_addr().map(|a| a.to_string()),
            _ => None,
        };
        let judge = JudgeFeed::new(Judge::new(&setup.file));
        let view = BusView::new(&setup.file, sink)?;
        let device_ch =
            sink.channel::<DeviceEvent>(topics::DEVICE_EVENTS, "salvage.DeviceEvent")?;
        Ok(Follow {
            monitor: Some(monitor),
            bench_peer,
            link,
            judge,
            view,
            device_ch,
            truth: Vec::new(),
            device_events: Vec::new(),
            steps: 0,
            end: None,
            hosted_bus: None,
            bus_open: true,
            board_alive: procs.board.is_some(),
            gateway_alive: procs.gateway.is_some(),
            gateway_died_at: None,
        })
    }

    /// Reads the truth link and the bus, and watches the board and the gateway, until the plant
    /// closes the truth link.
    pub(super) async fn until_plant_ends(
        &mut self,
        procs: &mut Procs,
        sink: &mut McapSink,
    ) -> anyhow::Result<()> {
        let mut link_open = true;
        while link_open {
            tokio::select! {
                // A gateway that dies mid-run takes the surface view with it, not the run: the
                // plant and the board go on and the run is judged; the end says so.
                st = wait_gateway(&mut procs.gateway), if self.gateway_alive => {
                    self.gateway_alive = false;
                    let st = st?;
                    self.gateway_died_at = Some(self.view.time());
                    eprintln!(
                        "warning: the gateway exited during the run at {} ({st}): its Zenoh and MCAP, and the board's MAVLink the judge reads through it, end there; its output: {}",
                        self.view.time(),
                        procs.gateway.as_ref().map(|g| g.log.display().to_string()).unwrap_or_default()
                    );
                }
                // A virtual board that dies mid-run would leave the plant waiting out its
                // per-step timeout for every remaining step: end the run instead.
                // (It exits 0 by itself only after the plant's Stopping heartbeat.)
                st = wait_child(&mut procs.board), if self.board_alive => {
                    self.board_alive = false;
                    let st = st?;
                    if !st.success() && self.end.is_none() {
                        procs.plant.kill().await.ok();
                        bail!(
                            "the virtual controller board failed at {} ({st}) before the run ended",
                            self.view.time()
                        );
                    }
                }
                n = self.link.read() => {
                    let n = n.context("reading the truth link")?;
                    if n == 0 {
                        link_open = false;
                    }
                    self.on_truth_records(sink)?;
                }
                f = Monitor::recv_opt(&self.monitor), if self.bus_open => match f {
                    Ok(f) => {
                        // A hub the bench hosts (real time) forwards to the plant and the board on
                        // this thread too: let it go first, so logging stays off their path. A
                        // member of another bus has nothing to let go first, and each yield costs
                        // the runtime a turn of its I/O driver (an epoll_wait per frame).
                        if matches!(self.monitor, Some(Monitor::Local(_))) {
                            tokio::task::yield_now().await;
                        }
                        self.view.on_frame(&f, &mut self.judge, sink);
                        self.judge.release(false);
                    }
                    Err(_) => {
                        self.bus_open = false;
                        self.monitor = None;
                    }
                },
            }
        }
        Ok(())
    }

    /// Takes every whole record the truth link has brought.
    fn on_truth_records(&mut self, sink: &mut McapSink) -> anyhow::Result<()> {
        while let Some(rec) = self.link.decoder.next_record()? {
            match rec {
                Record::Step(t, x) => {
                    self.steps += 1;
                    self.judge.step(t, x);
                }
                Record::Report(r) => match *r {
                    Report::Hello { .. } => {}
                    Report::Truth(t) => {
                        self.truth.push(t);
                        sink.truth(&t);
                    }
                    Report::Event(e) => {
                        sink.plant_event(&e);
                        self.judge.plant_event(e);
                    }
                    Report::Device(e) => {
                        sink.write(self.device_ch, e.time, &e);
                        let (level, msg) = e.kind.describe();
                        sink.log_line(e.time, level, "plant", msg);
                        self.device_events.push(e);
                    }
                    Report::End {
                        stats,
                        timing,
                        truth: last,
                        bus,
                    } => {
                        self.end = Some((stats, timing, last));
                        self.hosted_bus = bus;
                    }
                    Report::Bus { .. } => {}
                },
            }
        }
        self.judge.release(false);
        Ok(())
    }

    /// Reads the frames still queued for the bench (the last commands and the plant's stop). A
    /// bus the plant hosts ends in order before the plant's end record, so it is read to its
    /// end; one the bench hosts is closed later, once the board has stopped; another bus
    /// (kernel vcan, a real one) has no end to wait for: it is read until it has been quiet a
    /// moment.
    pub(super) async fn read_queued(&mut self, links: &Links, sink: &mut McapSink) {
        if links.plant_hosts {
            read_to_end(&mut self.monitor, &mut self.view, &mut self.judge, sink).await;
        } else if links.hub.is_none()
            && let Some(m) = &self.monitor
        {
            while let Ok(Ok(f)) = tokio::time::timeout(Duration::from_millis(50), m.recv()).await {
                self.view.on_frame(&f, &mut self.judge, sink);
            }
        }
    }
}
