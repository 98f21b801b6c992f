//! `bench run`: one hardware-in-the-loop run. The plant (`plant-sim`) and the controller board
//! (`bench controller`, or a real board) are separate processes that talk only over CAN and
//! serial; the bench makes the links, starts the processes, listens on the bus as one more
//! member, takes the ground truth from the plant's truth link (plant_sim::device::link), judges
//! it as `bench sim` does and writes one MCAP log.
//!
//! Links in virtual mode: a [`transport::VirtualBus`] on 127.0.0.1 (ephemeral port; kernel
//! `vcan0` is used instead where it exists), and pty pairs for the board's serial lines (the
//! NMEA backup line and the MAVLink radio). With `--can` (and `--mavlink`, `--nmea`) the board
//! is real and no virtual controller starts. With `--gateway` the telemetry gateway is the
//! surface end of the radio and one more member of the bus ([`gateway`]).

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, bail};
use bench::controller::{ControlOutput, ControllerEvent, Detector, Estimate, Phase};
use bench::judge::{Judge, Summary};
use bench::record::McapSink;
use bench::sim::Sink;
use plant_sim::device::link::{Decoder, Record, Report, Timing};
use plant_sim::device::{DeviceEvent, DeviceEventKind, DeviceStats};
use plant_sim::{ScenarioFile, Truth};
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages};
use protocols::sensor::Reading;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tokio::io::AsyncReadExt;
use tokio::net::TcpListener;
use tokio::process::{Child, Command};
use transport::{CanBus, CanInterface, LocalMember, Pty, VirtualBus};

pub mod gateway;

/// How plant and board keep time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The plant waits for the board's command after every step.
    Lockstep,
    /// The plant steps at 1 kHz on the wall clock.
    Realtime,
}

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
    /// Timing mode.
    pub mode: Mode,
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

/// What the bench saw on the bus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BusCounts {
    /// Frames received by the bench's member.
    pub frames: u64,
    /// Sensor frames.
    pub sensor_frames: u64,
    /// Sync frames.
    pub syncs: u64,
    /// Valve commands.
    pub commands: u64,
    /// Controller status frames.
    pub statuses: u64,
    /// Heartbeats (any node).
    pub heartbeats: u64,
    /// Frames that did not decode.
    pub undecodable: u64,
    /// Frames the virtual bus dropped for the bench's member (it did not keep up).
    pub dropped_for_bench: u64,
    /// Frames the virtual bus dropped for any member.
    pub dropped_total: u64,
    /// Gaps in the plant's sensor sequence counters (frames lost before the bench).
    pub sensor_seq_gaps: u64,
    /// Members of a bus hosted by the plant or the bench that had not read it to its end when
    /// it closed (their logs may lack the last frames).
    #[serde(default)]
    pub unclosed_members: u64,
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The verdict.
    pub summary: Summary,
    /// Ground truth at the recording rate.
    pub truth: Vec<Truth>,
    /// The plant's wall-clock figures.
    pub timing: Timing,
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
            board_texts: &self.board_texts,
        }
    }
}

/// One CAN frame as logged on `/can/frames`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FrameRecord {
    /// Bench time base: the plant time of the last Sync.
    pub time: SimTime,
    /// 11-bit identifier.
    pub id: u32,
    /// Payload, hex.
    pub data: String,
    /// The catalogue message's name and signals, when it decodes.
    pub decoded: Option<String>,
}

/// A valve command as the bench saw it on the bus (`/hil/command`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
pub struct CommandRecord {
    /// Plant time of the Sync it answered.
    pub time: SimTime,
    /// The set-points.
    pub command: ValveCommand,
    /// The board's phase from its last status frame.
    pub phase: Phase,
}

/// Topics `bench run` adds to the `bench sim` ones.
pub mod topics {
    /// Every CAN frame the bench saw.
    pub const CAN_FRAMES: &str = "/can/frames";
    /// Valve commands seen on the bus.
    pub const COMMAND: &str = "/hil/command";
    /// The plant's device events (fail-safe).
    pub const DEVICE_EVENTS: &str = "/plant/device";
    /// The run's timing figures and counts, once at the end.
    pub const TIMING: &str = "/hil/timing";
}

