//! `plant-sim`: the pontoon's sensor nodes on a CAN bus, driven by the plant of MODEL.md.
//!
//! Sends every delivered reading as its DBC frame, a heartbeat at 1 Hz and a `Sync` after each
//! step; takes `ValveCommand`s from the bus; shuts both valves when commands stop for 500 ms
//! (plant_sim::device). Ground truth, events and the timing figures go to the bench over the
//! truth link (`--truth HOST:PORT`, plant_sim::device::link), or only the final figures to
//! stdout as JSON without it.
//!
//! Modes: `--lockstep` (default) is event-driven: the plant steps alone to the next instant at
//! which something must cross the bus (plant_sim::device::Device::advance: a reading, its
//! heartbeat, the Sync the board asked for in its `NextSync`, a fault window's edge, the
//! fail-safe deadline, the end), sends that instant's frames and a Sync, and waits for the
//! command that echoes its Seq, with a wall-clock timeout (counted). `--per-step` does that
//! after every step. `--realtime` steps at 1 kHz against absolute wall-clock deadlines under
//! `SCHED_FIFO` with its memory locked where permitted (it says whether it got them) and
//! measures execution time, overruns and send jitter; `--jitter` does that alone on a bus of its
//! own for `--duration` seconds (600 by default) and prints the figures.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use plant_sim::ScenarioFile;
use plant_sim::device::link::{self, Percentiles, Report, Timing};
use plant_sim::device::{Device, DeviceEvent, DeviceEventKind};
use protocols::can::CanFrame;
use protocols::time::SimTime;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use transport::{CanBus, CanInterface, LocalMember, VirtualBus};

/// The plant's CAN endpoint: a bus it joined, or the userspace bus it hosts.
enum PlantBus {
    Open(CanBus),
    Hosted {
        hub: VirtualBus,
        member: LocalMember,
    },
}

impl PlantBus {
    async fn send_batch(&self, frames: &[CanFrame]) -> Result<(), transport::TransportError> {
        match self {
            PlantBus::Open(b) => b.send_batch(frames).await,
            PlantBus::Hosted { member, .. } => {
                member.send_batch(frames);
                Ok(())
            }
        }
    }

    async fn send(&self, frame: &CanFrame) -> Result<(), transport::TransportError> {
        self.send_batch(std::slice::from_ref(frame)).await
    }

    async fn recv(&self) -> Result<CanFrame, transport::TransportError> {
        match self {
            PlantBus::Open(b) => b.recv().await,
            PlantBus::Hosted { member, .. } => member.recv().await,
        }
    }

    /// Ends the bus: a hosted one is closed in order (every member reads to its end, see
    /// [`VirtualBus::close`]) and reported; a bus joined is left.
    async fn end(self) -> Option<link::HubReport> {
        match self {
            PlantBus::Open(_) => None,
            PlantBus::Hosted { hub, member } => {
                let closed = hub.close(HOSTED_BUS_CLOSE).await;
                drop(member);
                if closed.unclosed > 0 {
                    eprintln!(
                        "plant-sim: {} member(s) of the hosted bus did not read it to its end within {} s",
                        closed.unclosed,
                        HOSTED_BUS_CLOSE.as_secs()
                    );
                }
                Some(link::HubReport {
                    dropped: closed.stats.dropped,
                    members: closed
                        .members
                        .into_iter()
                        .map(|m| link::MemberDrops {
                            peer: m.peer,
                            dropped: m.dropped,
                        })
                        .collect(),
                    unclosed: closed.unclosed,
                })
            }
        }
    }
}

