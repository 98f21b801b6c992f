//! What `bench run` writes to its MCAP log beside `bench sim`'s topics, and the counts it
//! reports.

use bench::board;
use bench::controller::Phase;
use plant_sim::device::DeviceStats;
use plant_sim::device::link::Timing;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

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

/// A phase change the board reported on the bus (`/hil/phase`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
pub struct PhaseRecord {
    /// Plant time of the Sync before the status frame.
    pub time: SimTime,
    /// The phase before.
    pub from: Phase,
    /// The phase now.
    pub to: Phase,
}

/// Topics `bench run` adds to the `bench sim` ones.
pub mod topics {
    /// Every CAN frame the bench saw.
    pub const CAN_FRAMES: &str = "/can/frames";
    /// Valve commands seen on the bus.
    pub const COMMAND: &str = "/hil/command";
    /// The plant's device events (fail-safe).
    pub const DEVICE_EVENTS: &str = "/plant/device";
    /// The board's phase changes, from its `ControllerStatus` frames.
    pub const PHASE: &str = "/hil/phase";
    /// The run's timing figures and counts, once at the end.
    pub const TIMING: &str = "/hil/timing";
}

/// The end-of-run record on [`topics::TIMING`].
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct TimingRecord {
    /// Lockstep or real time.
    pub mode: board::Timing,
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
    pub radio: Option<super::gateway::RadioCounts>,
}