/// The end-of-run record on [`topics::TIMING`].
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct TimingRecord {
    /// Timing mode.
    pub mode: Mode,
    /// The plant's wall-clock figures.
    pub timing: Timing,
    /// The plant's counts.
    pub device: DeviceStats,
    /// The bus as the bench saw it.
    pub bus: BusCounts,
    /// The NMEA line at the board's end.
    pub nmea: NmeaCounts,
    /// With `--gateway`: the board's MAVLink on the radio line and through the gateway.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<gateway::RadioCounts>,
}

fn phase_of(p: messages::Phase) -> Option<Phase> {
    Some(match p {
        messages::Phase::Inflate => Phase::Inflate,
        messages::Phase::Ascend => Phase::Ascend,
        messages::Phase::Hold => Phase::Hold,
        messages::Phase::Schedule => Phase::Schedule,
        messages::Phase::Other(_) => return None,
    })
}

/// What the truth link gives the judge.
enum TruthInput {
    Step(SimTime, plant_sim::model::StateVector),
    Event(plant_sim::Event),
}

/// What the bus gives the judge.
enum BusInput {
    Control(ControlOutput),
    Event(SimTime, ControllerEvent),
}

/// Feeds the judge the truth link's steps and the bus's commands in plant-time order, the
/// order `bench sim` gives them (a step, its plant events, then the board's command at that
/// time), whichever link the bench happens to read ahead: the two are separate sockets, and a
/// phase change judged before or after a step it did not precede would make the verdict
/// depend on the machine's load. Each input waits until the other link has shown that
/// nothing of its own can still come before it.
struct JudgeFeed {
    judge: Judge,
    /// Keyed by the time of the step they came with.
    truth: std::collections::VecDeque<(SimTime, TruthInput)>,
    bus: std::collections::VecDeque<(SimTime, BusInput)>,
    /// The last step's time on the truth link.
    truth_time: Option<SimTime>,
    /// The last Sync's time on the bus.
    bus_time: SimTime,
}

impl JudgeFeed {
    fn new(judge: Judge) -> JudgeFeed {
        JudgeFeed {
            judge,
            truth: Default::default(),
            bus: Default::default(),
            truth_time: None,
            bus_time: SimTime::ZERO,
        }
    }

    fn step(&mut self, t: SimTime, x: plant_sim::model::StateVector) {
        self.truth_time = Some(t);
        self.truth.push_back((t, TruthInput::Step(t, x)));
    }

    fn plant_event(&mut self, e: plant_sim::Event) {
        let key = self.truth_time.unwrap_or(SimTime::ZERO);
        self.truth.push_back((key, TruthInput::Event(e)));
    }

    fn control(&mut self, c: &ControlOutput) {
        self.bus.push_back((c.time, BusInput::Control(*c)));
    }

    fn controller_event(&mut self, t: SimTime, e: &ControllerEvent) {
        self.bus.push_back((t, BusInput::Event(t, *e)));
    }

    fn bus_time(&mut self, t: SimTime) {
        self.bus_time = self.bus_time.max(t);
    }

    fn apply_truth(&mut self) {
        match self.truth.pop_front() {
            Some((_, TruthInput::Step(t, x))) => self.judge.step(t, &x),
            Some((_, TruthInput::Event(e))) => self.judge.plant_event(&e),
            None => {}
        }
    }

    fn apply_bus(&mut self) {
        match self.bus.pop_front() {
            Some((_, BusInput::Control(c))) => self.judge.control(&c),
            Some((_, BusInput::Event(t, e))) => self.judge.controller_event(t, &e),
            None => {}
        }
    }

