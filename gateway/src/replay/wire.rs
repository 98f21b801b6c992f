//! The outputs that put a recording back on a wire: `--to can:ADDR` (the raw CAN frames, any
//! transport address), `--to mavlink:udp:HOST:PORT | mavlink:tcp:HOST:PORT |
//! mavlink:serial:PATH@BAUD` (the raw MAVLink frames), `--to nmea:PATH@BAUD` (the raw
//! sentences). Each writes with back-pressure: nothing is dropped, a slow link slows the replay.

use crate::topics::{self, TopicKind};
use logbook::Message;
use std::fmt;
use std::str::FromStr;
use tokio::io::AsyncWriteExt;
use transport::{CanAddress, CanBus, CanInterface, SerialAddress};

/// Where a wire output goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WireTarget {
    /// A CAN bus.
    Can(CanAddress),
    /// MAVLink to a UDP peer (QGroundControl listens on 14550).
    MavlinkUdp(String),
    /// MAVLink to a TCP server (MAVProxy, mavlink-router).
    MavlinkTcp(String),
    /// MAVLink on a serial port.
    MavlinkSerial(SerialAddress),
    /// NMEA 0183 on a serial port.
    Nmea(SerialAddress),
}

impl FromStr for WireTarget {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |why: &str| format!("--to {s}: {why}");
        let host_port = |a: &str| {
            if a.rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok_and(|p| p > 0))
            {
                Ok(a.to_owned())
            } else {
                Err(bad("give HOST:PORT"))
            }
        };
        if let Some(a) = s.strip_prefix("can:") {
            return a
                .parse()
                .map(WireTarget::Can)
                .map_err(|e: transport::TransportError| bad(&e.to_string()));
        }
        if let Some(a) = s.strip_prefix("mavlink:udp:") {
            return host_port(a).map(WireTarget::MavlinkUdp);
        }
        if let Some(a) = s.strip_prefix("mavlink:tcp:") {
            return host_port(a).map(WireTarget::MavlinkTcp);
        }
        if let Some(a) = s.strip_prefix("mavlink:serial:") {
            return a
                .parse()
                .map(WireTarget::MavlinkSerial)
                .map_err(|e: transport::TransportError| bad(&e.to_string()));
        }
        if let Some(a) = s.strip_prefix("nmea:") {
            return a
                .parse()
                .map(WireTarget::Nmea)
                .map_err(|e: transport::TransportError| bad(&e.to_string()));
        }
        Err(bad(
            "one of zenoh, foxglove:HOST:PORT, can:ADDR, mavlink:udp:HOST:PORT, \
             mavlink:tcp:HOST:PORT, mavlink:serial:PATH@BAUD, nmea:PATH@BAUD",
        ))
    }
}

impl fmt::Display for WireTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WireTarget::Can(a) => write!(f, "can:{a}"),
            WireTarget::MavlinkUdp(a) => write!(f, "mavlink:udp:{a}"),
            WireTarget::MavlinkTcp(a) => write!(f, "mavlink:tcp:{a}"),
            WireTarget::MavlinkSerial(a) => write!(f, "mavlink:serial:{a}"),
            WireTarget::Nmea(a) => write!(f, "nmea:{a}"),
        }
    }
}

impl WireTarget {
    /// Whether messages of `topic` go out on this wire.
    pub fn wants(&self, topic: &str) -> bool {
        matches!(
            (self, topics::parse(topic)),
            (WireTarget::Can(_), TopicKind::CanRaw(_))
                | (
                    WireTarget::MavlinkUdp(_)
                        | WireTarget::MavlinkTcp(_)
                        | WireTarget::MavlinkSerial(_),
                    TopicKind::MavlinkRaw(_)
                )
                | (WireTarget::Nmea(_), TopicKind::NmeaRaw(_))
        )
    }

