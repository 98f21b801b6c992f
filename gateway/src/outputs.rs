//! Where every input's traffic goes: Zenoh (telemetry with the configured congestion control,
//! `Drop` by default; commands and acknowledgements always `Block`; stamped with the source's
//! clock or the receive time), and the recording's channels: the MCAP recorder's queue and the
//! Foxglove output ([`Records`]).
//!
//! Each input task owns a [`Sink`] (its own caches of declared publishers and MCAP channels);
//! they share the session, the recorder queue and the health through [`Outputs`].

use crate::foxglove::Foxglove;
use crate::health::Health;
use crate::health::Limit;
use crate::keys::{self, Keys};
use crate::link::LinkFrame;
use crate::logs::layout;
use crate::mavjson::{self, Catalogue};
use crate::recorder::{ChannelKind, ChannelSpec, Record, RecorderTx};
use crate::topics;
use std::collections::HashMap;
use std::sync::{Arc, LazyLock, OnceLock};
use std::time::Duration;
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::CongestionControl;
use zenoh::time::{NTP64, Timestamp};

/// Shared by every input.
#[derive(Clone)]
pub struct Outputs {
    /// The Zenoh session, once open (opening is retried in the background; recording does not
    /// wait for it).
    pub session: Arc<OnceLock<zenoh::Session>>,
    /// Key builder.
    pub keys: Keys,
    /// The recording's channels: to MCAP, to Foxglove.
    pub records: Records,
    /// Health.
    pub health: Health,
    /// MAVLink definitions.
    pub catalogue: Arc<Catalogue>,
    /// Congestion control of the telemetry (`[output.zenoh] telemetry`).
    pub telemetry: CongestionControl,
    /// Bounds on publishers, channels and sources (`[limits]`).
    pub limits: crate::config::Limits,
}

/// Where the recording's channels go: the MCAP recorder's queue and the Foxglove output, each
/// if configured. Every record of the MCAP reaches Foxglove too, on the same topic and schema.
#[derive(Clone, Default)]
pub struct Records {
    /// The recorder's queue (`[output.mcap]`).
    pub mcap: Option<RecorderTx>,
    /// The Foxglove WebSocket (`[output.foxglove]`).
    pub foxglove: Option<Arc<Foxglove>>,
}

impl Records {
    /// Whether anything takes records (else producers need not build them).
    pub fn is_on(&self) -> bool {
        self.mcap.is_some() || self.foxglove.is_some()
    }

    /// One record to each.
    pub fn send(&self, r: Record) {
        if let Some(f) = &self.foxglove {
            f.log(r.channel.as_ref().into(), r.log_ns, &r.data);
        }
        if let Some(m) = &self.mcap {
            m.send(r);
        }
    }
}

/// The time attachment carried by every sample: `{"t_ns": stamp, "clock": "source"|"receive",
/// "rx_ns": receive time}`.
pub(crate) fn time_attachment(time_ns: u64, source: bool, rx_ns: u64) -> Vec<u8> {
    format!(
        "{{\"t_ns\":{time_ns},\"clock\":\"{}\",\"rx_ns\":{rx_ns}}}",
        if source { "source" } else { "receive" }
    )
    .into_bytes()
}

/// How a sample travels on Zenoh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// Telemetry: `[output.zenoh] telemetry` decides (dropped under congestion by default).
    Telemetry,
    /// Commands and acknowledgements: never dropped (`Block`), in order with the telemetry.
    Command,
}

impl Class {
    /// MAVLink's command messages (COMMAND_INT, COMMAND_LONG, COMMAND_ACK, COMMAND_CANCEL)
    /// are [`Class::Command`]; every other message is telemetry.
    pub fn of_mavlink(msgid: u32) -> Class {
        match msgid {
            75..=77 | 80 => Class::Command,
            _ => Class::Telemetry,
        }
    }
}

/// The MCAP channel of refused frames: each a JSON object with the link, the reason and the
/// frame's bytes (hex), so they are kept for inspection and never mistaken for genuine traffic.
static REFUSED_CHANNEL: LazyLock<Arc<ChannelSpec>> = LazyLock::new(|| {
    Arc::new(ChannelSpec {
        topic: topics::MAVLINK_REFUSED.into(),
        kind: ChannelKind::Json(
            "gateway.RefusedFrame".into(),
            Arc::from(
                serde_json::json!({
                    "$schema": "https://json-schema.org/draft/2020-12/schema",
                    "title": "gateway.RefusedFrame",
                    "description": "A MAVLink frame the gateway refused: not published, not routed",
                    "type": "object",
                    "properties": {
                        "link": {"type": "string"},
                        "reason": {"type": "string"},
                        "sysid": {"type": "integer"},
                        "compid": {"type": "integer"},
                        "msgid": {"type": "integer"},
                        "frame": {"type": "string", "description": "the bytes, hex"},
                    },
                    "required": ["link", "reason", "sysid", "compid", "msgid", "frame"],
                })
                .to_string()
                .as_str(),
            ),
        ),
    })
});