    /// Judges what can be judged now; with `all` (both links have ended), everything.
    fn release(&mut self, all: bool) {
        loop {
            match (self.truth.front(), self.bus.front()) {
                // A step goes before the board's command at its own time.
                (Some((t, _)), Some((b, _))) => {
                    if t <= b {
                        self.apply_truth()
                    } else {
                        self.apply_bus()
                    }
                }
                // Whatever the bus still brings is at or after its last Sync.
                (Some((t, _)), None) if all || *t <= self.bus_time => self.apply_truth(),
                // Whatever the truth link still brings comes with a later step.
                (None, Some((b, _))) if all || self.truth_time.is_some_and(|tt| tt > *b) => {
                    self.apply_bus()
                }
                _ => return,
            }
        }
    }

    fn finish(mut self, last: &Truth) -> Summary {
        self.release(true);
        self.judge.finish(last)
    }
}

/// The bus member of the bench: the hub's in-process member, or an interface of its own.
enum Monitor {
    Local(LocalMember),
    Bus(CanBus),
}

impl Monitor {
    async fn recv(&self) -> Result<CanFrame, transport::TransportError> {
        match self {
            Monitor::Local(m) => m.recv().await,
            Monitor::Bus(b) => b.recv().await,
        }
    }

    /// The next frame of a member still on the bus; a member gone waits forever.
    async fn recv_opt(m: &Option<Monitor>) -> Result<CanFrame, transport::TransportError> {
        match m {
            Some(m) => m.recv().await,
            None => std::future::pending().await,
        }
    }
}

/// How long a bus the bench hosts waits at the end for its members to read it to its end.
const BUS_CLOSE: Duration = Duration::from_secs(20);

/// At the end of a run, how long the NMEA relay may take to pass the last bytes the plant wrote
/// before the bench counts without them (a guard against a stuck pty, not an expected delay).
const NMEA_DRAIN: Duration = Duration::from_secs(10);

/// Reads the bench's member to the end of a bus that ends in order (the hub closes every
/// member's connection once it has written everything), then drops it so the hub sees it
/// close. Bounded, for a hub that never ends.
async fn read_to_end(
    monitor: &mut Option<Monitor>,
    view: &mut BusView,
    judge: &mut JudgeFeed,
    sink: &mut McapSink,
) {
    if let Some(m) = monitor.as_ref() {
        let deadline = tokio::time::Instant::now() + BUS_CLOSE;
        while let Ok(Ok(f)) = tokio::time::timeout_at(deadline, m.recv()).await {
            view.on_frame(&f, judge, sink);
        }
    }
    *monitor = None;
}

/// Follows the bus: stamps what it sees with the Sync time, feeds the judge the board's
/// commands and phase, and logs every frame.
struct BusView {
    time: SimTime,
    pending: Vec<Reading>,
    phase: Phase,
    command: ValveCommand,
    ctrl_ns: u64,
    /// The commanded depth (what the board's hold event names).
    target_depth: f64,
    /// The true depth from the last truth record (the bus carries no estimate).
    depth: f64,
    counts: BusCounts,
    seq: [catalog::SeqTracker; 8],
    frames_ch: logbook::Channel,
    command_ch: logbook::Channel,
}