    /// What this wire writes after a message's bytes: the line end a raw NMEA message is
    /// recorded without (the sentence alone), nothing otherwise.
    pub fn line_end(&self, data: &[u8]) -> &'static [u8] {
        match self {
            WireTarget::Nmea(_) if !data.ends_with(b"\n") => b"\r\n",
            _ => b"",
        }
    }

    /// The bytes this wire writes for a message of `data`.
    pub fn bytes_on_wire(&self, data: &[u8]) -> u64 {
        (data.len() + self.line_end(data).len()) as u64
    }

    /// A serial link's capacity in bytes per second (10 bits a byte), if this is one.
    pub fn serial_bytes_per_s(&self) -> Option<f64> {
        match self {
            WireTarget::MavlinkSerial(a) | WireTarget::Nmea(a) => Some(f64::from(a.baud) / 10.0),
            _ => None,
        }
    }
}

/// How long leaving a CAN bus may take at the end (a guard: the bus answers at once).
const CAN_CLOSE: std::time::Duration = std::time::Duration::from_secs(5);

/// An open wire output.
pub struct Wire {
    target: WireTarget,
    link: Link,
    /// Messages written.
    pub sent: u64,
    /// Messages that could not be written as they are (a CAN FD frame to a classic bus, a
    /// raw CAN message that does not parse, a datagram nobody was listening for).
    pub skipped: u64,
}

enum Link {
    Can(Box<CanBus>),
    Udp(tokio::net::UdpSocket),
    Stream(Box<dyn tokio::io::AsyncWrite + Send + Unpin>),
}

impl Wire {
    /// Opens the output; an error names it.
    pub async fn open(target: &WireTarget) -> Result<Wire, String> {
        let fail = |e: &dyn fmt::Display| format!("--to {target}: {e}");
        let link = match target {
            WireTarget::Can(a) => Link::Can(Box::new(
                CanBus::open_address(a).await.map_err(|e| fail(&e))?,
            )),
            WireTarget::MavlinkUdp(a) => {
                let peer = tokio::net::lookup_host(a.as_str())
                    .await
                    .map_err(|e| fail(&e))?
                    .next()
                    .ok_or_else(|| fail(&"the host has no address"))?;
                let local = if peer.is_ipv4() {
                    "0.0.0.0:0"
                } else {
                    "[::]:0"
                };
                let s = tokio::net::UdpSocket::bind(local)
                    .await
                    .map_err(|e| fail(&e))?;
                s.connect(peer).await.map_err(|e| fail(&e))?;
                Link::Udp(s)
            }
            WireTarget::MavlinkTcp(a) => {
                let s = tokio::net::TcpStream::connect(a.as_str())
                    .await
                    .map_err(|e| fail(&e))?;
                let _ = s.set_nodelay(true);
                Link::Stream(Box::new(s))
            }
            WireTarget::MavlinkSerial(a) | WireTarget::Nmea(a) => Link::Stream(Box::new(
                transport::serial::open_serial(a).map_err(|e| fail(&e))?,
            )),
        };
        Ok(Wire {
            target: target.clone(),
            link,
            sent: 0,
            skipped: 0,
        })
    }

    /// Where it goes.
    pub fn target(&self) -> &WireTarget {
        &self.target
    }

