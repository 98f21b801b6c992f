//! The end of a run, in the order a bus that ends in order needs ([`end`]): the plant's end, the
//! board stopped, a bus the bench hosts closed once every member has read it, the gateway
//! stopped only after that, the lines' tasks ended; then the run's last records and its
//! [`Outcome`] ([`outcome`]).

use std::time::Duration;

use anyhow::bail;
use bench::record::McapSink;
use bench::sink::Sink;
use plant_sim::Truth;
use plant_sim::device::DeviceStats;
use plant_sim::device::link::Timing;
use transport::VirtualBus;

use super::follow::Follow;
use super::gateway;
use super::links::Links;
use super::observe::{BUS_CLOSE, Monitor, read_to_end};
use super::procs::Procs;
use super::records::{NmeaCounts, TimingRecord, topics};
use super::{GatewayOutcome, Outcome, Setup};

/// What the end of a run leaves for its records.
pub(super) struct Ended {
    device: DeviceStats,
    timing: Timing,
    /// The state at the end.
    last: Truth,
    gateway: Option<GatewayOutcome>,
    nmea: NmeaCounts,
    mavlink_bytes: u64,
}

/// Ends the run once the plant has closed its truth link: the bus read to its end, the
/// processes stopped, the lines' tasks ended and counted.
pub(super) async fn end(
    setup: &Setup,
    links: &mut Links,
    mut procs: Procs,
    follow: &mut Follow,
    sink: &mut McapSink,
) -> anyhow::Result<Ended> {
    follow.read_queued(links, sink).await;
    let plant_status = procs.plant.wait().await?;
    let Some((device, timing, last)) = follow.end.take() else {
        bail!("plant-sim ended without its final record ({plant_status})");
    };
    if !plant_status.success() {
        bail!("plant-sim failed ({plant_status})");
    }
    if let Some(c) = procs.board.take() {
        stop_board(c).await?;
    }
    // The board has exited: its telemetry line ends once the relay or the reader has read it
    // (the gateway's drain below and the line's count wait for that end).
    links.taps.board_exited();
    // A bus the bench hosts ends now that the plant and the board are done: in order, so the
    // gateway has read every frame before it is stopped.
    if let Some(h) = links.hub.take() {
        close_bus(h, follow, sink).await;
    }
    let counts = &follow.view.counts;
    if counts.unclosed_members > 0 {
        eprintln!(
            "warning: {} member(s) of the bus had not read it to its end when it closed: what they logged may lack its last frames",
            counts.unclosed_members
        );
    }
    let gateway = match procs.gateway.as_mut() {
        Some(g) => Some(stop_gateway(setup, links, g, follow).await?),
        None => None,
    };
    if let Some(t) = links.taps.collect_task.take() {
        t.abort();
    }
    if let Some(b) = &follow.hosted_bus {
        let counts = &mut follow.view.counts;
        counts.dropped_total = b.dropped;
        counts.unclosed_members = b.unclosed as u64;
        counts.dropped_for_bench = b
            .members
            .iter()
            .filter(|x| Some(&x.peer) == follow.bench_peer.as_ref())
            .map(|x| x.dropped)
            .sum();
    }
    follow.monitor = None;
    let nmea = links.taps.end_nmea(device.nmea_bytes).await;
    let mavlink_bytes = links.taps.end_mavlink().await;
    Ok(Ended {
        device,
        timing,
        last,
        gateway,
        nmea,
        mavlink_bytes,
    })
}

/// The board stops on the plant's Stopping heartbeat; give it a moment, then end it.
async fn stop_board(mut c: tokio::process::Child) -> anyhow::Result<()> {
    match tokio::time::timeout(Duration::from_secs(5), c.wait()).await {
        Ok(st) => {
            let st = st?;
            if !st.success() {
                eprintln!("warning: the virtual controller board exited with {st}");
            }
        }
        Err(_) => {
            eprintln!("warning: the virtual controller board did not stop; ending it");
            c.kill().await.ok();
        }
    }
    Ok(())
}

/// Closes the bus the bench hosts, in order, and reads the bench's member to its end.
async fn close_bus(h: VirtualBus, follow: &mut Follow, sink: &mut McapSink) {
    if let Some(Monitor::Local(m)) = &follow.monitor {
        follow.view.counts.dropped_for_bench = m.dropped();
    }
    let closed = h.close(BUS_CLOSE).await;
    follow.view.counts.dropped_total = closed.stats.dropped;
    follow.view.counts.unclosed_members = closed.unclosed as u64;
    read_to_end(
        &mut follow.monitor,
        &mut follow.view,
        &mut follow.judge,
        sink,
    )
    .await;
}

/// The gateway: the board's last frames through it, then SIGTERM (it finishes its MCAP).
async fn stop_gateway(
    setup: &Setup,
    links: &Links,
    g: &mut gateway::Gateway,
    follow: &Follow,
) -> anyhow::Result<GatewayOutcome> {
    let all_forwarded = if links.forward.is_none() {
        None
    } else if setup.hardware.is_some() {
        // A real board's line is not counted by the bench: what the gateway forwarded
        // within a moment is what the run gets.
        if follow.gateway_alive {
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
        None
    } else {
        Some(
            follow.gateway_alive && gateway::drain(&links.taps.radio, Duration::from_secs(3)).await,
        )
    };
    let (exit, killed) = g.stop(Duration::from_secs(15)).await?;
    Ok(GatewayOutcome {
        config: g.config.clone(),
        log: g.log.clone(),
        mcap: g.mcap_files(),
        exit,
        killed,
        died_at: follow.gateway_died_at,
        radio: links.forward.map(|_| gateway::snapshot(&links.taps.radio)),
        all_forwarded,
    })
}

/// The judge's verdict, the last truth and the timing record written, and the run's outcome.
pub(super) fn outcome(
    setup: &Setup,
    links: &Links,
    follow: Follow,
    ended: Ended,
    sink: &mut McapSink,
) -> anyhow::Result<Outcome> {
    let Follow {
        judge,
        view,
        mut truth,
        device_events,
        steps,
        ..
    } = follow;
    let last = ended.last;
    let summary = judge.finish(&last);
    truth.push(last);
    sink.truth(&last);
    let (texts, events) = links.taps.board_texts();
    let rec = TimingRecord {
        mode: setup.mode,
        timing: ended.timing,
        device: ended.device,
        bus: view.counts,
        nmea: ended.nmea,
        radio: ended.gateway.as_ref().and_then(|g| g.radio),
    };
    let ch = sink.channel::<TimingRecord>(topics::TIMING, "salvage.HilTiming")?;
    sink.write(ch, last.time, &rec);
    Ok(Outcome {
        summary,
        truth,
        timing: ended.timing,
        device: ended.device,
        bus: view.counts,
        device_events,
        steps,
        mavlink_bytes: ended.mavlink_bytes,
        nmea: ended.nmea,
        board_texts: texts,
        board_events: events,
        gateway: ended.gateway,
    })
}