impl BusView {
    fn on_frame(&mut self, f: &CanFrame, judge: &mut JudgeFeed, sink: &mut McapSink) {
        self.counts.frames += 1;
        let decoded = catalog::from_frame(f);
        let text = match &decoded {
            Ok(Decoded::Other(m)) => Some(format!("{m:?}")),
            Ok(Decoded::Measurement { measurement, seq }) => {
                Some(format!("{measurement:?} seq {seq}"))
            }
            Ok(Decoded::ValveCommand { command, seq }) => Some(format!("{command:?} seq {seq}")),
            Err(_) => None,
        };
        let record = FrameRecord {
            time: self.time,
            id: f.id().raw(),
            data: f.data().iter().map(|b| format!("{b:02x}")).collect(),
            decoded: text,
        };
        match decoded {
            Ok(Decoded::Measurement { measurement, seq }) => {
                self.counts.sensor_frames += 1;
                let idx = (measurement.sensor() as usize).min(7);
                self.counts.sensor_seq_gaps += u64::from(self.seq[idx].observe(seq));
                self.pending.push(Reading {
                    sampled_at: SimTime::ZERO,
                    value: measurement,
                });
            }
            Ok(Decoded::Other(messages::Message::Sync(s))) => {
                self.counts.syncs += 1;
                self.time = SimTime::from_nanos((s.sim_time * 1e3).round() as u64 * 1_000_000);
                judge.bus_time(self.time);
                for mut r in self.pending.drain(..) {
                    r.sampled_at = self.time;
                    sink.reading(self.time, &r);
                }
            }
            Ok(Decoded::ValveCommand { command, .. }) => {
                self.counts.commands += 1;
                let changed = command != self.command;
                self.command = command;
                // The judge sees the command at the control rate, as `bench sim` shows it each
                // tick (a lockstep board answers every Sync; its ticks fall on this grid).
                if changed || self.time.as_nanos().is_multiple_of(self.ctrl_ns) {
                    judge.control(&ControlOutput {
                        time: self.time,
                        command,
                        phase: self.phase,
                        law_flow: command.net(),
                        estimate: Estimate::default(),
                        depth_ref: f64::NAN,
                        velocity_ref: f64::NAN,
                        sigma: f64::NAN,
                    });
                }
                if changed {
                    sink.write(
                        self.command_ch,
                        self.time,
                        &CommandRecord {
                            time: self.time,
                            command,
                            phase: self.phase,
                        },
                    );
                }
            }
            Ok(Decoded::Other(messages::Message::ControllerStatus(st))) => {
                self.counts.statuses += 1;
                if let Some(p) = phase_of(st.phase)
                    && p != self.phase
                {
                    // The board's events reach the bench as phase changes on its status frame
                    // (the MAVLink STATUSTEXT carries them too); the detector is not on the bus.
                    let ev = match (self.phase, p) {
                        (Phase::Inflate, Phase::Ascend | Phase::Hold) => {
                            Some(ControllerEvent::BreakoutDetected {
                                by: Detector::HeaveAcceleration,
                                depth: self.depth,
                            })
                        }
                        (_, Phase::Hold) => Some(ControllerEvent::HoldStarted {
                            depth: self.target_depth,
                        }),
                        _ => None,
                    };
                    sink.log_line(
                        self.time,
                        2,
                        "board",
                        format!("phase {:?} -> {p:?}", self.phase),
                    );
                    self.phase = p;
                    if let Some(e) = ev {
                        judge.controller_event(self.time, &e);
                        if matches!(e, ControllerEvent::HoldStarted { .. }) {
                            sink.controller_event(self.time, &e);
                        }
                    }
                }
            }
            Ok(Decoded::Other(
                messages::Message::PlantHeartbeat(_)
                | messages::Message::ControllerHeartbeat(_)
                | messages::Message::GatewayHeartbeat(_),
            )) => self.counts.heartbeats += 1,
            Ok(Decoded::Other(_)) => {}
            Err(_) => self.counts.undecodable += 1,
        }
        sink.write(self.frames_ch, record.time, &record);
    }
}

/// The sibling executable `name` next to this one (cargo puts every binary of a workspace in
/// one folder).
pub fn sibling_exe(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the bench executable")?;
    let dir = me.parent().context("the bench executable has no folder")?;
    // Test and bench binaries live one level down, in deps/.
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "{name} not found next to {}: build it (cargo build --release -p {name})",
        me.display()
    )
}

/// Kernel vcan where there is one, else `None` (then the userspace hub serves).
fn kernel_vcan() -> Option<String> {
    transport::SocketCanBus::open("vcan0")
        .ok()
        .map(|_| "socketcan:vcan0".to_string())
}

fn spawn(exe: &Path, args: &[String], what: &str) -> anyhow::Result<Child> {
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {what} ({})", exe.display()))
}

/// What crossed the NMEA line, as the board's end receives it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct NmeaCounts {
    /// Bytes relayed.
    pub bytes: u64,
    /// Sentences that arrived whole with a good checksum.
    pub sentences: u64,
    /// Sentences dropped for a bad checksum.
    pub bad_checksum: u64,
    /// Sentences dropped as malformed or cut short.
    pub malformed: u64,
}

