//! `bench run`: one hardware-in-the-loop run. The plant (`plant-sim`) and the controller board
//! (`bench controller`, or a real board) are separate processes that talk only over CAN and
//! serial; the bench makes the links, starts the processes, listens on the bus as one more
//! member, takes the ground truth from the plant's truth link (plant_sim::device::link), judges
//! it as `bench sim` does and writes one MCAP log.
//!
//! Links in virtual mode: a [`transport::VirtualBus`] on 127.0.0.1 (ephemeral port), hosted by
//! the plant in lockstep (`plant-sim --host-bus`: a step's round trip then never passes through
//! the bench) and by the bench in real time; kernel `vcan0` instead where it exists. Pty pairs
//! for the board's serial lines (the NMEA backup line, relayed by the bench, and the MAVLink
//! radio). With `--can` (and `--mavlink`, `--nmea`) the board
//! is real and no virtual controller starts. With `--gateway` the telemetry gateway is the
//! surface end of the radio and one more member of the bus ([`gateway`]).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use bench::board::Timing;
use bench::judge::{Judge, Summary};
use bench::record::McapSink;
use bench::sink::Sink;
use plant_sim::device::link::{self, Decoder, Record, Report};
use plant_sim::device::{DeviceEvent, DeviceStats};
use plant_sim::{ScenarioFile, Truth};
use protocols::time::SimTime;
use tokio::io::AsyncReadExt;
use tokio::net::TcpListener;
use transport::{CanBus, Pty, VirtualBus};

use lines::{NMEA_DRAIN, drain_reader, pipe};
use observe::{BUS_CLOSE, BusView, JudgeFeed, Monitor, read_to_end};
use procs::{kernel_vcan, spawn, wait_child, wait_gateway};

pub mod gateway;
mod lines;
mod observe;
mod procs;
mod records;
mod text;

pub use procs::sibling_exe;
pub use records::{BusCounts, NmeaCounts, TimingRecord, topics};
pub use text::{gateway_text, timing_text};

/// A real board's links.
#[derive(Debug, Clone)]
pub struct Hardware {
    /// CAN interface address, e.g. `socketcan:can0`.
    pub can: String,
    /// The board's telemetry serial port, `PATH[@BAUD]`.
    pub mavlink: Option<String>,
    /// The serial port the backup sensors drive, `PATH[@BAUD]`.
    pub nmea: Option<String>,
}

/// Everything one run needs.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The scenario file as given (the child processes read it).
    pub scenario_path: PathBuf,
    /// The scenario, seed applied.
    pub file: ScenarioFile,
    /// Lockstep or real time.
    pub mode: Timing,
    /// A real board, or `None` for the virtual one.
    pub hardware: Option<Hardware>,
    /// The `plant-sim` executable.
    pub plant_exe: PathBuf,
    /// The `bench` executable (for `bench controller`).
    pub bench_exe: PathBuf,
    /// Ground-truth recording rate, Hz.
    pub truth_rate: f64,
    /// Lockstep: wall-clock wait for one step's command before the plant goes on, ms.
    pub answer_timeout_ms: u64,
    /// Start the telemetry gateway too (`--gateway`).
    pub gateway: Option<gateway::GatewaySetup>,
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The verdict.
    pub summary: Summary,
    /// Ground truth at the recording rate.
    pub truth: Vec<Truth>,
    /// The plant's wall-clock figures.
    pub timing: link::Timing,
    /// The plant's counts.
    pub device: DeviceStats,
    /// The bus as the bench saw it.
    pub bus: BusCounts,
    /// Fail-safe events.
    pub device_events: Vec<DeviceEvent>,
    /// Steps the truth link carried (the judge saw each).
    pub steps: u64,
    /// Bytes the board sent on its MAVLink line.
    pub mavlink_bytes: u64,
    /// The NMEA line as the board's end got it (virtual mode).
    pub nmea: NmeaCounts,
    /// The board's `STATUSTEXT`s on its telemetry line (with `--gateway`: as the gateway
    /// forwarded them).
    pub board_texts: Vec<String>,
    /// The controller events those texts announced (their names), in order.
    pub board_events: Vec<&'static str>,
    /// The gateway's run, with `--gateway`.
    pub gateway: Option<GatewayOutcome>,
}

