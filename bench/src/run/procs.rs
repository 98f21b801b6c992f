//! The processes of a run: finding the sibling executables, starting them on the run's links
//! (the plant, hosting the bus or not; the gateway; the virtual board and its lines' tasks),
//! waiting for them to be up and on them.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::{Context, bail};
use plant_sim::device::link::{Record, Report};
use tokio::net::TcpListener;
use tokio::process::{Child, Command};

use super::Setup;
use super::child;
use super::gateway::{self, Gateway};
use super::lines::{drain_reader, pipe};
use super::links::{Links, TruthLink};
use bench::board::Timing;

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

fn spawn(exe: &Path, args: &[String], what: &str) -> anyhow::Result<Child> {
    child::ends_with_the_bench(&mut Command::new(exe))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {what} ({})", exe.display()))
}

pub(super) async fn wait_child(c: &mut Option<Child>) -> std::io::Result<std::process::ExitStatus> {
    match c {
        Some(c) => c.wait().await,
        None => std::future::pending().await,
    }
}

pub(super) async fn wait_gateway(
    g: &mut Option<gateway::Gateway>,
) -> std::io::Result<std::process::ExitStatus> {
    match g {
        Some(g) => g.exited().await,
        None => std::future::pending().await,
    }
}

/// The processes of a run once all are started.
pub(super) struct Procs {
    /// The plant.
    pub(super) plant: Child,
    /// The virtual controller board (`None`: a real board).
    pub(super) board: Option<Child>,
    /// The gateway (`--gateway`).
    pub(super) gateway: Option<Gateway>,
}

/// The plant's arguments but its bus: the scenario, the truth link, the NMEA line, the mode.
pub(super) fn plant_args(setup: &Setup, links: &Links) -> Vec<String> {
    let mut args = vec![
        "--scenario".to_string(),
        setup.scenario_path.display().to_string(),
        "--seed".into(),
        setup.file.scenario.seed.to_string(),
        "--truth".into(),
        links.truth_addr.clone(),
        "--truth-rate".into(),
        setup.truth_rate.to_string(),
        "--answer-timeout-ms".into(),
        setup.answer_timeout_ms.to_string(),
    ];
    if let Some(p) = &links.plant_nmea {
        args.push("--nmea".into());
        args.push(p.clone());
    }
    args.push(setup.mode.flag().into());
    if setup.per_step && setup.mode == Timing::Lockstep {
        args.push("--per-step".into());
    }
    args
}

/// Starts the plant and takes its truth link.
async fn start_plant(
    setup: &Setup,
    truth: &TcpListener,
    args: Vec<String>,
) -> anyhow::Result<(Child, TruthLink)> {
    let mut plant = spawn(&setup.plant_exe, &args, "plant-sim")?;
    let (stream, _) = tokio::select! {
        a = truth.accept() => a.context("accepting the truth link")?,
        st = plant.wait() => bail!("plant-sim exited before connecting its truth link ({})", st?),
        () = tokio::time::sleep(Duration::from_secs(30)) => bail!("plant-sim did not connect its truth link within 30 s"),
    };
    anyhow::Ok((plant, TruthLink::new(stream)))
}

/// Starts the plant hosting the bus and takes the bus's address from its truth link into
/// `links`.
pub(super) async fn host_bus(
    setup: &Setup,
    links: &mut Links,
    mut args: Vec<String>,
) -> anyhow::Result<(Child, TruthLink)> {
    args.extend(["--host-bus".into(), "127.0.0.1:0".into()]);
    // The board, the bench and the gateway: the plant sends nothing before all are on.
    let members = 2 + usize::from(setup.gateway.is_some());
    args.extend(["--bus-members".into(), members.to_string()]);
    let (mut plant, mut link) = start_plant(setup, &links.truth, args).await?;
    links.can_address = loop {
        if let Some(rec) = link.decoder.next_record()? {
            match rec {
                Record::Report(r) => match *r {
                    Report::Bus { address } => break address,
                    other => bail!("plant-sim sent {other:?} before its bus address"),
                },
                Record::Step(..) => bail!("plant-sim stepped before sending its bus address"),
            }
        }
        let n = tokio::select! {
            n = link.read() => n.context("reading the truth link")?,
            st = plant.wait() => bail!("plant-sim exited before hosting its bus ({})", st?),
        };
        if n == 0 {
            bail!("plant-sim closed its truth link before sending its bus address");
        }
    };
    Ok((plant, link))
}

