//! `bench run --gateway`: the telemetry gateway (the `gateway` binary, spawned, never linked:
//! the bench builds no Zenoh) as the surface end of the run, in the boat's topology.
//!
//! * The radio: the gateway owns the surface end of the board's MAVLink line. With the virtual
//!   board that line is two ptys joined by the bench ([`relay`], a null-modem cable that counts
//!   the frames each way): the board on one, the gateway's `[[input.mavlink_serial]]` on the
//!   other. With a real board the gateway opens the `--mavlink` port itself.
//! * The ground station: the bench, behind the gateway's `[[output.mavlink_forward]]` UDP
//!   endpoint, gets the board's MAVLink back through the gateway's router ([`collect`]) and
//!   reads the `STATUSTEXT`s the judge checks from it. The router sends broadcast telemetry to
//!   every link, seen or not; the bench's one `HEARTBEAT` (system 255, sent when the first
//!   frame arrives) makes the router learn the ground station, as QGroundControl's would, so a
//!   frame targeted at it would reach it too.
//! * CAN: the gateway joins the run's bus with the board's address.
//! * MCAP under `OUT/gateway`, Zenoh in peer mode listening on `--zenoh-listen`, scouting off.
//!
//! The configuration goes to `OUT/gateway.toml` and the gateway's output to `OUT/gateway.log`,
//! both kept for the post-mortem. At the end the gateway gets SIGTERM (it finishes its MCAP).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, bail};
use bench::board::telemetry::StatusTexts;
use protocols::mavlink::dialect::common;
use protocols::mavlink::{Header, Scanner, Version, dialect, scanner};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::process::{Child, Command};
use transport::Pty;

/// What `--gateway` needs.
#[derive(Debug, Clone)]
pub struct GatewaySetup {
    /// The `gateway` executable.
    pub exe: PathBuf,
    /// The Zenoh endpoint it listens on, e.g. `tcp/127.0.0.1:7447`.
    pub zenoh_listen: String,
    /// The run's output folder (the configuration, the gateway's output and its MCAP go there).
    pub dir: PathBuf,
}

/// The gateway's name in its configuration (Zenoh keys `gateway/bench/...`).
pub const NAME: &str = "bench";
/// The name of its MAVLink serial input (MCAP `/mavlink_raw/radio`).
pub const RADIO: &str = "radio";
/// The name of its CAN input (Zenoh `can/can0/...`, MCAP `/can/can0/...`).
pub const CAN: &str = "can0";
/// The name of its UDP forwarding endpoint towards the bench.
pub const FORWARD: &str = "bench";
/// The bench's MAVLink identity as a ground station.
const GCS_SYSID: u8 = 255;
const GCS_COMPID: u8 = 190;

// The configuration file, in the shape `gateway/src/config.rs` reads.
#[derive(Serialize)]
struct Config<'a> {
    name: &'a str,
    input: Inputs<'a>,
    output: Outputs<'a>,
    zenoh: toml::Table,
}

#[derive(Serialize)]
struct Inputs<'a> {
    #[serde(skip_serializing_if = "Vec::is_empty")]
    mavlink_serial: Vec<Serial<'a>>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    can: Vec<Can<'a>>,
}

#[derive(Serialize)]
struct Serial<'a> {
    name: &'a str,
    path: &'a str,
    baud: u32,
}

#[derive(Serialize)]
struct Can<'a> {
    name: &'a str,
    address: &'a str,
}

#[derive(Serialize)]
struct Outputs<'a> {
    #[serde(skip_serializing_if = "Vec::is_empty")]
    mavlink_forward: Vec<Forward<'a>>,
    mcap: Mcap<'a>,
}

#[derive(Serialize)]
struct Forward<'a> {
    name: &'a str,
    udp: String,
}

#[derive(Serialize)]
struct Mcap<'a> {
    dir: &'a str,
}