/// How the gateway's part of a run went.
#[derive(Debug, Clone)]
pub struct GatewayOutcome {
    /// Its configuration file.
    pub config: PathBuf,
    /// Its standard output and error.
    pub log: PathBuf,
    /// The MCAP files it wrote.
    pub mcap: Vec<PathBuf>,
    /// How it ended.
    pub exit: std::process::ExitStatus,
    /// It did not stop on SIGTERM and was killed.
    pub killed: bool,
    /// It exited by itself during the run, at this plant time (the bus time the bench had).
    pub died_at: Option<SimTime>,
    /// The MAVLink counts (the radio line and the forward endpoint).
    pub radio: Option<gateway::RadioCounts>,
    /// Every frame of the board came back through the gateway before it was stopped (`None`:
    /// not counted, a real board's line).
    pub all_forwarded: Option<bool>,
}

impl Outcome {
    /// What the `bench run`-only keys of `[expect]` are checked against.
    pub fn observations<'a>(&'a self, file: &ScenarioFile) -> bench::judge::HilObservations<'a> {
        bench::judge::HilObservations {
            device_events: &self.device_events,
            truth: &self.truth,
            valve_time_constant: file.vessel.gas.valve_time_constant,
            nmea_intact_sent: self.device.nmea_intact,
            nmea_arrived: self.nmea.sentences,
            board_events: &self.board_events,
            board_texts: &self.board_texts,
        }
    }
}

