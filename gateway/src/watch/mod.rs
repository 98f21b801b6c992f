//! `gateway watch`: the live values and alarms of every board and gateway seen on Zenoh, as a
//! plain-text table for the surface crew.
//!
//! Sans-IO: [`Watch`] is fed the samples the driver receives (`key`, payload, receive time) and
//! the liveliness changes of the gateways' tokens; [`Watch::alarms`] says what holds at a given
//! time, [`Watch::render`] draws the table for it as a `String` without terminal codes (the
//! binary's driver clears the screen between redraws). Nothing here reads a clock.
//!
//! * `model`: the state built from the samples ([`Watch`], [`Telemetry`], [`Rejected`],
//!   [`Seen`]).
//! * `alarms`: the [`Alarm`]s of the model at a given time.
//! * `render`: the terminal table.
//! * `page`: the browser dashboard's JSON snapshot, trends and alarm acknowledgements
//!   ([`Page`], [`Snapshot`], [`AlarmAck`]).
//!
//! Dependencies run one way: `render` and `page` use `alarms` and `model`, `alarms` uses
//! `model`, `model` uses none of them; `render` and `page` never use each other.
//!
//! What it reads:
//! * `mavlink/out` (mavlink2rest JSON, [`crate::mavjson`]): every MAVLink component by
//!   `header.system_id/component_id`; `SALVAGE_TELEMETRY` (depth, depth rate, target, pitch,
//!   pitch rate, gas volume, valves, phase, the `SALVAGE_ALARM` bitmask, written by the mavlink
//!   crate's serde as the flag names joined by ` | ` and parsed back here by the same serde),
//!   `HEARTBEAT` (system status) and `STATUSTEXT` (severity and text).
//! * `gateway/<name>/status` ([`crate::health::Status`] JSON) and the liveliness tokens
//!   `gateway/<name>/alive`.
//! * `can/<bus>/<Message>`: the decoded signals, latest value of each message.
//!
//! Alarms: every `SALVAGE_ALARM` flag set; a component with no sample for more than
//! [`STALE_AFTER_NS`]; a heartbeat lost for [`HEARTBEAT_LOST_NS`]; a board reporting
//! `MAV_STATE_CRITICAL` or `MAV_STATE_EMERGENCY`; a gateway whose token went away or whose
//! status stopped; an input link down or a forwarding endpoint not connected; a recorder error.

mod alarms;
mod model;
mod page;
mod render;

pub use alarms::{Alarm, HEARTBEAT_LOST_NS, Level, STALE_AFTER_NS, STATUS_STALE_MIN_NS};
pub use model::{Rejected, STATUSTEXT_LINES, Seen, Telemetry, Watch};
pub use page::{
    ASCENT_LIMIT_M_S, AlarmAck, PITCH_LIMIT_DEG, Page, Point, Snapshot, TREND_SPAN_NS,
    TREND_STEP_NS,
};

/// Samples the unit tests of the submodules share.
#[cfg(test)]
mod fixtures {
    pub(super) const T0: u64 = 1_765_000_000_000_000_000;

    pub(super) fn telemetry_json(alarms: &str, depth: &str) -> String {
        format!(
            r#"{{"header":{{"system_id":1,"component_id":1,"sequence":3,"message_id":53200}},
            "message":{{"type":"SALVAGE_TELEMETRY","time_boot_ms":1000,"depth":{depth},
            "depth_rate":-0.25,"target_depth":5.0,"pitch":0.1,"pitch_rate":-0.01,
            "gas_volume":1.5,"fill_valve":0.5,"dump_valve":0.0,"sliding":0.0,
            "alarms":"{alarms}","phase":{{"type":"SALVAGE_PHASE_ASCEND"}}}}}}"#
        )
    }

    pub(super) fn statustext_json(t: &str) -> String {
        format!(
            r#"{{"header":{{"system_id":1,"component_id":1,"sequence":0,"message_id":253}},
            "message":{{"type":"STATUSTEXT","severity":{{"type":"MAV_SEVERITY_WARNING"}},
            "text":"{t}","id":0,"chunk_seq":0}}}}"#
        )
    }
}