/// Copies the bytes of one pty master to another (the NMEA line: the plant's end to the
/// board's end), decoding them on the way to count what arrives intact. Ends when `stop` is
/// set and the line has been quiet.
async fn pipe(from: Pty, to: Pty, counts: std::sync::Arc<std::sync::Mutex<NmeaCounts>>) {
    let (mut a, mut b) = (from, to);
    // Reading and counting never wait for the board's end: a board that has stopped reading
    // (it ends on the plant's Stopping heartbeat, which can overtake the bench's relay now that
    // the bench is off the lockstep path) must not stop the count of what the plant sent.
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Vec<u8>>();
    let reader = async move {
        let mut buf = [0u8; 4096];
        let mut d = protocols::nmea::Decoder::new();
        loop {
            match a.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    d.push(&buf[..n]);
                    while d.next_sentence().is_some() {}
                    let st = *d.stats();
                    if let Ok(mut c) = counts.lock() {
                        c.bytes += n as u64;
                        c.sentences = st.decoded;
                        c.bad_checksum = st.bad_checksum;
                        c.malformed = st.malformed;
                    }
                    if tx.send(buf[..n].to_vec()).is_err() {
                        return;
                    }
                }
            }
        }
    };
    let writer = async move {
        while let Some(bytes) = rx.recv().await {
            if tokio::io::AsyncWriteExt::write_all(&mut b, &bytes)
                .await
                .is_err()
            {
                // The board's end is gone: keep draining so the reader goes on counting.
                while rx.recv().await.is_some() {}
                return;
            }
        }
    };
    tokio::join!(reader, writer);
}

/// Reads (and counts) what the board sends on its telemetry line until the line closes,
/// keeping its `STATUSTEXT`s.
async fn drain_reader(
    mut port: impl tokio::io::AsyncRead + Unpin,
    count: std::sync::Arc<std::sync::atomic::AtomicU64>,
    texts: std::sync::Arc<std::sync::Mutex<bench::board::telemetry::StatusTexts>>,
) {
    let mut buf = [0u8; 4096];
    loop {
        match port.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => {
                count.fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
                if let Ok(mut t) = texts.lock() {
                    t.push(&buf[..n]);
                }
            }
        }
    }
}

async fn wait_child(c: &mut Option<Child>) -> std::io::Result<std::process::ExitStatus> {
    match c {
        Some(c) => c.wait().await,
        None => std::future::pending().await,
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
            None if setup.mode == Mode::Lockstep => (None, String::new(), true),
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
    plant_args.push(match setup.mode {
        Mode::Lockstep => "--lockstep".into(),
        Mode::Realtime => "--realtime".into(),
    });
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
        args.push(match setup.mode {
            Mode::Lockstep => "--lockstep".into(),
            Mode::Realtime => "--realtime".into(),
        });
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
    let mut view = BusView {
        time: SimTime::ZERO,
        pending: Vec::new(),
        phase: Phase::Inflate,
        command: ValveCommand::CLOSED,
        ctrl_ns: ((1e9 / file.controller.rate).round() as u64).max(1),
        target_depth: file.scenario.target_depth,
        depth: file.scenario.seabed_depth,
        counts: BusCounts::default(),
        seq: [catalog::SeqTracker::new(); 8],
        frames_ch: sink.channel::<FrameRecord>(topics::CAN_FRAMES, "salvage.CanFrame")?,
        command_ch: sink.channel::<CommandRecord>(topics::COMMAND, "salvage.HilCommand")?,
    };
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
                gateway_died_at = Some(view.time);
                eprintln!(
                    "warning: the gateway exited during the run at {} ({st}): its Zenoh and MCAP, and the board's MAVLink the judge reads through it, end there; its output: {}",
                    view.time,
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
                        view.time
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
                                view.depth = t.depth;
                                truth.push(t);
                                sink.truth(&t);
                            }
                            Report::Event(e) => {
                                sink.plant_event(&e);
                                judge.plant_event(e);
                            }
                            Report::Device(e) => {
                                sink.write(device_ch, e.time, &e);
                                let msg = match e.kind {
                                    DeviceEventKind::FailSafeEngaged { .. } => "fail-safe: no valve command for 500 ms, both valves closed",
                                    DeviceEventKind::FailSafeCleared => "fail-safe cleared: valve commands again",
                                };
                                sink.log_line(e.time, 4, "plant", msg.into());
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
    let mut summary = judge.finish(&last);
    // The detector is not on the bus: the breakout time is the board's phase change.
    summary.detected_by = None;
    truth.push(last);
    sink.truth(&last);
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
        board_texts: board_texts
            .lock()
            .map(|t| t.texts().to_vec())
            .unwrap_or_default(),
        gateway,
    })
}

