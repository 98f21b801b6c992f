//! Address strings that choose a CAN backend or a serial port.
//!
//! | address | backend |
//! | --- | --- |
//! | `socketcan:can0` | a kernel SocketCAN interface |
//! | `slcan:/dev/ttyACM0` | an slcan adapter on a serial port, 115200 baud, 500 kbit/s |
//! | `slcan:/dev/ttyACM0@921600?bitrate=250000` | the same with the serial baud and CAN bit rate |
//! | `socketcand:127.0.0.1:29536/can0` | bus `can0` of a socketcand server (or the crate's `VirtualBus`) |
//!
//! A serial port on its own is `PATH[@BAUD]` ([`SerialAddress`]), e.g. `/dev/ttyUSB0@57600`.

use crate::error::TransportError;
use protocols::candump::IfName;
use protocols::slcan::Bitrate;
use std::fmt;
use std::str::FromStr;

/// Serial baud rate used when an address gives none.
pub const DEFAULT_BAUD: u32 = 115_200;
/// CAN bit rate an slcan address gets when it gives none: 500 kbit/s (`S6`).
pub const DEFAULT_SLCAN_BITRATE: Bitrate = Bitrate::S6;

fn bad(address: &str, reason: impl Into<String>) -> TransportError {
    TransportError::BadAddress {
        address: address.to_owned(),
        reason: reason.into(),
    }
}

/// A serial device and its baud rate: `PATH[@BAUD]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SerialAddress {
    /// Device path (or a symlink to one, such as a `Pty` link).
    pub path: String,
    /// Baud rate.
    pub baud: u32,
}

impl SerialAddress {
    fn parse_in(s: &str, whole: &str) -> Result<Self, TransportError> {
        let (path, baud) = match s.rsplit_once('@') {
            Some((path, baud)) => (
                path,
                baud.parse::<u32>().ok().filter(|&b| b > 0).ok_or_else(|| {
                    bad(
                        whole,
                        format!("baud rate {baud:?} is not a positive integer"),
                    )
                })?,
            ),
            None => (s, DEFAULT_BAUD),
        };
        if path.is_empty() {
            return Err(bad(whole, "empty serial device path"));
        }
        Ok(SerialAddress {
            path: path.to_owned(),
            baud,
        })
    }
}

impl FromStr for SerialAddress {
    type Err = TransportError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse_in(s, s)
    }
}

impl fmt::Display for SerialAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.path, self.baud)
    }
}

/// Which CAN backend to open, and where.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum CanAddress {
    /// `socketcan:IFACE`: a kernel CAN interface.
    SocketCan {
        /// Interface name, e.g. `can0`, `vcan0`.
        interface: IfName,
    },
    /// `slcan:PATH[@BAUD][?bitrate=BPS]`: an slcan adapter; this side is the host.
    Slcan {
        /// The serial port.
        port: SerialAddress,
        /// The CAN bit rate sent as `Sn` on open.
        bitrate: Bitrate,
    },
    /// `socketcand:HOST:PORT/BUS`: a socketcand server in raw mode; this side is the client.
    Socketcand {
        /// `HOST:PORT` as given (resolved on connect).
        server: String,
        /// The bus to open on the server.
        bus: IfName,
    },
}

fn ifname(s: &str, whole: &str) -> Result<IfName, TransportError> {
    IfName::new(s.as_bytes()).map_err(|_| {
        bad(
            whole,
            format!("{s:?} is not an interface name (1-15 printable bytes)"),
        )
    })
}