    /// Writes `m` if this wire carries its topic; an error is the link failing.
    pub async fn send(&mut self, m: &Message) -> Result<(), String> {
        if !self.target.wants(&m.channel.topic) {
            return Ok(());
        }
        let r = match &mut self.link {
            Link::Can(bus) => match protocols::candump::parse_frame(&m.data) {
                Ok(protocols::can::AnyFrame::Classic(f)) => {
                    bus.send(&f).await.map_err(|e| e.to_string())
                }
                Ok(protocols::can::AnyFrame::Fd(_)) | Err(_) => {
                    self.skipped += 1;
                    return Ok(());
                }
            },
            Link::Udp(s) => match s.send(&m.data).await {
                // Nobody listens there (yet): UDP is sent and forgotten, as a radio would;
                // QGroundControl started later gets the rest.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    self.skipped += 1;
                    return Ok(());
                }
                r => r.map(|_| ()).map_err(|e| e.to_string()),
            },
            Link::Stream(w) => {
                let r = w.write_all(&m.data).await;
                let end = self.target.line_end(&m.data);
                let r = match r {
                    Ok(()) if !end.is_empty() => w.write_all(end).await,
                    r => r,
                };
                r.map_err(|e| e.to_string())
            }
        };
        r.map_err(|e| format!("--to {}: {e}", self.target))?;
        self.sent += 1;
        Ok(())
    }

    /// Ends the output: flushes what a stream holds, leaves a CAN bus in order (so the bus
    /// has taken the last frames written, see [`transport::SocketcandBus::close`]).
    pub async fn finish(&mut self) {
        match &mut self.link {
            Link::Stream(w) => {
                let _ = w.flush().await;
            }
            Link::Can(bus) => {
                let _ = bus.close(CAN_CLOSE).await;
            }
            Link::Udp(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_parse_and_say_what_they_carry() {
        let t: WireTarget = "can:socketcand:127.0.0.1:29536/can0".parse().unwrap();
        assert!(t.wants("/can_raw/can0"));
        assert!(!t.wants("/can/can0/Depth"));
        assert!(!t.wants("/mavlink_raw/radio"));
        let t: WireTarget = "mavlink:udp:127.0.0.1:14550".parse().unwrap();
        assert_eq!(t, WireTarget::MavlinkUdp("127.0.0.1:14550".into()));
        assert!(t.wants("/mavlink_raw/radio"));
        assert!(!t.wants("/mavlink/HEARTBEAT"));
        assert_eq!(t.serial_bytes_per_s(), None);
        let t: WireTarget = "mavlink:serial:/dev/ttyUSB0@57600".parse().unwrap();
        assert_eq!(t.serial_bytes_per_s(), Some(5760.0));
        assert_eq!(t.to_string(), "mavlink:serial:/dev/ttyUSB0@57600");
        let t: WireTarget = "nmea:/dev/ttyS1@4800".parse().unwrap();
        assert!(t.wants("/nmea/backup"));
        assert!(!t.wants("/nmea/YX/XDR"));
    }

    #[tokio::test]
    async fn a_udp_peer_not_listening_yet_is_no_error() {
        // A port nobody listens on: the kernel answers the datagrams with "refused".
        let closed = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = closed.local_addr().unwrap();
        drop(closed);
        let target: WireTarget = format!("mavlink:udp:{addr}").parse().unwrap();
        let mut w = Wire::open(&target).await.unwrap();
        let m = Message {
            channel: std::sync::Arc::new(logbook::ChannelInfo {
                id: 1,
                topic: "/mavlink_raw/radio".into(),
                message_encoding: "mavlink".into(),
                metadata: Default::default(),
                schema: None,
            }),
            sequence: 0,
            log_time: 0,
            publish_time: 0,
            data: vec![0xfd; 20],
        };
        for _ in 0..4 {
            w.send(&m).await.unwrap();
        }
        // Each one written or counted as unanswered (how many the kernel refuses depends on
        // its ICMP rate limit), none an error.
        assert_eq!(w.sent + w.skipped, 4);
    }

    #[test]
    fn bad_targets_say_why() {
        let e = |s: &str| s.parse::<WireTarget>().unwrap_err();
        assert!(e("mavlink:udp:localhost").contains("HOST:PORT"));
        assert!(e("mavlink:udp:host:0").contains("HOST:PORT"));
        assert!(e("radio").contains("one of zenoh"));
        assert!(e("can:vcan0").starts_with("--to can:vcan0: "));
        assert!(e("nmea:/dev/ttyS1@fast").contains("baud"));
    }

    #[test]
    fn a_serial_budget_counts_the_line_end_an_nmea_wire_adds() {
        let nmea: WireTarget = "nmea:/dev/ttyS1@4800".parse().unwrap();
        let sentence = b"$YXXDR,P,1.02,B,BARO*5A";
        assert_eq!(nmea.line_end(sentence), b"\r\n");
        assert_eq!(nmea.bytes_on_wire(sentence), sentence.len() as u64 + 2);
        assert_eq!(nmea.bytes_on_wire(b"$YXXDR,P,1.02,B,BARO*5A\r\n"), 25);
        let mav: WireTarget = "mavlink:serial:/dev/ttyS1@57600".parse().unwrap();
        assert_eq!(mav.bytes_on_wire(&[0xfd; 40]), 40);
    }
}