async fn wait_gateway(
    g: &mut Option<gateway::Gateway>,
) -> std::io::Result<std::process::ExitStatus> {
    match g {
        Some(g) => g.exited().await,
        None => std::future::pending().await,
    }
}

/// The gateway's part of the run as lines for the terminal.
pub fn gateway_text(o: &Outcome) -> Option<String> {
    let g = o.gateway.as_ref()?;
    let mut s = String::new();
    if let Some(t) = g.died_at {
        s += &format!(
            "gateway DIED during the run at {t} ({}): the surface view stops there\n",
            g.exit
        );
    } else if g.killed {
        s += &format!(
            "gateway did not stop on SIGTERM and was killed ({})\n",
            g.exit
        );
    } else {
        s += &format!("gateway stopped on SIGTERM: {}\n", g.exit);
    }
    if let Some(r) = &g.radio {
        s += &format!(
            "gateway MAVLink: {} frames forwarded to the bench{}\n",
            r.forwarded_frames,
            match g.all_forwarded {
                Some(true) => format!(
                    ", every one of the {} the board sent; {} from the gateway to the board",
                    r.board_frames, r.to_board_frames
                ),
                Some(false) => format!(
                    " of the {} the board sent (NOT all: the STATUSTEXTs may be incomplete; {} bytes dropped on the relay); {} from the gateway to the board",
                    r.board_frames, r.relay_dropped_bytes, r.to_board_frames
                ),
                None => String::new(),
            }
        );
    }
    s += &format!(
        "gateway files: config {}, output {}",
        g.config.display(),
        g.log.display()
    );
    if g.mcap.is_empty() {
        s += ", no MCAP file";
    }
    for m in &g.mcap {
        s += &format!(", MCAP {}", m.display());
    }
    Some(s)
}