#[derive(Parser)]
#[command(
    name = "plant-sim",
    version,
    about = "The pontoon's sensors on a CAN bus, stepped in lockstep with the controller board or in real time"
)]
struct Cli {
    /// Scenario file (TOML).
    #[arg(long)]
    scenario: PathBuf,
    /// CAN bus address: socketcand:HOST:PORT/BUS, slcan:PATH@BAUD or socketcan:IF.
    #[arg(
        long,
        required_unless_present_any = ["host_bus", "jitter"],
        conflicts_with = "host_bus"
    )]
    can: Option<String>,
    /// Lockstep: host the userspace CAN bus (a transport::VirtualBus) in this process on
    /// HOST:PORT (loopback; port 0 picks one) and join it in-process, so a step's round trip
    /// to the board is two TCP hops, not four. The bus address goes first on the truth link.
    #[arg(long, conflicts_with = "realtime")]
    host_bus: Option<String>,
    /// With --host-bus: the TCP members (board, bench) to wait for before the first frame.
    #[arg(long, default_value_t = 0, requires = "host_bus")]
    bus_members: usize,
    /// Serial line of the NMEA 0183 backup sensors, PATH[@BAUD] (38400 baud by default; a pty
    /// ignores the rate). Without it the backup readings are not sent.
    #[arg(long)]
    nmea: Option<String>,
    /// Lockstep (the default): step alone to the next instant something crosses the bus, then
    /// wait for the board's command.
    #[arg(long, conflicts_with = "realtime")]
    lockstep: bool,
    /// Lockstep with a Sync and a wait for the board's command after every step (for
    /// comparison: the same trajectory, a round trip per step).
    #[arg(long, conflicts_with = "realtime")]
    per_step: bool,
    /// Step at 1 kHz on the wall clock.
    #[arg(long)]
    realtime: bool,
    /// Real time: the SCHED_FIFO priority asked for (1 to 99; 0: do not ask).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=99))]
    rt_priority: i32,
    /// Measure the real-time loop alone: real time on a bus of the plant's own that nobody
    /// joins (no board: the fail-safe shuts the valves), for --duration seconds (600 by
    /// default); prints step execution time, send jitter and overruns.
    #[arg(long, conflicts_with_all = ["can", "host_bus", "lockstep", "per_step", "truth", "nmea"])]
    jitter: bool,
    /// Plant seconds to run instead of the scenario's duration.
    #[arg(long)]
    duration: Option<f64>,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// The bench's truth-link listener, HOST:PORT (loopback).
    #[arg(long)]
    truth: Option<String>,
    /// Ground-truth record rate on the truth link, Hz.
    #[arg(long, default_value_t = 20.0)]
    truth_rate: f64,
    /// Real time: the last microseconds before each deadline are spun, not slept (the kernel's
    /// sleep overshoots by about this much).
    #[arg(long, default_value_t = 100)]
    spin_us: u64,
    /// Lockstep: wall-clock time to wait for a step's command before going on, ms.
    #[arg(long, default_value_t = 1000)]
    answer_timeout_ms: u64,
}

/// The bus name of a hosted bus.
const HOSTED_BUS: &str = "can0";

/// `--jitter`'s run when no `--duration` is given: ten minutes.
const JITTER_DURATION_S: f64 = 600.0;
/// The longest `--duration` the Sync's time field carries (28 bits of ms), s.
const MAX_DURATION_S: f64 = 268_435.0;

/// How long a hosted bus waits for its members.
const MEMBERS_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a hosted bus waits at the end for its members to read it to its end.
const HOSTED_BUS_CLOSE: Duration = Duration::from_secs(20);

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    // The loop runs as a task, not as the `block_on` future: the hub's tasks that bring it the
    // board's answer then wake it with a push onto the run queue, where waking the `block_on`
    // future makes the scheduler poll its I/O driver once more (an epoll_wait with no
    // timeout) before it runs, on every round trip.
    rt.block_on(async { tokio::spawn(run(cli)).await })
        .context("the plant's loop panicked")?
}

/// Where the truth records go.
struct TruthOut {
    stream: Option<TcpStream>,
    buf: Vec<u8>,
}

impl TruthOut {
    async fn flush_if(&mut self, limit: usize) -> anyhow::Result<()> {
        if self.buf.len() >= limit {
            if let Some(s) = self.stream.as_mut() {
                s.write_all(&self.buf)
                    .await
                    .context("writing the truth link")?;
            }
            self.buf.clear();
        }
        Ok(())
    }
    fn enabled(&self) -> bool {
        self.stream.is_some()
    }
}