/// The gateway's links for one run.
#[derive(Debug, Clone)]
pub struct Links {
    /// The surface end of the board's MAVLink line, if there is one.
    pub radio: Option<transport::SerialAddress>,
    /// The CAN bus address (any transport address but an slcan adapter the bench holds).
    pub can: Option<String>,
    /// The bench's UDP socket the gateway forwards MAVLink to.
    pub forward: Option<SocketAddr>,
}

/// The configuration text for `links`, the MCAP folder and the Zenoh endpoint.
pub fn config_text(links: &Links, mcap_dir: &Path, zenoh_listen: &str) -> anyhow::Result<String> {
    let radio_path = links.radio.as_ref().map(|r| r.path.as_str());
    let mcap_dir = mcap_dir
        .to_str()
        .context("the output folder's path is not UTF-8 (the gateway's TOML needs it)")?;
    let mut zenoh = toml::Table::new();
    zenoh.insert("mode".into(), "peer".into());
    let mut listen = toml::Table::new();
    listen.insert(
        "endpoints".into(),
        toml::Value::Array(vec![zenoh_listen.into()]),
    );
    zenoh.insert("listen".into(), listen.into());
    let off = || {
        let mut t = toml::Table::new();
        t.insert("enabled".into(), false.into());
        toml::Value::Table(t)
    };
    let mut scouting = toml::Table::new();
    scouting.insert("multicast".into(), off());
    scouting.insert("gossip".into(), off());
    zenoh.insert("scouting".into(), scouting.into());
    let cfg = Config {
        name: NAME,
        input: Inputs {
            mavlink_serial: radio_path
                .zip(links.radio.as_ref())
                .map(|(path, r)| Serial {
                    name: RADIO,
                    path,
                    baud: r.baud,
                })
                .into_iter()
                .collect(),
            can: links
                .can
                .as_deref()
                .map(|address| Can { name: CAN, address })
                .into_iter()
                .collect(),
        },
        output: Outputs {
            mavlink_forward: links
                .forward
                .map(|a| Forward {
                    name: FORWARD,
                    udp: a.to_string(),
                })
                .into_iter()
                .collect(),
            mcap: Mcap { dir: mcap_dir },
        },
        zenoh,
    };
    let body = toml::to_string(&cfg).context("writing the gateway's configuration")?;
    Ok(format!(
        "# Written by `bench run --gateway` for this run (the board's radio, its CAN bus, the\n\
         # bench as the ground station behind the UDP forward endpoint).\n{body}"
    ))
}

/// The TCP address of a `tcp/HOST:PORT` Zenoh endpoint (metadata after `?` or `#` left out),
/// `None` for other protocols or a name that is not an address.
pub fn zenoh_tcp_addr(endpoint: &str) -> Option<SocketAddr> {
    let rest = endpoint.strip_prefix("tcp/")?;
    let addr = rest.split(['?', '#']).next()?;
    addr.parse().ok()
}

/// The running gateway.
pub struct Gateway {
    child: Option<Child>,
    /// Its configuration file.
    pub config: PathBuf,
    /// Its standard output and error.
    pub log: PathBuf,
    /// Its MCAP folder.
    pub mcap_dir: PathBuf,
    /// How it ended, once it has.
    pub exit: Option<ExitStatus>,
}

impl Gateway {
    /// Writes the configuration into the run's folder and starts the gateway on it.
    pub fn start(setup: &GatewaySetup, links: &Links) -> anyhow::Result<Gateway> {
        let dir = std::path::absolute(&setup.dir)
            .with_context(|| format!("resolving {}", setup.dir.display()))?;
        let mcap_dir = dir.join("gateway");
        let config = dir.join("gateway.toml");
        let log = dir.join("gateway.log");
        let text = config_text(links, &mcap_dir, &setup.zenoh_listen)?;
        std::fs::write(&config, text).with_context(|| format!("writing {}", config.display()))?;
        let out =
            std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let err = out
            .try_clone()
            .with_context(|| format!("opening {}", log.display()))?;
        let child = super::child::ends_with_the_bench(&mut Command::new(&setup.exe))
            .arg("run")
            .arg("--config")
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting the gateway ({})", setup.exe.display()))?;
        Ok(Gateway {
            child: Some(child),
            config,
            log,
            mcap_dir,
            exit: None,
        })
    }