/// A refused frame as a record of the `/mavlink/refused` channel.
pub fn refused_record(
    link: &str,
    reason: crate::trust::Reason,
    frame: protocols::mavlink::FrameRef<'_>,
    rx_ns: u64,
) -> Record {
    let h = frame.header();
    let json = serde_json::json!({
        "link": link,
        "reason": reason.as_str(),
        "sysid": h.sysid,
        "compid": h.compid,
        "msgid": frame.msgid(),
        "frame": hex::encode(frame.as_bytes()),
    });
    Record {
        channel: REFUSED_CHANNEL.clone(),
        log_ns: rx_ns,
        publish_ns: rx_ns,
        data: json.to_string().into_bytes(),
    }
}

/// One input's handle on the outputs.
pub struct Sink {
    out: Outputs,
    link: String,
    publishers: HashMap<String, zenoh::pubsub::Publisher<'static>>,
    mav_channels: HashMap<u32, Arc<ChannelSpec>>,
    other_channels: HashMap<String, Arc<ChannelSpec>>,
    raw_channel: Arc<ChannelSpec>,
    json: Vec<u8>,
    raw_mavlink: Encoding,
}

impl Sink {
    /// A sink for input `link`, whose raw traffic goes to MCAP topic `raw_topic` in
    /// `raw_encoding`.
    pub fn new(out: Outputs, link: &str, raw_topic: String, raw_encoding: &'static str) -> Sink {
        Sink {
            out,
            link: link.into(),
            publishers: HashMap::new(),
            mav_channels: HashMap::new(),
            other_channels: HashMap::new(),
            raw_channel: Arc::new(ChannelSpec {
                topic: raw_topic,
                kind: ChannelKind::Raw(raw_encoding),
            }),
            json: Vec::with_capacity(1024),
            raw_mavlink: Encoding::from(keys::RAW_MAVLINK_ENCODING),
        }
    }

    /// The shared outputs.
    pub fn outputs(&self) -> &Outputs {
        &self.out
    }

    /// JSON channels this input made in the recording.
    fn channels(&self) -> usize {
        self.mav_channels.len() + self.other_channels.len()
    }

    #[allow(clippy::too_many_arguments)]
    fn put(
        &mut self,
        key: &str,
        payload: ZBytes,
        encoding: Encoding,
        time_ns: u64,
        source: bool,
        rx_ns: u64,
        class: Class,
    ) {
        let Some(session) = self.out.session.get() else {
            return;
        };
        let ts = Timestamp::new(
            NTP64::from(Duration::from_nanos(time_ns)),
            session.zid().into(),
        );
        if class == Class::Command {
            // Commands and their acknowledgements are never dropped under congestion: the put
            // waits for room. Same priority as the telemetry, so a subscriber still gets the
            // link's frames in their order (a higher priority would let an ACK overtake).
            let r = session
                .put(key, payload)
                .encoding(encoding)
                .timestamp(ts)
                .attachment(time_attachment(time_ns, source, rx_ns))
                .congestion_control(CongestionControl::Block)
                .wait();
            self.count_put(key, r);
            return;
        }
        if !self.publishers.contains_key(key)
            && self.publishers.len() >= self.out.limits.zenoh_publishers
        {
            // Every publisher this input may declare is declared: put without one (the
            // sample goes out, nothing more is held for the key).
            let r = session
                .put(key, payload)
                .encoding(encoding)
                .timestamp(ts)
                .attachment(time_attachment(time_ns, source, rx_ns))
                .congestion_control(self.out.telemetry)
                .wait();
            self.out.health.over_limit(Limit::ZenohPublishers, 1);
            self.count_put(key, r);
            return;
        }
        if !self.publishers.contains_key(key) {
            match session
                .declare_publisher(key.to_owned())
                .congestion_control(self.out.telemetry)
                .wait()
            {
                Ok(p) => {
                    self.publishers.insert(key.to_owned(), p);
                }
                Err(e) => {
                    let msg = format!("declaring {key}: {e}");
                    self.out.health.publisher(|p| {
                        p.errors += 1;
                        p.last_error = Some(msg);
                    });
                    return;
                }
            }
        }
        let p = &self.publishers[key];
        let r = p
            .put(payload)
            .encoding(encoding)
            .timestamp(ts)
            .attachment(time_attachment(time_ns, source, rx_ns))
            .wait();
        self.count_put(key, r);
    }

    fn count_put(&self, key: &str, r: zenoh::Result<()>) {
        match r {
            Ok(()) => self.out.health.publisher(|p| p.samples += 1),
            Err(e) => {
                let msg = format!("{key}: {e}");
                self.out.health.publisher(|p| {
                    p.errors += 1;
                    p.last_error = Some(msg);
                })
            }
        }
    }

    fn record(&self, channel: Arc<ChannelSpec>, log_ns: u64, publish_ns: u64, data: Vec<u8>) {
        self.out.records.send(Record {
            channel,
            log_ns,
            publish_ns,
            data,
        });
    }