/// Starts the plant on the bus the bench has joined (one the plant does not host).
pub(super) async fn join_bus(
    setup: &Setup,
    links: &Links,
    mut args: Vec<String>,
) -> anyhow::Result<(Child, TruthLink)> {
    args.extend(["--can".into(), links.can_address.clone()]);
    start_plant(setup, &links.truth, args).await
}

/// The gateway: on the board's radio and bus, before the board starts talking.
pub(super) fn start_gateway(setup: &Setup, links: &Links) -> anyhow::Result<Option<Gateway>> {
    Ok(match &setup.gateway {
        Some(g) => Some(Gateway::start(
            g,
            &gateway::Links {
                radio: links.gateway_radio.clone(),
                can: Some(links.can_address.clone()),
                forward: links.forward,
            },
        )?),
        None => None,
    })
}

/// The board: virtual (a process of ours on ptys) or real (`None`). The virtual board's lines
/// get their tasks: the telemetry line's reader (or the relay to the gateway) and the NMEA
/// relay.
pub(super) fn start_board(setup: &Setup, links: &mut Links) -> anyhow::Result<Option<Child>> {
    let Some(mut lines) = links.virtual_lines.take() else {
        return Ok(None);
    };
    let mut args = vec![
        "controller".to_string(),
        "--scenario".into(),
        setup.scenario_path.display().to_string(),
        "--can".into(),
        links.can_address.clone(),
        "--nmea".into(),
        format!("{}@38400", lines.board_nmea.path().display()),
        "--mavlink".into(),
        format!("{}@57600", lines.board_mav.path().display()),
    ];
    args.push(setup.mode.flag().into());
    let child = spawn(&setup.bench_exe, &args, "the virtual controller board")?;
    let taps = &mut links.taps;
    taps.hold_board_line(&mut lines.board_mav, lines.gateway_mav.is_none());
    taps.mavlink_task = Some(match lines.gateway_mav {
        Some(gw_end) => tokio::spawn(gateway::relay(
            lines.board_mav,
            gw_end,
            taps.radio.clone(),
            taps.mavlink_bytes.clone(),
        )),
        None => tokio::spawn(drain_reader(
            lines.board_mav,
            taps.mavlink_bytes.clone(),
            taps.board_texts.clone(),
        )),
    });
    taps.nmea_task = Some(tokio::spawn(pipe(
        lines.plant_nmea,
        lines.board_nmea,
        taps.nmea.clone(),
    )));
    Ok(Some(child))
}

/// Every member joins before traffic starts (see transport::hub): the bench's own, the board
/// and, with --gateway, the gateway. Only a bus the bench hosts is waited for here (the bench
/// hosts one only for the virtual board); a hosting plant waits for its members itself.
pub(super) async fn wait_members(
    links: &Links,
    board: &mut Option<Child>,
    gw: &mut Option<Gateway>,
) -> anyhow::Result<()> {
    let Some(h) = &links.hub else {
        return Ok(());
    };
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
        if let Some(c) = board.as_mut()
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
    Ok(())
}

/// Waits for the gateway to be up. Up means: the board's first MAVLink frame came back through
/// the gateway's router (its radio input and forward endpoint work) and its Zenoh listener
/// takes connections. On a bus the plant hosts, the plant's member count (the gateway is one)
/// adds that the gateway is on the bus before the first frame. Conditions, not delays: the
/// gateway's MCAP and Zenoh see the run from its first step however long the gateway takes to
/// start.
pub(super) async fn wait_gateway_up(
    setup: &Setup,
    links: &Links,
    gw: &mut Option<Gateway>,
) -> anyhow::Result<()> {
    if let (Some(g), Some(setup_gw)) = (gw.as_mut(), &setup.gateway) {
        gateway::wait_up(
            g,
            links.forward.is_some().then_some(&links.taps.radio),
            gateway::zenoh_tcp_addr(&setup_gw.zenoh_listen),
        )
        .await?;
    }
    Ok(())
}
