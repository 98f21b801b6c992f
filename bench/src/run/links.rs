//! The links of a run, made before any process starts: the bus (or the choice of the plant as
//! its host), the listener of the plant's truth link, the serial lines with what listens on
//! them ([`Taps`]), and the ground station's socket behind the gateway. Then the bench's member
//! of the bus ([`Links::join`]) and the truth link once the plant has connected it
//! ([`TruthLink`]).

use std::net::SocketAddr;

use anyhow::Context;
use bench::board::Timing;
use plant_sim::device::link::Decoder;
use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, TcpStream};
use transport::{CanBus, Pty, SerialAddress, VirtualBus};

use super::Setup;
use super::gateway;
use super::lines::{Taps, drain_reader};
use super::observe::Monitor;

/// A run's links.
pub(super) struct Links {
    /// The bus the bench hosts (real time, no kernel vcan): its member is in process.
    pub(super) hub: Option<VirtualBus>,
    /// The bus's address; on a bus the plant hosts, empty until the plant sends it.
    pub(super) can_address: String,
    /// The plant hosts the bus (`plant-sim --host-bus`).
    pub(super) plant_hosts: bool,
    /// Where the plant connects its truth link.
    pub(super) truth: TcpListener,
    /// Its address, for the plant.
    pub(super) truth_addr: String,
    /// The serial line the plant drives the backups on, `PATH@BAUD`.
    pub(super) plant_nmea: Option<String>,
    /// The gateway's end of the radio (`--gateway`).
    pub(super) gateway_radio: Option<SerialAddress>,
    /// The virtual board's lines, until it starts on them.
    pub(super) virtual_lines: Option<VirtualLines>,
    /// The ground station's socket behind the gateway's forward endpoint.
    pub(super) forward: Option<SocketAddr>,
    /// What listens on the lines, and its counts.
    pub(super) taps: Taps,
}

/// The pty pairs of the virtual board's serial lines.
pub(super) struct VirtualLines {
    /// The NMEA line's end the plant drives.
    pub(super) plant_nmea: Pty,
    /// The NMEA line's end the board reads.
    pub(super) board_nmea: Pty,
    /// The board's MAVLink radio.
    pub(super) board_mav: Pty,
    /// The gateway's end of the radio (`--gateway`).
    pub(super) gateway_mav: Option<Pty>,
}