    /// It has exited (`None`: still running).
    pub fn try_exit(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        if let (None, Some(c)) = (self.exit, self.child.as_mut()) {
            self.exit = c.try_wait().context("waiting for the gateway")?;
        }
        Ok(self.exit)
    }

    /// Resolves when it exits (never if it already has and that was seen).
    pub async fn exited(&mut self) -> std::io::Result<ExitStatus> {
        match (self.exit, self.child.as_mut()) {
            (None, Some(c)) => {
                let st = c.wait().await?;
                self.exit = Some(st);
                Ok(st)
            }
            _ => std::future::pending().await,
        }
    }

    /// The last lines of its output, for an error message.
    pub fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let tail = lines[lines.len().saturating_sub(5)..].join("\n");
        if tail.is_empty() {
            format!("(nothing in {})", self.log.display())
        } else {
            tail
        }
    }

    /// Stops it with SIGTERM (it finishes its MCAP file) and waits for it; after `grace`
    /// without an exit it is killed. Returns how it ended and whether it had to be killed.
    pub async fn stop(&mut self, grace: Duration) -> anyhow::Result<(ExitStatus, bool)> {
        if let Some(st) = self.try_exit()? {
            return Ok((st, false));
        }
        let child = self
            .child
            .as_mut()
            .context("the gateway was never started")?;
        if let Some(pid) = child
            .id()
            .and_then(|id| i32::try_from(id).ok())
            .and_then(rustix::process::Pid::from_raw)
        {
            // An error here is a child that just exited: the wait below says so.
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        match tokio::time::timeout(grace, child.wait()).await {
            Ok(st) => {
                let st = st.context("waiting for the gateway")?;
                self.exit = Some(st);
                Ok((st, false))
            }
            Err(_) => {
                child.kill().await.ok();
                let st = child.wait().await.context("waiting for the gateway")?;
                self.exit = Some(st);
                Ok((st, true))
            }
        }
    }

    /// Its MCAP files, by name.
    pub fn mcap_files(&self) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&self.mcap_dir)
            .map(|d| {
                d.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    }
}

/// The MAVLink frames on the radio line and through the gateway, as the bench counted them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct RadioCounts {
    /// Frames the board sent on its line (virtual board: counted on the relay).
    pub board_frames: u64,
    /// Bytes the board sent on its line.
    pub board_bytes: u64,
    /// Frames the gateway wrote towards the board (the bench's heartbeat, commands).
    pub to_board_frames: u64,
    /// Bytes from the board the relay dropped because the gateway's end stopped reading.
    pub relay_dropped_bytes: u64,
    /// Frames the gateway forwarded to the bench's UDP socket.
    pub forwarded_frames: u64,
    /// Bytes in them.
    pub forwarded_bytes: u64,
    /// Heartbeats the bench sent to the gateway as the ground station.
    pub heartbeats_sent: u64,
}

/// What the relay, the collector and the run share: the counts, and whether the relay has read
/// the board's line to its end (the board has exited and the bench's hold on the line's far end
/// is dropped: `board_frames` is final).
#[derive(Debug, Default)]
pub struct Radio {
    counts: RadioCounts,
    board_line_ended: bool,
}

/// Shared between the relay, the collector and the run.
pub type Shared = Arc<Mutex<Radio>>;

fn bump(shared: &Shared, f: impl FnOnce(&mut RadioCounts)) {
    if let Ok(mut r) = shared.lock() {
        f(&mut r.counts);
    }
}

/// The counts now.
pub fn snapshot(shared: &Shared) -> RadioCounts {
    shared.lock().map(|r| r.counts).unwrap_or_default()
}

