//! `--to zenoh`: each recorded message on the key the live gateway published it on (under the
//! replay prefix unless `--as-live`), with its recorded time as the sample's timestamp; and the
//! replay's own surface: its status, its liveliness token and the queryables that drive it.

use super::control;
use super::engine::Status;
use crate::keys::{self, Keys};
use crate::topics::{self, TopicKind};
use logbook::Message;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::CongestionControl;
use zenoh::time::{NTP64, Timestamp};

/// The keys (and encodings) a recorded message goes out on, as the live gateway sent it:
/// raw frames on the raw keys, decoded MAVLink on `mavlink/out` and its per-message key, CAN
/// signals and NMEA sentences on theirs; refused frames not at all (live never publishes them);
/// the gateway's status on its status key, the crew's alarm acknowledgements on theirs; any other topic as named ([`Keys::recorded`]).
pub fn routes(keys: &Keys, m: &Message) -> Vec<(String, Encoding)> {
    let json = || Encoding::APPLICATION_JSON;
    match topics::parse(&m.channel.topic) {
        TopicKind::MavlinkRaw(_) => vec![(
            keys.mavlink_raw_out(),
            Encoding::from(keys::RAW_MAVLINK_ENCODING),
        )],
        TopicKind::Mavlink(name) => {
            let mut v = vec![(keys.mavlink_out(), json())];
            if let Some((sysid, compid)) = mavlink_source(&m.data) {
                v.push((keys.mavlink_message(sysid, compid, name), json()));
            }
            v
        }
        TopicKind::MavlinkRefused => Vec::new(),
        TopicKind::CanRaw(bus) => vec![(keys.can_raw(bus), Encoding::from(keys::RAW_CAN_ENCODING))],
        TopicKind::Can { bus, message } => vec![(keys.can_message(bus, message), json())],
        TopicKind::NmeaRaw(link) => {
            vec![(keys.nmea_raw(link), Encoding::from(keys::RAW_NMEA_ENCODING))]
        }
        TopicKind::Nmea { talker, sentence } => vec![(keys.nmea(talker, sentence), json())],
        TopicKind::GatewayStatus => {
            let name = gateway_name(&m.data).unwrap_or_else(|| "recorded".into());
            vec![(keys.status(&keys::chunk(&name)), json())]
        }
        TopicKind::AlarmAck => vec![(keys.alarm_ack(), json())],
        TopicKind::Other => vec![(
            keys.recorded(&m.channel.topic),
            if m.channel.message_encoding == logbook::JSON_ENCODING {
                json()
            } else {
                Encoding::APPLICATION_OCTET_STREAM
            },
        )],
    }
}

/// The system and component of a mavlink2rest message's header.
fn mavlink_source(json: &[u8]) -> Option<(u8, u8)> {
    #[derive(serde::Deserialize)]
    struct Header {
        system_id: u8,
        component_id: u8,
    }
    #[derive(serde::Deserialize)]
    struct Message {
        header: Header,
    }
    let m: Message = serde_json::from_slice(json).ok()?;
    Some((m.header.system_id, m.header.component_id))
}

fn gateway_name(json: &[u8]) -> Option<String> {
    #[derive(serde::Deserialize)]
    struct Status {
        gateway: String,
    }
    serde_json::from_slice::<Status>(json)
        .ok()
        .map(|s| s.gateway)
}

/// A channel's address and the MAVLink source (system, component) of its message.
type RouteKey = (usize, Option<(u8, u8)>);

/// The recorded messages to Zenoh. Every put waits for room (`Block`): a replay delivers all
/// of the recording, and `--max` runs at the pace the network takes. Each channel's keys are
/// worked out once (per source system for decoded MAVLink), each key's publisher declared once.
pub struct ZenohOut {
    session: zenoh::Session,
    keys: Keys,
    publishers: Vec<zenoh::pubsub::Publisher<'static>>,
    by_key: HashMap<String, usize>,
    /// Per channel (by its `Arc`'s address: the recording holds every channel for as long as
    /// the replay runs) and MAVLink source: publisher and encoding per key.
    routes: HashMap<RouteKey, Vec<(usize, Encoding)>>,
    /// Channels whose keys depend on the message's MAVLink header.
    by_source: HashMap<usize, bool>,
    /// Puts that failed.
    pub errors: u64,
    /// The last error.
    pub last_error: Option<String>,
}