/// Runs one scenario. `sink` gets the truth, readings and events, as in `bench sim`.
pub async fn run(setup: &Setup, sink: &mut McapSink) -> anyhow::Result<Outcome> {
    let file = &setup.file;
    // The bus. In lockstep with no kernel vcan the plant hosts the userspace bus
    // (`plant-sim --host-bus`): a step's round trip is then plant -> board -> plant, two TCP
    // hops, and the bench's member is off that path. In real time the bench hosts it, so the
    // plant's sleeping between steps never holds up the forwarding.
    let (mut hub, mut can_address, plant_hosts) = match &setup.hardware {
        Some(hw) => (None, hw.can.clone(), false),
        None => match kernel_vcan() {
            Some(a) => (None, a, false),
            None if setup.mode == Timing::Lockstep => (None, String::new(), true),
            None => {
                let hub = VirtualBus::start("127.0.0.1:0")
                    .await
                    .context("starting the virtual CAN bus")?;
                let a = hub.address("can0");
                (Some(hub), a, false)
            }
        },
    };
    let truth_listener = TcpListener::bind("127.0.0.1:0")
        .await
        .context("listening for the truth link")?;
    let truth_addr = truth_listener.local_addr()?.to_string();
    let mut decoder = Decoder::new();
    let mut buf = vec![0u8; 256 * 1024];

    // The serial lines: the board's end of each, and the path the plant drives.
    let mut mavlink_task = None;
    let mut nmea_task = None;
    let mavlink_count = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let board_texts = std::sync::Arc::new(std::sync::Mutex::new(Default::default()));
    let nmea_counts = std::sync::Arc::new(std::sync::Mutex::new(NmeaCounts::default()));
    let mut plant_nmea_path = setup.hardware.as_ref().and_then(|h| h.nmea.clone());
    let mut gateway_radio: Option<transport::SerialAddress> = None;
    if let Some(hw) = &setup.hardware
        && let Some(m) = &hw.mavlink
    {
        let with_baud = if m.contains('@') {
            m.clone()
        } else {
            format!("{m}@57600")
        };
        let addr: transport::SerialAddress = with_baud
            .parse()
            .map_err(|e| anyhow::anyhow!("--mavlink {m:?}: {e}"))?;
        if setup.gateway.is_some() {
            // The gateway owns the radio; the bench hears the board through it.
            gateway_radio = Some(addr);
        } else {
            let port =
                transport::serial::open_serial(&addr).with_context(|| format!("opening {m}"))?;
            mavlink_task = Some(tokio::spawn(drain_reader(
                port,
                mavlink_count.clone(),
                board_texts.clone(),
            )));
        }
    }
    let mut virtual_lines = None;
    let mut gateway_mav = None;
    if setup.hardware.is_none() {
        let plant_nmea = Pty::open().context("making the NMEA pty (plant end)")?;
        let board_nmea = Pty::open().context("making the NMEA pty (board end)")?;
        let board_mav = Pty::open().context("making the MAVLink pty")?;
        plant_nmea_path = Some(format!("{}@38400", plant_nmea.path().display()));
        virtual_lines = Some((plant_nmea, board_nmea, board_mav));
        if setup.gateway.is_some() {
            let pty = Pty::open().context("making the MAVLink pty (the gateway's end)")?;
            gateway_radio = Some(pty.serial_address(bench::board::telemetry::BAUD));
            gateway_mav = Some(pty);
        }
    }
    // The ground station's socket behind the gateway's forward endpoint: bound and read
    // before the gateway starts, so nothing it forwards is lost.
    let radio_counts = gateway::Shared::default();
    let mut forward = None;
    let mut collect_task = None;
    if setup.gateway.is_some() && gateway_radio.is_some() {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0")
            .await
            .context("binding the ground station's UDP socket")?;
        forward = Some(sock.local_addr()?);
        collect_task = Some(tokio::spawn(gateway::collect(
            sock,
            radio_counts.clone(),
            board_texts.clone(),
        )));
    }

    let mut plant_args = vec![
        "--scenario".to_string(),
        setup.scenario_path.display().to_string(),
        "--seed".into(),
        file.scenario.seed.to_string(),
        "--truth".into(),
        truth_addr,
        "--truth-rate".into(),
        setup.truth_rate.to_string(),
        "--answer-timeout-ms".into(),
        setup.answer_timeout_ms.to_string(),
    ];
    if let Some(p) = &plant_nmea_path {
        plant_args.push("--nmea".into());
        plant_args.push(p.clone());
    }
    plant_args.push(setup.mode.flag().into());
    let truth_listener = &truth_listener;
    let start_plant = |args: Vec<String>| async move {
        let mut plant = spawn(&setup.plant_exe, &args, "plant-sim")?;
        let (stream, _) = tokio::select! {
            a = truth_listener.accept() => a.context("accepting the truth link")?,
            st = plant.wait() => bail!("plant-sim exited before connecting its truth link ({})", st?),
            () = tokio::time::sleep(Duration::from_secs(30)) => bail!("plant-sim did not connect its truth link within 30 s"),
        };
        anyhow::Ok((plant, stream))
    };

    // A hosting plant goes first: the bus address is the first record on its truth link, and
    // it waits for the board and the bench to join before its first frame.
    let mut started_plant = None;
    if plant_hosts {
        let mut args = plant_args.clone();
        args.extend(["--host-bus".into(), "127.0.0.1:0".into()]);
        // The board, the bench and the gateway: the plant sends nothing before all are on.
        let members = 2 + usize::from(setup.gateway.is_some());
        args.extend(["--bus-members".into(), members.to_string()]);
        let (mut plant, mut stream) = start_plant(args).await?;
        can_address = loop {
            if let Some(rec) = decoder.next_record()? {
                match rec {
                    Record::Report(r) => match *r {
                        Report::Bus { address } => break address,
                        other => bail!("plant-sim sent {other:?} before its bus address"),
                    },
                    Record::Step(..) => bail!("plant-sim stepped before sending its bus address"),
                }
            }
            let n = tokio::select! {
                n = stream.read(&mut buf) => n.context("reading the truth link")?,
                st = plant.wait() => bail!("plant-sim exited before hosting its bus ({})", st?),
            };
            if n == 0 {
                bail!("plant-sim closed its truth link before sending its bus address");
            }
            decoder.push(&buf[..n]);
        };
        started_plant = Some((plant, stream));
    }
    // The bench's member. On a bus the plant hosts it joins last (the plant waits for it), once
    // the board and the gateway are up.
    let join = async |can_address: &str| -> anyhow::Result<Monitor> {
        Ok(match &hub {
            Some(h) => Monitor::Local(h.join("can0", false).context("joining the virtual bus")?),
            None => Monitor::Bus(
                CanBus::open(can_address)
                    .await
                    .with_context(|| format!("opening {can_address}"))?,
            ),
        })
    };
    let monitor = if plant_hosts {
        None
    } else {
        Some(join(&can_address).await?)
    };

    // The gateway: on the board's radio and bus, before the board starts talking.
    let mut gw = match &setup.gateway {
        Some(g) => Some(gateway::Gateway::start(
            g,
            &gateway::Links {
                radio: gateway_radio.clone(),
                can: Some(can_address.clone()),
                forward,
            },
        )?),
        None => None,
    };

    // The board: virtual (a process of ours on ptys) or real.
    let mut controller = None;
    if let Some((plant_nmea, board_nmea, board_mav)) = virtual_lines {
        let mut args = vec![
            "controller".to_string(),
            "--scenario".into(),
            setup.scenario_path.display().to_string(),
            "--can".into(),
            can_address.clone(),
            "--nmea".into(),
            format!("{}@38400", board_nmea.path().display()),
            "--mavlink".into(),
            format!("{}@57600", board_mav.path().display()),
        ];
        args.push(setup.mode.flag().into());
        let child = spawn(&setup.bench_exe, &args, "the virtual controller board")?;
        controller = Some(child);
        mavlink_task = Some(match gateway_mav.take() {
            Some(gw_end) => tokio::spawn(gateway::relay(
                board_mav,
                gw_end,
                radio_counts.clone(),
                mavlink_count.clone(),
            )),
            None => tokio::spawn(drain_reader(
                board_mav,
                mavlink_count.clone(),
                board_texts.clone(),
            )),
        });
        nmea_task = Some(tokio::spawn(pipe(
            plant_nmea,
            board_nmea,
            nmea_counts.clone(),
        )));
        // Every member joins before traffic starts (see transport::hub): the bench's own, the
        // board and, with --gateway, the gateway.
        if let Some(h) = &hub {
            let want = 2 + usize::from(gw.is_some());
            let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
            while h.stats().members < want {
                if tokio::time::Instant::now() > deadline {
                    bail!(
                        "{} of {} members joined the bus within 20 s (the bench, the virtual controller board{})",
                        h.stats().members,
                        want,
                        if gw.is_some() { ", the gateway" } else { "" }
                    );
                }
                if let Some(c) = controller.as_mut()
                    && let Some(st) = c.try_wait()?
                {
                    bail!("the virtual controller board exited at start ({st})");
                }
                if let Some(g) = gw.as_mut()
                    && let Some(st) = g.try_exit()?
                {
                    bail!(
                        "the gateway exited at start ({st}); {}:\n{}",
                        g.log.display(),
                        g.log_tail()
                    );
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        }
    }
    // Up means: the board's first MAVLink frame came back through the gateway's router (its
    // radio input and forward endpoint work) and its Zenoh listener takes connections. On a
    // bus the plant hosts, the plant's member count (the gateway is one) adds that the gateway
    // is on the bus before the first frame. Conditions, not delays: the gateway's MCAP and
    // Zenoh see the run from its first step however long the gateway takes to start.
    if let (Some(g), Some(setup_gw)) = (gw.as_mut(), &setup.gateway) {
        gateway::wait_up(
            g,
            forward.is_some().then_some(&radio_counts),
            gateway::zenoh_tcp_addr(&setup_gw.zenoh_listen),
        )
        .await?;
    }
    let monitor = match monitor {
        Some(m) => m,
        None => join(&can_address).await?,
    };
    // The bench's member as the hosting plant names it in its end report.
    let bench_peer = match &monitor {
        Monitor::Bus(CanBus::Socketcand(m)) => m.local_addr().map(|a| a.to_string()),
        _ => None,
    };
    // Dropped (its connection closed) when the bus ends for it: a hub that ends in order
    // waits for every member to have read to the end and closed.
    let mut monitor = Some(monitor);
    let (mut plant, mut truth_stream) = match started_plant {
        Some(p) => p,
        None => {
            plant_args.extend(["--can".into(), can_address.clone()]);
            start_plant(plant_args).await?
        }
    };

    let mut judge = JudgeFeed::new(Judge::new(file));
    let mut view = BusView::new(file, sink)?;
    let device_ch = sink.channel::<DeviceEvent>(topics::DEVICE_EVENTS, "salvage.DeviceEvent")?;
    let mut truth = Vec::new();
    let mut device_events = Vec::new();
    let mut steps = 0u64;
    let mut end = None;
    let mut hosted_bus = None;
    let mut link_open = true;
    let mut bus_open = true;
    let mut board_alive = controller.is_some();
    let mut gateway_alive = gw.is_some();
    let mut gateway_died_at = None;
    while link_open {
        tokio::select! {
            // A gateway that dies mid-run takes the surface view with it, not the run: the
            // plant and the board go on and the run is judged; the end says so.
            st = wait_gateway(&mut gw), if gateway_alive => {
                gateway_alive = false;
                let st = st?;
                gateway_died_at = Some(view.time());
                eprintln!(
                    "warning: the gateway exited during the run at {} ({st}): its Zenoh and MCAP, and the board's MAVLink the judge reads through it, end there; its output: {}",
                    view.time(),
                    gw.as_ref().map(|g| g.log.display().to_string()).unwrap_or_default()
                );
            }
            // A virtual board that dies mid-run would leave the plant waiting out its
            // per-step timeout for every remaining step: end the run instead.
            // (It exits 0 by itself only after the plant's Stopping heartbeat.)
            st = wait_child(&mut controller), if board_alive => {
                board_alive = false;
                let st = st?;
                if !st.success() && end.is_none() {
                    plant.kill().await.ok();
                    bail!(
                        "the virtual controller board failed at {} ({st}) before the run ended",
                        view.time()
                    );
                }
            }
            n = truth_stream.read(&mut buf) => {
                let n = n.context("reading the truth link")?;
                if n == 0 {
                    link_open = false;
                }
                decoder.push(&buf[..n]);
                while let Some(rec) = decoder.next_record()? {
                    match rec {
                        Record::Step(t, x) => {
                            steps += 1;
                            judge.step(t, x);
                        }
                        Record::Report(r) => match *r {
                            Report::Hello { .. } => {}
                            Report::Truth(t) => {
                                truth.push(t);
                                sink.truth(&t);
                            }
                            Report::Event(e) => {
                                sink.plant_event(&e);
                                judge.plant_event(e);
                            }
                            Report::Device(e) => {
                                sink.write(device_ch, e.time, &e);
                                let (level, msg) = e.kind.describe();
                                sink.log_line(e.time, level, "plant", msg);
                                device_events.push(e);
                            }
                            Report::End { stats, timing, truth: last, bus } => {
                                end = Some((stats, timing, last));
                                hosted_bus = bus;
                            }
                            Report::Bus { .. } => {}
                        },
                    }
                }
                judge.release(false);
            }
            f = Monitor::recv_opt(&monitor), if bus_open => match f {
                Ok(f) => {
                    // The hub's forwarding to the plant and the board runs on this thread too:
                    // let it go first, so logging stays off the lockstep's critical path.
                    tokio::task::yield_now().await;
                    view.on_frame(&f, &mut judge, sink);
                    judge.release(false);
                }
                Err(_) => {
                    bus_open = false;
                    monitor = None;
                }
            },
        }
    }
    // The frames still queued for the bench (the last commands and the plant's stop). A bus
    // the plant hosts ends in order before the plant's end record, so it is read to its end;
    // one the bench hosts is closed below, once the board has stopped; another bus (kernel
    // vcan, a real one) has no end to wait for: it is read until it has been quiet a moment.
    if plant_hosts {
        read_to_end(&mut monitor, &mut view, &mut judge, sink).await;
    } else if hub.is_none()
        && let Some(m) = &monitor
    {
        while let Ok(Ok(f)) = tokio::time::timeout(Duration::from_millis(50), m.recv()).await {
            view.on_frame(&f, &mut judge, sink);
        }
    }
    let plant_status = plant.wait().await?;
    let Some((device, timing, last)) = end else {
        bail!("plant-sim ended without its final record ({plant_status})");
    };
    if !plant_status.success() {
        bail!("plant-sim failed ({plant_status})");
    }
    if let Some(mut c) = controller {
        // The board stops on the plant's Stopping heartbeat; give it a moment, then end it.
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
    }
    // A bus the bench hosts ends now that the plant and the board are done: in order, so the
    // gateway has read every frame before it is stopped.
    if let Some(h) = hub.take() {
        if let Some(Monitor::Local(m)) = &monitor {
            view.counts.dropped_for_bench = m.dropped();
        }
        let closed = h.close(BUS_CLOSE).await;
        view.counts.dropped_total = closed.stats.dropped;
        view.counts.unclosed_members = closed.unclosed as u64;
        read_to_end(&mut monitor, &mut view, &mut judge, sink).await;
    }
    if view.counts.unclosed_members > 0 {
        eprintln!(
            "warning: {} member(s) of the bus had not read it to its end when it closed: what they logged may lack its last frames",
            view.counts.unclosed_members
        );
    }
    // The gateway: the board's last frames through it, then SIGTERM (it finishes its MCAP).
    let gateway = match gw.as_mut() {
        Some(g) => {
            let all_forwarded = if forward.is_none() {
                None
            } else if setup.hardware.is_some() {
                // A real board's line is not counted by the bench: what the gateway forwarded
                // within a moment is what the run gets.
                if gateway_alive {
                    tokio::time::sleep(Duration::from_millis(300)).await;
                }
                None
            } else {
                Some(gateway_alive && gateway::drain(&radio_counts, Duration::from_secs(3)).await)
            };
            let (exit, killed) = g.stop(Duration::from_secs(15)).await?;
            Some(GatewayOutcome {
                config: g.config.clone(),
                log: g.log.clone(),
                mcap: g.mcap_files(),
                exit,
                killed,
                died_at: gateway_died_at,
                radio: forward.map(|_| gateway::snapshot(&radio_counts)),
                all_forwarded,
            })
        }
        None => None,
    };
    if let Some(t) = collect_task {
        t.abort();
    }
    if let Some(b) = &hosted_bus {
        view.counts.dropped_total = b.dropped;
        view.counts.unclosed_members = b.unclosed as u64;
        view.counts.dropped_for_bench = b
            .members
            .iter()
            .filter(|x| Some(&x.peer) == bench_peer.as_ref())
            .map(|x| x.dropped)
            .sum();
    }
    drop(monitor);
    if let Some(t) = nmea_task {
        // Every byte the plant wrote crosses the relay before the count is taken (in lockstep
        // the board has read them all already; in real time some may still be in the ptys).
        let relayed = || nmea_counts.lock().map(|c| c.bytes).unwrap_or(u64::MAX);
        let give_up = tokio::time::Instant::now() + NMEA_DRAIN;
        while relayed() < device.nmea_bytes && tokio::time::Instant::now() < give_up {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        if relayed() < device.nmea_bytes {
            eprintln!(
                "warning: the NMEA relay passed {} of the {} bytes the plant wrote within {} s",
                relayed(),
                device.nmea_bytes,
                NMEA_DRAIN.as_secs()
            );
        }
        t.abort();
    }
    let nmea = nmea_counts.lock().map(|c| *c).unwrap_or_default();
    if let Some(t) = mavlink_task {
        t.abort();
    }
    let mavlink_bytes = mavlink_count.load(std::sync::atomic::Ordering::Relaxed);
    let summary = judge.finish(&last);
    truth.push(last);
    sink.truth(&last);
    let (texts, events) = board_texts
        .lock()
        .map(|t| (t.texts().to_vec(), t.events().to_vec()))
        .unwrap_or_default();
    let rec = TimingRecord {
        mode: setup.mode,
        timing,
        device,
        bus: view.counts,
        nmea,
        radio: gateway.as_ref().and_then(|g| g.radio),
    };
    let ch = sink.channel::<TimingRecord>(topics::TIMING, "salvage.HilTiming")?;
    sink.write(ch, last.time, &rec);
    Ok(Outcome {
        summary,
        truth,
        timing,
        device,
        bus: view.counts,
        device_events,
        steps,
        mavlink_bytes,
        nmea,
        board_texts: texts,
        board_events: events,
        gateway,
    })
}