/// Joins the board's end of the radio line to the gateway's, both ways, counting frames.
/// Reading the board never waits for the gateway: what the gateway's end cannot take (it died
/// and the pty's buffer is full) is dropped and counted, so the board is never held up.
///
/// Runs until it is aborted, after the gateway has stopped: dropping the gateway's end of the
/// line earlier would hang up the gateway's port, and a hangup discards what it has not read.
/// The board's line ending (read to its last byte once the hold on the board's end is dropped,
/// see [`transport::FarEndHold`]) is marked in the shared state for [`drain`].
pub async fn relay(
    board: Pty,
    gateway: Pty,
    counts: Shared,
    board_bytes: Arc<std::sync::atomic::AtomicU64>,
) {
    let (mut board_rd, mut board_wr) = tokio::io::split(board);
    let (mut gw_rd, mut gw_wr) = tokio::io::split(gateway);
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(1024);
    let up_counts = counts.clone();
    let up = async move {
        let mut buf = [0u8; 4096];
        let mut scan = Scanner::new();
        loop {
            match board_rd.read(&mut buf).await {
                Ok(0) | Err(_) => {
                    if let Ok(mut r) = up_counts.lock() {
                        r.board_line_ended = true;
                    }
                    return;
                }
                Ok(n) => {
                    scan.push(&buf[..n]);
                    let mut frames = 0;
                    while scan.next_frame().is_some() {
                        frames += 1;
                    }
                    board_bytes.fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
                    let dropped = tx.try_send(buf[..n].to_vec()).is_err();
                    bump(&up_counts, |c| {
                        c.board_frames += frames;
                        c.board_bytes += n as u64;
                        if dropped {
                            c.relay_dropped_bytes += n as u64;
                        }
                    });
                }
            }
        }
    };
    let up_writer = async move {
        while let Some(bytes) = rx.recv().await {
            if gw_wr.write_all(&bytes).await.is_err() {
                while rx.recv().await.is_some() {}
                return;
            }
        }
    };
    let down = async move {
        let mut buf = [0u8; 4096];
        let mut scan = Scanner::new();
        loop {
            match gw_rd.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    scan.push(&buf[..n]);
                    let mut frames = 0;
                    while scan.next_frame().is_some() {
                        frames += 1;
                    }
                    bump(&counts, |c| c.to_board_frames += frames);
                    if board_wr.write_all(&buf[..n]).await.is_err() {
                        return;
                    }
                }
            }
        }
    };
    tokio::join!(up, up_writer, down);
}

/// The bench's heartbeat as a ground station.
fn gcs_heartbeat(seq: u8) -> Option<protocols::mavlink::RawFrame> {
    let m = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: common::MavType::MAV_TYPE_GCS,
        autopilot: common::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: common::MavModeFlag::empty(),
        system_status: common::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid: GCS_SYSID,
            compid: GCS_COMPID,
        },
        &m,
    )
    .ok()
}

/// Takes what the gateway forwards to `sock`: counts it, keeps the board's `STATUSTEXT`s in
/// `texts`, and answers the first datagram with one heartbeat of the bench as the ground
/// station. Only datagrams from the first sender (the gateway's endpoint) are taken.
pub async fn collect(sock: UdpSocket, counts: Shared, texts: Arc<Mutex<StatusTexts>>) {
    let mut buf = vec![0u8; 65536];
    let mut gateway: Option<SocketAddr> = None;
    loop {
        let (n, from) = match sock.recv_from(&mut buf).await {
            Ok(r) => r,
            // ICMP errors of an earlier send: the gateway's socket is not there (yet).
            Err(_) => continue,
        };
        if gateway.is_some_and(|g| g != from) {
            continue;
        }
        let bytes = &buf[..n];
        let (frames, _) = scanner::scan_all(bytes);
        bump(&counts, |c| {
            c.forwarded_frames += frames.len() as u64;
            c.forwarded_bytes += n as u64;
        });
        if let Ok(mut t) = texts.lock() {
            t.push(bytes);
        }
        if gateway.is_none() {
            gateway = Some(from);
            if let Some(hb) = gcs_heartbeat(0)
                && sock.send_to(hb.as_bytes(), from).await.is_ok()
            {
                bump(&counts, |c| c.heartbeats_sent += 1);
            }
        }
    }
}