impl ZenohOut {
    /// Puts under `keys` (the replay prefix, or the live one with `--as-live`).
    pub fn new(session: zenoh::Session, keys: Keys) -> ZenohOut {
        ZenohOut {
            session,
            keys,
            publishers: Vec::new(),
            by_key: HashMap::new(),
            routes: HashMap::new(),
            by_source: HashMap::new(),
            errors: 0,
            last_error: None,
        }
    }

    /// Sends one recorded message on its keys, stamped with its recorded times.
    pub fn send(&mut self, m: Message) {
        let channel = Arc::as_ptr(&m.channel) as usize;
        let by_source = *self
            .by_source
            .entry(channel)
            .or_insert_with(|| matches!(topics::parse(&m.channel.topic), TopicKind::Mavlink(_)));
        let source = if by_source {
            mavlink_source(&m.data)
        } else {
            None
        };
        if !self.routes.contains_key(&(channel, source)) {
            let mut route = Vec::new();
            for (key, encoding) in routes(&self.keys, &m) {
                if let Some(i) = self.publisher(key) {
                    route.push((i, encoding));
                }
            }
            self.routes.insert((channel, source), route);
        }
        let ts = Timestamp::new(
            NTP64::from(Duration::from_nanos(m.publish_time)),
            self.session.zid().into(),
        );
        let attachment = ZBytes::from(crate::outputs::time_attachment(
            m.publish_time,
            m.publish_time != m.log_time,
            m.log_time,
        ));
        let payload = ZBytes::from(m.data);
        let mut failed = None;
        for (i, encoding) in &self.routes[&(channel, source)] {
            let p = &self.publishers[*i];
            if let Err(e) = p
                .put(payload.clone())
                .encoding(encoding.clone())
                .timestamp(ts)
                .attachment(attachment.clone())
                .wait()
            {
                failed = Some(format!("{}: {e}", p.key_expr()));
            }
        }
        if let Some(e) = failed {
            self.fail(e);
        }
    }

    /// The publisher of `key`, declared the first time.
    fn publisher(&mut self, key: String) -> Option<usize> {
        if let Some(i) = self.by_key.get(&key) {
            return Some(*i);
        }
        match self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .wait()
        {
            Ok(p) => {
                self.publishers.push(p);
                self.by_key.insert(key, self.publishers.len() - 1);
                Some(self.publishers.len() - 1)
            }
            Err(e) => {
                self.fail(format!("declaring {key}: {e}"));
                None
            }
        }
    }

    /// Closes the session: what was put is sent first.
    pub async fn close(&self) {
        let _ = self.session.close().await;
    }

    fn fail(&mut self, e: String) {
        self.errors += 1;
        self.last_error = Some(e);
    }
}

/// The live gateways whose liveliness tokens are on `keys` (what `--as-live` must not be
/// mistaken for).
pub async fn live_gateways(session: &zenoh::Session, keys: &Keys) -> Result<Vec<String>, String> {
    let replies = session
        .liveliness()
        .get(keys.alive_any())
        .timeout(Duration::from_millis(1500))
        .await
        .map_err(|e| format!("asking for live gateways: {e}"))?;
    let mut names = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result()
            && let Some(crate::keys::KeyKind::Alive(name)) = keys.parse(s.key_expr().as_str())
        {
            names.push(name.to_owned());
        }
    }
    Ok(names)
}

/// The replay's own keys on Zenoh while it runs: its liveliness token and a queryable per
/// control. Dropped, they go.
pub struct Surface {
    session: zenoh::Session,
    status_key: String,
    _token: zenoh::liveliness::LivelinessToken,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// Queries received and not answered yet.
    in_flight: Arc<AtomicUsize>,
}