    /// One MAVLink frame: raw and decoded, to Zenoh (BlueOS keys) and MCAP.
    pub fn mavlink(&mut self, f: &LinkFrame<'_>) {
        let raw = f.frame.as_bytes();
        let t = f.time_ns();
        let source = f.source_ns.is_some();
        let keys = self.out.keys.clone();
        let class = Class::of_mavlink(f.frame.msgid());
        self.put(
            &keys.mavlink_raw_out(),
            ZBytes::from(raw.to_vec()),
            self.raw_mavlink.clone(),
            t,
            source,
            f.rx_ns,
            class,
        );
        self.record(self.raw_channel.clone(), f.rx_ns, t, raw.to_vec());
        let Some(m) = &f.message else {
            return;
        };
        let mut json = std::mem::take(&mut self.json);
        json.clear();
        mavjson::write_json(f.frame, m, &mut json);
        let h = f.frame.header();
        let payload = ZBytes::from(json.clone());
        self.put(
            &keys.mavlink_out(),
            payload.clone(),
            Encoding::APPLICATION_JSON,
            t,
            source,
            f.rx_ns,
            class,
        );
        self.put(
            &keys.mavlink_message(h.sysid, h.compid, m.name()),
            payload,
            Encoding::APPLICATION_JSON,
            t,
            source,
            f.rx_ns,
            class,
        );
        let id = f.frame.msgid();
        let ch = match self.mav_channels.get(&id) {
            Some(c) => c.clone(),
            None if self.channels() >= self.out.limits.mcap_channels => {
                // Kept raw only (the raw channel has the frame already).
                self.out.health.over_limit(Limit::McapChannels, 1);
                self.json = json;
                return;
            }
            None => {
                let schema: Arc<str> = self
                    .out
                    .catalogue
                    .get(id)
                    .map(|i| Arc::from(i.schema.as_str()))
                    .unwrap_or_else(|| Arc::from("{}"));
                let c = Arc::new(ChannelSpec {
                    topic: topics::mavlink(m.name()),
                    kind: ChannelKind::Json(layout::mavlink_schema_name(m.name()), schema),
                });
                self.mav_channels.insert(id, c.clone());
                c
            }
        };
        self.record(ch, f.rx_ns, t, json.clone());
        self.json = json;
    }

    /// A frame the link's gate refused: only to the MCAP's `/mavlink/refused` channel.
    pub fn refused(&self, f: &LinkFrame<'_>, reason: crate::trust::Reason) {
        self.out
            .records
            .send(refused_record(&self.link, reason, f.frame, f.rx_ns));
    }

    /// A raw record of this input (CAN frame line, NMEA sentence) to MCAP and to `key`.
    pub fn raw(
        &mut self,
        key: &str,
        encoding: &'static str,
        data: &[u8],
        time_ns: u64,
        source: bool,
        rx_ns: u64,
    ) {
        self.put(
            key,
            ZBytes::from(data.to_vec()),
            Encoding::from(encoding),
            time_ns,
            source,
            rx_ns,
            Class::Telemetry,
        );
        self.record(self.raw_channel.clone(), rx_ns, time_ns, data.to_vec());
    }

    /// A decoded JSON message on `key`, logged on MCAP `topic` with the given schema.
    #[allow(clippy::too_many_arguments)]
    pub fn json(
        &mut self,
        key: &str,
        topic: &str,
        schema_name: &str,
        schema: impl FnOnce() -> String,
        json: &[u8],
        time_ns: u64,
        source: bool,
        rx_ns: u64,
    ) {
        self.put(
            key,
            ZBytes::from(json.to_vec()),
            Encoding::APPLICATION_JSON,
            time_ns,
            source,
            rx_ns,
            Class::Telemetry,
        );
        if !self.out.records.is_on() {
            return;
        }
        let ch = match self.other_channels.get(topic) {
            Some(c) => c.clone(),
            None if self.channels() >= self.out.limits.mcap_channels => {
                self.out.health.over_limit(Limit::McapChannels, 1);
                return;
            }
            None => {
                let c = Arc::new(ChannelSpec {
                    topic: topic.to_owned(),
                    kind: ChannelKind::Json(schema_name.to_owned(), Arc::from(schema().as_str())),
                });
                self.other_channels.insert(topic.to_owned(), c.clone());
                c
            }
        };
        self.record(ch, rx_ns, time_ns, json.to_vec());
    }

    /// The input's name.
    pub fn link(&self) -> &str {
        &self.link
    }
}

#[cfg(test)]
mod tests {
    use super::Class;
    use mavlink::MessageData;
    use mavlink::dialects::common as c;

    #[test]
    fn commands_and_acks_are_the_command_class_and_telemetry_is_not() {
        for id in [
            c::COMMAND_LONG_DATA::ID,
            c::COMMAND_INT_DATA::ID,
            c::COMMAND_ACK_DATA::ID,
            c::COMMAND_CANCEL_DATA::ID,
        ] {
            assert_eq!(Class::of_mavlink(id), Class::Command, "id {id}");
        }
        for id in [
            c::HEARTBEAT_DATA::ID,
            c::ATTITUDE_DATA::ID,
            c::STATUSTEXT_DATA::ID,
            c::SYSTEM_TIME_DATA::ID,
            53200, // SALVAGE_TELEMETRY
        ] {
            assert_eq!(Class::of_mavlink(id), Class::Telemetry, "id {id}");
        }
    }
}