/// Waits until the gateway is up: its MAVLink path works end to end (`first_frame`: the first
/// frame of the board came back through the forward endpoint) and its Zenoh listener accepts
/// connections (`zenoh`: a TCP endpoint). Errors if it exits first or after 20 s.
pub async fn wait_up(
    gw: &mut Gateway,
    counts: Option<&Shared>,
    zenoh: Option<SocketAddr>,
) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    let mut zenoh_up = zenoh.is_none();
    loop {
        if let Some(st) = gw.try_exit()? {
            bail!(
                "the gateway exited at start ({st}); {}:\n{}",
                gw.log.display(),
                gw.log_tail()
            );
        }
        if !zenoh_up && let Some(a) = zenoh {
            zenoh_up = tokio::net::TcpStream::connect(a).await.is_ok();
        }
        let mavlink_up = counts.is_none_or(|c| snapshot(c).forwarded_frames > 0);
        if zenoh_up && mavlink_up {
            return Ok(());
        }
        if tokio::time::Instant::now() > deadline {
            let what = match (mavlink_up, zenoh_up) {
                (false, false) => {
                    "forwarded no MAVLink frame of the board and its Zenoh listener did not open"
                }
                (false, true) => "forwarded no MAVLink frame of the board",
                _ => "did not open its Zenoh listener",
            };
            bail!(
                "the gateway {what} within 20 s; {}:\n{}",
                gw.log.display(),
                gw.log_tail()
            );
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// After the board has exited and the hold on its line is dropped: waits until the relay has
/// read the line to its end and every frame on it has come back through the gateway, or
/// `limit`. Returns whether they all did.
///
/// The line's end comes first: the board's last bytes may still be in the pty's buffers when
/// the board has exited, so counts equal before the relay has read them would stop the gateway
/// with the board's last frames still to forward.
pub async fn drain(shared: &Shared, limit: Duration) -> bool {
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        let (ended, c) = shared
            .lock()
            .map(|r| (r.board_line_ended, r.counts))
            .unwrap_or_default();
        if ended && c.forwarded_frames >= c.board_frames {
            return true;
        }
        if tokio::time::Instant::now() > deadline {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A board that wrote `frames` heartbeats on its line and exited, before the relay had
    /// read any of them: the far end opened, written and closed by this thread.
    fn board_wrote_and_exited(board: &Pty, frames: u8) -> u64 {
        let mut port = std::fs::OpenOptions::new()
            .write(true)
            .open(board.path())
            .unwrap();
        let mut bytes = 0;
        for seq in 0..frames {
            let f = gcs_heartbeat(seq).unwrap();
            port.write_all(f.as_bytes()).unwrap();
            bytes += f.as_bytes().len() as u64;
        }
        bytes
    }

    /// The gateway, as far as the relay and the drain see it: reads its end of the line and
    /// counts the frames as forwarded.
    async fn forwarding_gateway(gateway: transport::SerialAddress, shared: Shared) {
        let mut port = transport::serial::open_serial(&gateway).unwrap();
        let mut buf = [0u8; 4096];
        let mut scan = Scanner::new();
        while let Ok(n) = port.read(&mut buf).await {
            scan.push(&buf[..n]);
            while let Some(f) = scan.next_frame() {
                let len = f.as_bytes().len() as u64;
                bump(&shared, |c| {
                    c.forwarded_frames += 1;
                    c.forwarded_bytes += len;
                });
            }
        }
    }

    // One thread: the board has written and exited before the relay task first runs, so a
    // drain that trusted the counts alone (0 forwarded of 0 read) would end at once.
    #[tokio::test(flavor = "current_thread")]
    async fn the_drain_waits_for_the_board_line_to_end_before_it_trusts_the_counts() {
        let mut board = Pty::open().unwrap();
        let gateway = Pty::open().unwrap();
        let hold = board.take_far_end_hold().unwrap();
        let shared = Shared::default();
        let bytes = board_wrote_and_exited(&board, 12);
        let gw = tokio::spawn(forwarding_gateway(
            gateway.serial_address(57_600),
            shared.clone(),
        ));
        let relay = tokio::spawn(relay(board, gateway, shared.clone(), Default::default()));
        // The board has exited: the run lets its line end.
        drop(hold);
        assert!(drain(&shared, Duration::from_secs(10)).await);
        let c = snapshot(&shared);
        assert_eq!((c.board_frames, c.board_bytes), (12, bytes), "{c:?}");
        assert_eq!(
            (c.forwarded_frames, c.forwarded_bytes),
            (12, bytes),
            "{c:?}"
        );
        relay.abort();
        gw.abort();
    }

    #[test]
    fn zenoh_tcp_endpoints_give_their_address() {
        assert_eq!(
            zenoh_tcp_addr("tcp/127.0.0.1:7447"),
            Some("127.0.0.1:7447".parse().unwrap())
        );
        assert_eq!(
            zenoh_tcp_addr("tcp/[::1]:7447#iface=lo"),
            Some("[::1]:7447".parse().unwrap())
        );
        assert_eq!(zenoh_tcp_addr("tls/127.0.0.1:7447"), None);
        assert_eq!(zenoh_tcp_addr("tcp/localhost:7447"), None);
    }

    #[test]
    fn the_configuration_has_every_link_and_loopback_zenoh() {
        let links = Links {
            radio: Some("/dev/pts/7@57600".parse().unwrap()),
            can: Some("socketcand:127.0.0.1:29536/can0".into()),
            forward: Some("127.0.0.1:14550".parse().unwrap()),
        };
        let text =
            config_text(&links, Path::new("/tmp/run/gateway"), "tcp/127.0.0.1:7447").unwrap();
        let v: toml::Table = text.parse().unwrap();
        assert_eq!(v["name"].as_str(), Some(NAME));
        let serial = &v["input"]["mavlink_serial"][0];
        assert_eq!(serial["path"].as_str(), Some("/dev/pts/7"));
        assert_eq!(serial["baud"].as_integer(), Some(57600));
        assert_eq!(
            v["input"]["can"][0]["address"].as_str(),
            Some("socketcand:127.0.0.1:29536/can0")
        );
        assert_eq!(
            v["output"]["mavlink_forward"][0]["udp"].as_str(),
            Some("127.0.0.1:14550")
        );
        assert_eq!(
            v["output"]["mcap"]["dir"].as_str(),
            Some("/tmp/run/gateway")
        );
        let z = &v["zenoh"];
        assert_eq!(z["mode"].as_str(), Some("peer"));
        assert_eq!(
            z["listen"]["endpoints"][0].as_str(),
            Some("tcp/127.0.0.1:7447")
        );
        assert_eq!(z["scouting"]["multicast"]["enabled"].as_bool(), Some(false));
        assert_eq!(z["scouting"]["gossip"]["enabled"].as_bool(), Some(false));
    }

    #[test]
    fn links_left_out_are_absent() {
        let links = Links {
            radio: None,
            can: Some("socketcan:vcan0".into()),
            forward: None,
        };
        let text = config_text(&links, Path::new("g"), "tcp/127.0.0.1:1").unwrap();
        let v: toml::Table = text.parse().unwrap();
        assert!(v["input"].get("mavlink_serial").is_none());
        assert!(v["output"].get("mavlink_forward").is_none());
    }
}