/// The timing figures as lines for the terminal.
pub fn timing_text(o: &Outcome) -> String {
    let t = &o.timing;
    let ms = |ns: u64| ns as f64 * 1e-6;
    let mut s = format!(
        "{:.1} s simulated in {:.2} s wall: {:.1} x real time, {} steps judged\n",
        o.summary.duration, t.wall_seconds, t.speed, o.steps
    );
    s += &format!(
        "step execution p50/p99/max: {:.4}/{:.4}/{:.4} ms\n",
        ms(t.step_exec.p50),
        ms(t.step_exec.p99),
        ms(t.step_exec.max)
    );
    if t.realtime {
        s += &format!(
            "sensor frame send jitter p50/p99/max: {:.4}/{:.4}/{:.4} ms, overruns {}\n",
            ms(t.send_jitter.p50),
            ms(t.send_jitter.p99),
            ms(t.send_jitter.max),
            t.overruns
        );
    } else {
        s += &format!(
            "lockstep round trip p50/p99/max: {:.4}/{:.4}/{:.4} ms, answer timeouts {}\n",
            ms(t.round_trip.p50),
            ms(t.round_trip.p99),
            ms(t.round_trip.max),
            t.answer_timeouts
        );
    }
    s += &format!(
        "bus: {} frames seen ({} sensor, {} sync, {} command, {} status), {} undecodable, {} dropped for the bench, {} dropped in all; fail-safe engaged {} times",
        o.bus.frames,
        o.bus.sensor_frames,
        o.bus.syncs,
        o.bus.commands,
        o.bus.statuses,
        o.bus.undecodable,
        o.bus.dropped_for_bench,
        o.bus.dropped_total,
        o.device.failsafe_engaged
    );
    for e in &o.device_events {
        s += &format!("\nplant at {}: {:?}", e.time, e.kind);
    }
    s += &format!(
        "\nplant links: CAN {} frames lost out, {} lost in, {} error frames counted; NMEA {} sentences ({} intact) in {} bytes ({} lost, {} corrupted)",
        o.device.can_lost_out,
        o.device.can_lost_in,
        o.device.error_frames,
        o.device.nmea_sentences,
        o.device.nmea_intact,
        o.device.nmea_bytes,
        o.device.nmea_bytes_lost,
        o.device.nmea_bytes_corrupted
    );
    s += &format!(
        "\nat the board: NMEA {} sentences arrived intact, {} bad checksum, {} malformed, {} bytes; MAVLink {} bytes from the board",
        o.nmea.sentences, o.nmea.bad_checksum, o.nmea.malformed, o.nmea.bytes, o.mavlink_bytes
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_sim::model::{NX, ix};

    fn step(ms: u64, ascent: f64) -> (SimTime, plant_sim::model::StateVector) {
        let mut x = [0.0; NX];
        x[ix::W] = -ascent;
        (SimTime::from_nanos(ms * 1_000_000), x)
    }

    fn control(ms: u64, phase: Phase) -> ControlOutput {
        ControlOutput {
            time: SimTime::from_nanos(ms * 1_000_000),
            command: ValveCommand::CLOSED,
            phase,
            law_flow: 0.0,
            estimate: Estimate::default(),
            depth_ref: f64::NAN,
            velocity_ref: f64::NAN,
            sigma: f64::NAN,
        }
    }

    /// Steps 1..=100 ms, the fastest ascent at `peak_ms`; the board's commands every 10 ms
    /// from 0, ascending from 50 ms. Fed in the order `order` picks (true: a truth-link
    /// input next), releasing after each input as the run loop does.
    fn judged(peak_ms: u64, mut order: impl FnMut(usize) -> bool) -> Summary {
        let file = ScenarioFile::default();
        let mut feed = JudgeFeed::new(Judge::new(&file));
        let mut truth: std::collections::VecDeque<_> = (1..=100)
            .map(|ms| step(ms, if ms == peak_ms { 0.5 } else { 0.1 }))
            .collect();
        let mut bus: std::collections::VecDeque<_> = (0..=10)
            .map(|k| {
                let ms = k * 10;
                (
                    ms,
                    control(
                        ms,
                        if ms >= 50 {
                            Phase::Ascend
                        } else {
                            Phase::Inflate
                        },
                    ),
                )
            })
            .collect();
        let mut i = 0;
        while !truth.is_empty() || !bus.is_empty() {
            let from_truth = bus.is_empty() || (!truth.is_empty() && order(i));
            if from_truth {
                let (t, x) = truth.pop_front().unwrap();
                feed.step(t, x);
            } else {
                let (ms, c) = bus.pop_front().unwrap();
                feed.bus_time(SimTime::from_nanos(ms * 1_000_000));
                feed.control(&c);
            }
            feed.release(false);
            i += 1;
        }
        feed.finish(&plant_sim::Plant::new(&file).truth())
    }

    #[test]
    fn the_judge_sees_the_phase_of_the_step_whichever_link_is_ahead() {
        for peak in [49, 50, 51, 60] {
            let truth_first = judged(peak, |_| true);
            let bus_first = judged(peak, |_| false);
            let alternating = judged(peak, |i| i % 2 == 0);
            let lumpy = judged(peak, |i| (i / 7) % 3 != 0);
            // The command at 50 ms drives the steps after it (as in `bench sim`).
            let want = if peak > 50 {
                Phase::Ascend
            } else {
                Phase::Inflate
            };
            for s in [&truth_first, &bus_first, &alternating, &lumpy] {
                assert_eq!(s.max_ascent_phase, Some(want), "peak at {peak} ms");
                assert_eq!(
                    s.max_ascent_time,
                    SimTime::from_nanos(peak * 1_000_000).as_secs_f64()
                );
            }
        }
    }
}