impl Links {
    /// Chooses the bus and makes every link the processes are then started on.
    pub(super) async fn open(setup: &Setup) -> anyhow::Result<Links> {
        // The bus. In lockstep with no kernel vcan the plant hosts the userspace bus
        // (`plant-sim --host-bus`): a step's round trip is then plant -> board -> plant, two TCP
        // hops, and the bench's member is off that path. In real time the bench hosts it, so the
        // plant's sleeping between steps never holds up the forwarding.
        let (hub, can_address, plant_hosts) = match &setup.hardware {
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
        let truth = TcpListener::bind("127.0.0.1:0")
            .await
            .context("listening for the truth link")?;
        let truth_addr = truth.local_addr()?.to_string();

        // The serial lines: the board's end of each, and the path the plant drives.
        let mut taps = Taps::default();
        let mut plant_nmea = setup.hardware.as_ref().and_then(|h| h.nmea.clone());
        let mut gateway_radio: Option<SerialAddress> = None;
        if let Some(hw) = &setup.hardware
            && let Some(m) = &hw.mavlink
        {
            let with_baud = if m.contains('@') {
                m.clone()
            } else {
                format!("{m}@57600")
            };
            let addr: SerialAddress = with_baud
                .parse()
                .map_err(|e| anyhow::anyhow!("--mavlink {m:?}: {e}"))?;
            if setup.gateway.is_some() {
                // The gateway owns the radio; the bench hears the board through it.
                gateway_radio = Some(addr);
            } else {
                let port = transport::serial::open_serial(&addr)
                    .with_context(|| format!("opening {m}"))?;
                taps.mavlink_task = Some(tokio::spawn(drain_reader(
                    port,
                    taps.mavlink_bytes.clone(),
                    taps.board_texts.clone(),
                )));
            }
        }
        let mut virtual_lines = None;
        if setup.hardware.is_none() {
            let plant_end = Pty::open().context("making the NMEA pty (plant end)")?;
            let board_nmea = Pty::open().context("making the NMEA pty (board end)")?;
            let board_mav = Pty::open().context("making the MAVLink pty")?;
            plant_nmea = Some(format!("{}@38400", plant_end.path().display()));
            let mut gateway_mav = None;
            if setup.gateway.is_some() {
                let pty = Pty::open().context("making the MAVLink pty (the gateway's end)")?;
                gateway_radio = Some(pty.serial_address(bench::board::telemetry::BAUD));
                gateway_mav = Some(pty);
            }
            virtual_lines = Some(VirtualLines {
                plant_nmea: plant_end,
                board_nmea,
                board_mav,
                gateway_mav,
            });
        }
        // The ground station's socket behind the gateway's forward endpoint: bound and read
        // before the gateway starts, so nothing it forwards is lost.
        let mut forward = None;
        if setup.gateway.is_some() && gateway_radio.is_some() {
            let sock = tokio::net::UdpSocket::bind("127.0.0.1:0")
                .await
                .context("binding the ground station's UDP socket")?;
            forward = Some(sock.local_addr()?);
            taps.collect_task = Some(tokio::spawn(gateway::collect(
                sock,
                taps.radio.clone(),
                taps.board_texts.clone(),
            )));
        }
        Ok(Links {
            hub,
            can_address,
            plant_hosts,
            truth,
            truth_addr,
            plant_nmea,
            gateway_radio,
            virtual_lines,
            forward,
            taps,
        })
    }

    /// Joins the bench's member to the bus.
    pub(super) async fn join(&self) -> anyhow::Result<Monitor> {
        Ok(match &self.hub {
            Some(h) => Monitor::Local(h.join("can0", false).context("joining the virtual bus")?),
            None => {
                let bus = CanBus::open(&self.can_address)
                    .await
                    .with_context(|| format!("opening {}", self.can_address))?;
                // On the bus the plant hosts in lockstep the bench only logs and judges what it
                // reads, dated by the Sync before it, so it need not wake for each of the hub's
                // writes (two a round trip): woken once per MONITOR_LOW_WATER bytes, it leaves
                // the CPU to the plant and the board. The end of the bus still wakes it.
                if self.plant_hosts
                    && let CanBus::Socketcand(b) = &bus
                {
                    b.set_recv_low_water(MONITOR_LOW_WATER)
                        .await
                        .context("setting the bench's bus member's low-water mark")?;
                }
                Monitor::Bus(bus)
            }
        })
    }
}

/// The bytes the bench's member of a bus the plant hosts waits for before it is woken (about
/// 180 frames, 45 lockstep round trips).
const MONITOR_LOW_WATER: usize = 16 * 1024;

/// Kernel vcan where there is one, else `None` (then the userspace hub serves).
fn kernel_vcan() -> Option<String> {
    transport::SocketCanBus::open("vcan0")
        .ok()
        .map(|_| "socketcan:vcan0".to_string())
}

/// The plant's truth link, connected, with what has been read of it.
pub(super) struct TruthLink {
    stream: TcpStream,
    /// The records read so far (a hosting plant's bus address is taken out before the run).
    pub(super) decoder: Decoder,
    buf: Vec<u8>,
}

impl TruthLink {
    pub(super) fn new(stream: TcpStream) -> TruthLink {
        TruthLink {
            stream,
            decoder: Decoder::new(),
            buf: vec![0u8; 256 * 1024],
        }
    }

    /// Reads what the link has (0: it closed) into the decoder. Cancel-safe: nothing is read
    /// unless it is pushed.
    pub(super) async fn read(&mut self) -> std::io::Result<usize> {
        let n = self.stream.read(&mut self.buf).await?;
        self.decoder.push(&self.buf[..n]);
        Ok(n)
    }
}