impl Surface {
    /// Declares replay `name`'s token and controls under `keys` (the live prefix, not the
    /// replay's data prefix); requests go to `tx`, offsets counting from `start`.
    pub async fn declare(
        session: &zenoh::Session,
        keys: &Keys,
        name: &str,
        start: u64,
        tx: tokio::sync::mpsc::Sender<control::Request>,
    ) -> Result<Surface, String> {
        let mut tasks = Vec::new();
        let in_flight = Arc::new(AtomicUsize::new(0));
        for control in control::CONTROLS {
            let key = keys.replay_control(name, control);
            let q = session
                .declare_queryable(key.as_str())
                .await
                .map_err(|e| format!("queryable {key}: {e}"))?;
            let tx = tx.clone();
            let in_flight = in_flight.clone();
            tasks.push(tokio::spawn(async move {
                while let Ok(query) = q.recv_async().await {
                    in_flight.fetch_add(1, Ordering::SeqCst);
                    let answer = match control::query(control, query.parameters().as_str(), start) {
                        Err(e) => Err(e),
                        Ok(cmd) => {
                            let (rtx, rrx) = tokio::sync::oneshot::channel();
                            if tx.send((cmd, rtx)).await.is_err() {
                                Err("the replay is stopping".to_owned())
                            } else {
                                rrx.await
                                    .unwrap_or_else(|_| Err("the replay is stopping".into()))
                            }
                        }
                    };
                    match answer.and_then(|s| serde_json::to_vec(&s).map_err(|e| e.to_string())) {
                        Ok(json) => {
                            let _ = query
                                .reply(key.as_str(), json)
                                .encoding(Encoding::APPLICATION_JSON)
                                .await;
                        }
                        Err(e) => {
                            let _ = query.reply_err(e).await;
                        }
                    }
                    in_flight.fetch_sub(1, Ordering::SeqCst);
                }
            }));
        }
        // Last: the token says the replay can be driven, so its controls are there already.
        let token = session
            .liveliness()
            .declare_token(keys.replay_alive(name))
            .await
            .map_err(|e| format!("the replay's liveliness token: {e}"))?;
        Ok(Surface {
            session: session.clone(),
            status_key: keys.replay_status(name),
            _token: token,
            tasks,
            in_flight,
        })
    }

    /// Waits (up to a second) until every query received has its reply on the way: a replay
    /// that ends right after a `play` still answers it.
    pub async fn finish(&self) {
        for _ in 0..200 {
            if self.in_flight.load(Ordering::SeqCst) == 0 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// Publishes the status.
    pub fn status(&self, s: &Status) {
        if let Ok(json) = serde_json::to_vec(s) {
            let _ = self
                .session
                .put(self.status_key.as_str(), json)
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(CongestionControl::Block)
                .wait();
        }
    }
}

impl Drop for Surface {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use logbook::ChannelInfo;

    fn message(topic: &str, encoding: &str, data: &str) -> Message {
        Message {
            channel: Arc::new(ChannelInfo {
                id: 1,
                topic: topic.into(),
                message_encoding: encoding.into(),
                metadata: Default::default(),
                schema: None,
            }),
            sequence: 0,
            log_time: 5,
            publish_time: 4,
            data: data.as_bytes().to_vec(),
        }
    }

    fn keys_of(topic: &str, encoding: &str, data: &str) -> Vec<String> {
        let k = Keys::new("").replayed();
        routes(&k, &message(topic, encoding, data))
            .into_iter()
            .map(|(k, _)| k)
            .collect()
    }

    #[test]
    fn every_recorded_topic_goes_to_its_live_key_under_the_replay_prefix() {
        assert_eq!(
            keys_of("/mavlink_raw/radio", "mavlink", ""),
            ["replay/mavlink_raw/out"]
        );
        assert_eq!(
            keys_of(
                "/mavlink/ATTITUDE",
                "json",
                r#"{"header":{"system_id":1,"component_id":2,"sequence":0},"message":{}}"#
            ),
            ["replay/mavlink/out", "replay/mavlink/1/2/ATTITUDE"]
        );
        assert_eq!(
            keys_of("/mavlink/refused", "json", "{}"),
            Vec::<String>::new()
        );
        assert_eq!(
            keys_of("/can_raw/can0", "candump", "100#00"),
            ["replay/can_raw/can0"]
        );
        assert_eq!(
            keys_of("/can/can0/Depth", "json", "{}"),
            ["replay/can/can0/Depth"]
        );
        assert_eq!(
            keys_of("/nmea/backup", "nmea0183", ""),
            ["replay/nmea_raw/backup"]
        );
        assert_eq!(
            keys_of("/nmea/YX/XDR", "json", "{}"),
            ["replay/nmea/YX/XDR"]
        );
        assert_eq!(
            keys_of("/gateway/status", "json", r#"{"gateway":"boat 1"}"#),
            ["replay/gateway/boat_1/status"]
        );
        assert_eq!(keys_of("/hil/phase", "json", "{}"), ["replay/hil/phase"]);
    }
}
