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
//!
//! [`run`] is the run's steps in order: the links made (`links`), the processes started on them
//! in the order the bus needs (`procs`), the run followed until the plant ends (`follow`:
//! truth link, bus, children in one loop), then its end in order and its last records
//! (`finish`).

use std::path::PathBuf;

use bench::board::Timing;
use bench::judge::Summary;
use bench::record::McapSink;
use plant_sim::device::link;
use plant_sim::device::{DeviceEvent, DeviceStats};
use plant_sim::{ScenarioFile, Truth};
use protocols::time::SimTime;

use follow::Follow;
use links::Links;
use procs::Procs;

mod child;
mod finish;
mod follow;
pub mod gateway;
mod lines;
mod links;
mod observe;
mod procs;
mod records;
mod text;

pub use procs::sibling_exe;
pub use records::{BusCounts, NmeaCounts};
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
    /// Lockstep: a round trip after every plant step (`plant-sim --per-step`), not only at the
    /// instants something crosses the bus.
    pub per_step: bool,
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
    let mut links = Links::open(setup).await?;
    let plant_args = procs::plant_args(setup, &links);
    // A hosting plant goes first: the bus address is the first record on its truth link, and
    // it waits for the board and the bench to join before its first frame.
    let hosting_plant = if links.plant_hosts {
        Some(procs::host_bus(setup, &mut links, plant_args.clone()).await?)
    } else {
        None
    };
    // The bench's member. On a bus the plant hosts it joins last (the plant waits for it), once
    // the board and the gateway are up.
    let monitor = if links.plant_hosts {
        None
    } else {
        Some(links.join().await?)
    };
    let mut gateway = procs::start_gateway(setup, &links)?;
    let mut board = procs::start_board(setup, &mut links)?;
    procs::wait_members(&links, &mut board, &mut gateway).await?;
    procs::wait_gateway_up(setup, &links, &mut gateway).await?;
    let monitor = match monitor {
        Some(m) => m,
        None => links.join().await?,
    };
    let (plant, truth_link) = match hosting_plant {
        Some(p) => p,
        None => procs::join_bus(setup, &links, plant_args).await?,
    };
    let mut procs = Procs {
        plant,
        board,
        gateway,
    };

    let mut follow = Follow::new(setup, sink, monitor, truth_link, &procs)?;
    follow.until_plant_ends(&mut procs, sink).await?;
    let ended = finish::end(setup, &mut links, procs, &mut follow, sink).await?;
    finish::outcome(setup, &links, follow, ended, sink)
}