fn log_device_event(e: &DeviceEvent) {
    match e.kind {
        DeviceEventKind::FailSafeEngaged { last_command } => eprintln!(
            "plant-sim: {}: FAIL-SAFE: no valve command since {}; both valves closed",
            e.time,
            last_command.map_or("the start".to_string(), |t| t.to_string())
        ),
        DeviceEventKind::FailSafeCleared => {
            eprintln!("plant-sim: {}: fail-safe cleared: commands again", e.time)
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    if !(cli.truth_rate.is_finite() && cli.truth_rate > 0.0 && cli.truth_rate <= 1000.0) {
        bail!("--truth-rate must be between 0 and 1000 Hz");
    }
    let mut file = ScenarioFile::load(&cli.scenario)?;
    if let Some(seed) = cli.seed {
        file.scenario.seed = seed;
    }
    let duration = cli.duration.or(cli.jitter.then_some(JITTER_DURATION_S));
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0 && d < MAX_DURATION_S) {
            bail!("--duration {d}: must be a positive number of seconds below {MAX_DURATION_S}");
        }
        file.scenario.duration = d;
    }
    let realtime = cli.realtime || cli.jitter;
    let per_step = realtime || cli.per_step;
    let host_bus = if cli.jitter {
        Some("127.0.0.1:0".to_string())
    } else {
        cli.host_bus.clone()
    };
    let bus = match (&cli.can, &host_bus) {
        (Some(can), _) => PlantBus::Open(
            CanBus::open(can)
                .await
                .with_context(|| format!("opening the CAN bus {can}"))?,
        ),
        (None, Some(listen)) => {
            let hub = VirtualBus::start(listen)
                .await
                .with_context(|| format!("hosting the CAN bus on {listen}"))?;
            let member = hub.join(HOSTED_BUS, false)?;
            PlantBus::Hosted { hub, member }
        }
        (None, None) => bail!("give --can or --host-bus"),
    };
    let stream = match &cli.truth {
        Some(addr) => {
            let s = TcpStream::connect(addr)
                .await
                .with_context(|| format!("connecting the truth link to {addr}"))?;
            s.set_nodelay(true).ok();
            Some(s)
        }
        None => None,
    };
    let mut nmea = match &cli.nmea {
        Some(a) => {
            let with_baud = if a.contains('@') {
                a.clone()
            } else {
                format!("{a}@38400")
            };
            let addr: transport::SerialAddress = with_baud
                .parse()
                .map_err(|e| anyhow::anyhow!("--nmea {a:?}: {e}"))?;
            Some(transport::serial::open_serial(&addr).with_context(|| format!("opening {a}"))?)
        }
        None => None,
    };
    let mut out = TruthOut {
        stream,
        buf: Vec::with_capacity(128 * 1024),
    };
    let mut device = Device::new(&file);
    if let PlantBus::Hosted { hub, .. } = &bus {
        let address = hub.address(HOSTED_BUS);
        eprintln!("plant-sim: hosting the CAN bus {address}");
        if out.enabled() {
            link::put_report(&mut out.buf, &Report::Bus { address });
            out.flush_if(0).await?;
        }
        // Every member joins before traffic starts (see transport::hub); the plant's own
        // member is one of them.
        let deadline = Instant::now() + MEMBERS_TIMEOUT;
        while hub.stats().members < cli.bus_members + 1 {
            if Instant::now() > deadline {
                bail!(
                    "{} of {} bus members joined within {} s",
                    hub.stats().members - 1,
                    cli.bus_members,
                    MEMBERS_TIMEOUT.as_secs()
                );
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }
    if out.enabled() {
        link::put_report(
            &mut out.buf,
            &Report::Hello {
                scenario: file.scenario.name.clone(),
                seed: file.scenario.seed,
                realtime,
            },
        );
        link::put_report(&mut out.buf, &Report::Truth(device.truth()));
    }
    let step_ns = device.plant().step_nanos();
    let truth_ns = ((1e9 / cli.truth_rate).round() as u64).max(step_ns);
    let mut next_truth = SimTime::ZERO.plus_nanos(truth_ns);
    let answer_timeout = Duration::from_millis(cli.answer_timeout_ms.max(1));

    let steps_total = (file.scenario.duration * 1e9 / step_ns as f64).ceil() as usize;
    let mut exec = Vec::with_capacity(steps_total);
    let mut jitter = Vec::with_capacity(if realtime { steps_total } else { 0 });
    let mut round_trip = Vec::with_capacity(if realtime { 0 } else { steps_total });
    let mut overruns = 0u64;
    let mut timeouts = 0u64;
    let mut dev_events = Vec::new();
    let mut frames: Vec<CanFrame> = Vec::with_capacity(16);

    let (sched_fifo, memory_locked) = if realtime {
        realtime_setup(cli.rt_priority)
    } else {
        (false, false)
    };
    let started = Instant::now();
    let (first, _) = device.start();
    frames.extend_from_slice(first);
    bus.send_batch(&frames)
        .await
        .context("sending on the CAN bus")?;
    let mut sent_at = Instant::now();
    if !realtime {
        if !await_answer(&bus, &mut device, answer_timeout).await? {
            timeouts += 1;
        }
        round_trip.push(sent_at.elapsed().as_nanos() as u64);
    }
    let mut k: u64 = 0;
    while !device.finished() {
        k += 1;
        if realtime {
            let deadline = started + Duration::from_nanos(k * step_ns);
            // Sleep to the deadline (absolute, so errors do not accumulate) and take the
            // frames that came meanwhile.
            let spin = Duration::from_micros(cli.spin_us);
            let now = Instant::now();
            if deadline > now + spin {
                std::thread::sleep(deadline - now - spin);
            }
            while Instant::now() < deadline {
                std::hint::spin_loop();
            }
            // Lets the runtime's I/O driver see what arrived while this thread slept.
            tokio::task::yield_now().await;
            drain(&bus, &mut device).await?;
        }
        let t0 = Instant::now();
        let recording = out.enabled();
        let s = if per_step {
            let s = device.step();
            if recording {
                link::put_step(&mut out.buf, s.time, s.state);
            }
            s
        } else {
            // Stops at the next truth record too (no Sync for it); every step's record is
            // written as the plant takes it.
            let pause = if recording {
                next_truth
            } else {
                SimTime(u64::MAX)
            };
            let buf = &mut out.buf;
            device.advance(pause, |t, x| {
                if recording {
                    link::put_step(buf, t, x);
                }
            })
        };
        let now = s.time;
        frames.clear();
        frames.extend_from_slice(s.frames);
        let expect_answer = s.expect_answer;
        if let (Some(port), false) = (nmea.as_mut(), s.nmea.is_empty()) {
            // The backup line goes first, so its bytes are on their way before the Sync.
            port.write_all(s.nmea)
                .await
                .context("writing the NMEA line")?;
        }
        if recording {
            for e in s.events {
                link::put_report(&mut out.buf, &Report::Event(*e));
            }
        }
        exec.push(t0.elapsed().as_nanos() as u64);
        if !frames.is_empty() || realtime {
            bus.send_batch(&frames)
                .await
                .context("sending on the CAN bus")?;
        }
        sent_at = Instant::now();
        if realtime {
            let ideal = started + Duration::from_nanos(k * step_ns);
            jitter.push(sent_at.saturating_duration_since(ideal).as_nanos() as u64);
            if sent_at > ideal + Duration::from_nanos(step_ns) {
                overruns += 1;
            }
        } else if expect_answer {
            if !await_answer(&bus, &mut device, answer_timeout).await? {
                timeouts += 1;
            }
            round_trip.push(sent_at.elapsed().as_nanos() as u64);
        }
        device.drain_events(&mut dev_events);
        for e in dev_events.drain(..) {
            log_device_event(&e);
            if recording {
                link::put_report(&mut out.buf, &Report::Device(e));
            }
        }
        if recording {
            if now >= next_truth {
                link::put_report(&mut out.buf, &Report::Truth(device.truth()));
                next_truth = next_truth.plus_nanos(truth_ns);
            }
            out.flush_if(64 * 1024).await?;
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let stop = device.stop_frame();
    bus.send(&stop).await.context("sending on the CAN bus")?;
    // Before the end record: the bench reads it as "every member has the whole bus".
    let hub_report = bus.end().await;
    let timing = Timing {
        realtime,
        per_step: per_step && !realtime,
        sched_fifo,
        memory_locked,
        wall_seconds: wall,
        speed: device.time().as_secs_f64() / wall.max(1e-9),
        step_exec: Percentiles::of(&mut exec),
        send_jitter: Percentiles::of(&mut jitter),
        overruns,
        round_trip: Percentiles::of(&mut round_trip),
        answer_timeouts: timeouts,
    };
    let end = Report::End {
        stats: device.stats(),
        timing,
        truth: device.truth(),
        bus: hub_report,
    };
    if out.enabled() {
        link::put_report(&mut out.buf, &end);
        out.flush_if(0).await?;
        if let Some(s) = out.stream.as_mut() {
            s.shutdown().await.ok();
        }
    }
    if realtime {
        let text = realtime_text(device.time(), &timing, cli.rt_priority);
        if cli.jitter {
            println!("{text}");
            return Ok(());
        }
        eprintln!("{text}");
    }
    println!("{}", serde_json::to_string(&end)?);
    Ok(())
}

/// Real time: asks for `SCHED_FIFO` at `priority` (0: does not ask) and locks the process's
/// memory, now and to come; says on stderr what it got. Returns (SCHED_FIFO, memory locked).
fn realtime_setup(priority: i32) -> (bool, bool) {
    let fifo = priority > 0 && {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: sched_setscheduler reads the parameter it is given and changes only the
        // scheduling of the calling thread (pid 0), the one that steps the plant.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if r == 0 {
            eprintln!("plant-sim: real time: SCHED_FIFO at priority {priority}");
        } else {
            eprintln!(
                "plant-sim: real time: SCHED_FIFO refused ({}): the default scheduling policy",
                std::io::Error::last_os_error()
            );
        }
        r == 0
    };
    // SAFETY: mlockall takes flags only; it pins the process's pages and changes no memory.
    let locked = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    if locked {
        eprintln!("plant-sim: real time: memory locked");
    } else {
        eprintln!(
            "plant-sim: real time: memory not locked ({}): page faults may stall a step",
            std::io::Error::last_os_error()
        );
    }
    (fifo, locked)
}

/// The real-time figures of a run, for the terminal.
fn realtime_text(simulated: SimTime, t: &Timing, priority: i32) -> String {
    let us = |ns: u64| ns as f64 * 1e-3;
    format!(
        "plant-sim real time: {:.1} s in {:.1} s wall, {} steps at 1 kHz; SCHED_FIFO {}, memory {}\n\
         step execution p50/p99/max: {:.1}/{:.1}/{:.1} us\n\
         send jitter p50/p99/max: {:.1}/{:.1}/{:.1} us; overruns (a step's frames sent after the next step's deadline): {}",
        simulated.as_secs_f64(),
        t.wall_seconds,
        t.step_exec.count,
        if t.sched_fifo {
            format!("at priority {priority}")
        } else if priority == 0 {
            "not asked for".to_string()
        } else {
            "refused".to_string()
        },
        if t.memory_locked {
            "locked"
        } else {
            "not locked"
        },
        us(t.step_exec.p50),
        us(t.step_exec.p99),
        us(t.step_exec.max),
        us(t.send_jitter.p50),
        us(t.send_jitter.p99),
        us(t.send_jitter.max),
        t.overruns
    )
}

/// Lockstep: reads frames until the command answering the last Sync. `false` when the
/// wall-clock timeout passed first.
async fn await_answer(
    bus: &PlantBus,
    device: &mut Device,
    timeout: Duration,
) -> anyhow::Result<bool> {
    // One timer for the whole wait, not one per frame received.
    let expired = tokio::time::sleep(timeout);
    tokio::pin!(expired);
    loop {
        tokio::select! {
            biased;
            r = bus.recv() => {
                let f = r.context("receiving from the CAN bus")?;
                if device.on_frame(&f) {
                    return Ok(true);
                }
            }
            () = &mut expired => return Ok(false),
        }
    }
}

/// Real time: takes every frame already received, without waiting.
async fn drain(bus: &PlantBus, device: &mut Device) -> anyhow::Result<()> {
    loop {
        tokio::select! {
            biased;
            r = bus.recv() => {
                let f = r.context("receiving from the CAN bus")?;
                device.on_frame(&f);
            }
            () = std::future::ready(()) => return Ok(()),
        }
    }
}