impl FromStr for CanAddress {
    type Err = TransportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| bad(s, "expected socketcan:, slcan: or socketcand:"))?;
        match scheme {
            "socketcan" => Ok(CanAddress::SocketCan {
                interface: ifname(rest, s)?,
            }),
            "slcan" => {
                let (port, query) = match rest.split_once('?') {
                    Some((p, q)) => (p, Some(q)),
                    None => (rest, None),
                };
                let mut bitrate = DEFAULT_SLCAN_BITRATE;
                if let Some(q) = query {
                    let bps = q
                        .strip_prefix("bitrate=")
                        .ok_or_else(|| bad(s, "the only option is ?bitrate=BPS"))?;
                    bitrate = bps
                        .parse::<u32>()
                        .ok()
                        .and_then(Bitrate::from_bits_per_second)
                        .ok_or_else(|| {
                            bad(
                                s,
                                format!(
                                    "bit rate {bps:?} has no slcan code (10000, 20000, 50000, \
                                     100000, 125000, 250000, 500000, 800000, 1000000)"
                                ),
                            )
                        })?;
                }
                Ok(CanAddress::Slcan {
                    port: SerialAddress::parse_in(port, s)?,
                    bitrate,
                })
            }
            "socketcand" => {
                let (server, bus) = rest
                    .rsplit_once('/')
                    .ok_or_else(|| bad(s, "expected socketcand:HOST:PORT/BUS"))?;
                let port_ok = server
                    .rsplit_once(':')
                    .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
                if !port_ok {
                    return Err(bad(s, format!("{server:?} is not HOST:PORT")));
                }
                Ok(CanAddress::Socketcand {
                    server: server.to_owned(),
                    bus: ifname(bus, s)?,
                })
            }
            other => Err(bad(
                s,
                format!("unknown scheme {other:?}; expected socketcan, slcan or socketcand"),
            )),
        }
    }
}

impl fmt::Display for CanAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanAddress::SocketCan { interface } => write!(f, "socketcan:{}", interface.as_str()),
            CanAddress::Slcan { port, bitrate } => {
                write!(f, "slcan:{port}?bitrate={}", bitrate.bits_per_second())
            }
            CanAddress::Socketcand { server, bus } => {
                write!(f, "socketcand:{server}/{}", bus.as_str())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_each_scheme() {
        let a: CanAddress = "socketcan:can0".parse().unwrap();
        assert_eq!(a.to_string(), "socketcan:can0");

        let a: CanAddress = "slcan:/dev/ttyACM0@115200".parse().unwrap();
        let CanAddress::Slcan { port, bitrate } = &a else {
            panic!()
        };
        assert_eq!(port.path, "/dev/ttyACM0");
        assert_eq!(port.baud, 115_200);
        assert_eq!(*bitrate, Bitrate::S6);

        let a: CanAddress = "slcan:/tmp/x/pty@9600?bitrate=250000".parse().unwrap();
        assert_eq!(a.to_string(), "slcan:/tmp/x/pty@9600?bitrate=250000");
        assert_eq!(a, a.to_string().parse().unwrap());

        let a: CanAddress = "socketcand:127.0.0.1:29536/can0".parse().unwrap();
        assert_eq!(
            a,
            CanAddress::Socketcand {
                server: "127.0.0.1:29536".into(),
                bus: IfName::new(b"can0").unwrap()
            }
        );
        assert_eq!(a.to_string(), "socketcand:127.0.0.1:29536/can0");
        let s: SerialAddress = "/dev/ttyUSB0@57600".parse().unwrap();
        assert_eq!((s.path.as_str(), s.baud), ("/dev/ttyUSB0", 57_600));
        let s: SerialAddress = "/dev/ttyUSB0".parse().unwrap();
        assert_eq!(s.baud, DEFAULT_BAUD);
    }

    #[test]
    fn rejects_with_a_reason() {
        for bad in [
            "can0",
            "vcan:can0",
            "socketcan:",
            "socketcan:a-name-longer-than-15",
            "slcan:",
            "slcan:/dev/ttyACM0@fast",
            "slcan:/dev/ttyACM0@0",
            "slcan:/dev/ttyACM0?bitrate=123",
            "slcan:/dev/ttyACM0?speed=500000",
            "socketcand:127.0.0.1/can0",
            "socketcand:127.0.0.1:29536",
            "socketcand::29536/can0",
            "socketcand:127.0.0.1:99999/can0",
        ] {
            let err = bad.parse::<CanAddress>().unwrap_err();
            assert!(
                matches!(&err, TransportError::BadAddress { address, .. } if address == bad),
                "{bad}: {err}"
            );
        }
    }
}
