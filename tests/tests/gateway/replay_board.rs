//! A trial's bus replayed into a board on the bench (`gateway replay REC --to can:ADDR`): a
//! `bench run --gateway` in lockstep is recorded by the gateway, then the plant's frames of that
//! recording (`--exclude-can CONTROLLER,SerialMark`: not the recorded board's own frames, and
//! not the marks of a backup line the recording does not hold) are played on a fresh userspace
//! bus into a fresh `bench controller --lockstep`. Checked:
//!
//! * every plant frame of the recording reaches the bus, in order, and none of the recorded
//!   board's: the board's frames on the bus are the fresh board's alone;
//! * the fresh board answers every replayed `Sync` with its `ValveCommand`, and its commands and
//!   status frames are the recorded board's, byte for byte (lockstep stamps readings with the
//!   Sync's time, so the same frames in the same order give the same commands whatever the
//!   wall clock did); its phases go Inflate, Ascend, Hold as the recorded board's did, at the
//!   same Syncs;
//! * on the wall clock, each phase change comes when the recording says, to the replay's
//!   schedule (see [`WALL_TOLERANCE`]).

use crate::support;

use std::path::Path;
use std::process::Output;
use std::time::{Duration, Instant};

use logbook::LogFile;
use protocols::can::{AnyFrame, CanFrame};
use protocols::catalog::messages::{self, Message};
use support::{bin_dir, free_port, mcap_files, workspace};
use transport::{CanInterface, VirtualBus};

const FIXTURE: &str = "tests/fixtures/hil/gateway-70.toml";

/// The board's own frames (the DBC's `CONTROLLER` node): NextSync, ValveCommand, ControllerStatus,
/// ControllerHeartbeat.
const BOARD_IDS: [u32; 4] = [0x011, 0x020, 0x200, 0x702];
/// The plant's `SerialMark` (the backup line's byte count before a Sync).
const SERIAL_MARK: u32 = 0x00F;

/// How far a phase change on the replayed bus may be from its recorded time, on the wall
/// clock (from the first Sync of each). The replay's schedule is absolute, so an error never
/// accumulates: what is left is the lateness of the one Sync the change answers and the bus's
/// hops (replay -> hub -> board -> hub -> this test) against the recorded board's answer to
/// it. On this 2-core machine under a load of 5-6 from other builds, the replay of this
/// recording measured a lateness p99 of 12.6 ms (p50 1.0 ms), and `bench run` a lockstep
/// round trip p99 of 3.6 ms: 20 ms is their sum with a little over. Loaded further the check
/// can fail, and should: the replay would then no longer be on its schedule. The phases are
/// seconds apart, so 20 ms still says "when the recording says".
const WALL_TOLERANCE: Duration = Duration::from_millis(20);

fn text(o: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A frame and when it was seen (ns: the recording's log time, or since the test's start).
#[derive(Clone, Copy)]
struct Seen {
    at: u64,
    frame: CanFrame,
}

fn id(f: &CanFrame) -> u32 {
    f.id().raw()
}

fn is_board(f: &CanFrame) -> bool {
    BOARD_IDS.contains(&id(f))
}

/// Whether `f` is a `Stopping` heartbeat: the board's (`board`), else the plant's.
fn is_stopping(f: &CanFrame, board: bool) -> bool {
    use protocols::catalog::Decoded;
    match protocols::catalog::from_frame(f) {
        Ok(Decoded::Other(Message::ControllerHeartbeat(hb))) if board => {
            hb.state == messages::State::Stopping
        }
        Ok(Decoded::Other(Message::PlantHeartbeat(hb))) if !board => {
            hb.state == messages::State::Stopping
        }
        _ => false,
    }
}

/// The phase of a `ControllerStatus` frame.
fn phase(f: &CanFrame) -> Option<messages::Phase> {
    match protocols::catalog::from_frame(f) {
        Ok(protocols::catalog::Decoded::Other(Message::ControllerStatus(s))) => Some(s.phase),
        _ => None,
    }
}

/// The phase changes of a board's frames: (the phase, the index of the ValveCommand the
/// status follows, the time the status was seen).
fn phase_changes(frames: &[Seen]) -> Vec<(messages::Phase, usize, u64)> {
    let mut out: Vec<(messages::Phase, usize, u64)> = Vec::new();
    let mut commands = 0;
    for s in frames {
        if id(&s.frame) == 0x020 {
            commands += 1;
        }
        if let Some(p) = phase(&s.frame)
            && out.last().is_none_or(|(last, _, _)| *last != p)
        {
            out.push((p, commands, s.at));
        }
    }
    out
}

/// The recording's raw frames of `can0`, with their log times.
fn recorded_frames(path: &Path) -> Vec<Seen> {
    let log = LogFile::open(path).unwrap();
    log.messages()
        .unwrap()
        .iter()
        .filter(|m| m.topic == "/can_raw/can0")
        .map(
            |m| match protocols::candump::parse_frame(&m.data).unwrap() {
                AnyFrame::Classic(frame) => Seen {
                    at: m.log_time,
                    frame,
                },
                AnyFrame::Fd(_) => panic!("no CAN FD on the bench's bus"),
            },
        )
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_plants_frames_replayed_into_a_fresh_board_give_the_recorded_boards_commands() {
    tokio::task::spawn_blocking(bin_dir).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");

    // The trial: a lockstep run recorded by the gateway.
    let run = tokio::process::Command::new(bin_dir().join("bench"))
        .current_dir(workspace())
        .args(["run", FIXTURE, "--gateway", "--zenoh-listen"])
        .arg(format!("tcp/127.0.0.1:{}", free_port()))
        .arg("--out")
        .arg(&run_dir)
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .output();
    let run = tokio::time::timeout(Duration::from_secs(180), run)
        .await
        .expect("bench run ends in time")
        .unwrap();
    assert!(run.status.success(), "{}", text(&run));
    let files = mcap_files(&run_dir.join("gateway"));
    assert_eq!(files.len(), 1, "{files:?}");
    let recorded = recorded_frames(&files[0]);
    let recorded_board: Vec<Seen> = recorded
        .iter()
        .copied()
        .filter(|s| is_board(&s.frame))
        .collect();
    let recorded_plant: Vec<CanFrame> = recorded
        .iter()
        .map(|s| s.frame)
        .filter(|f| !is_board(f) && id(f) != SERIAL_MARK)
        .collect();
    let recorded_syncs = recorded_plant.iter().filter(|f| id(f) == 0x010).count();
    // Event-driven lockstep: a Sync at least at every one of the board's 50 Hz ticks of the 70 s.
    assert!(recorded_syncs >= 3_500, "{recorded_syncs} Syncs recorded");

    // The bench: a fresh bus, a fresh board on it, and this test listening.
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let listener = hub.join("can0", false).unwrap();
    let address = hub.address("can0");
    let mut board = tokio::process::Command::new(bin_dir().join("bench"))
        .current_dir(workspace())
        .args(["controller", "--lockstep", "--scenario", FIXTURE, "--can"])
        .arg(&address)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let joined = |n: usize| {
        let hub = &hub;
        move || {
            hub.member_stats()
                .iter()
                .filter(|m| m.peer != "local")
                .count()
                >= n
        }
    };
    support::wait_until(30, "the board on the bus", joined(1)).await;

    // Everything on the bus, stamped on arrival, until the board's last heartbeat (Stopping:
    // the replayed plant's last heartbeat said it stops), or the bus silent for `QUIET` after
    // the replay has ended (then what was seen says why the board did not stop).
    let t0 = Instant::now();
    let replay_done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let done = replay_done.clone();
    let collector = tokio::spawn(async move {
        const QUIET: Duration = Duration::from_secs(20);
        let mut seen = Vec::new();
        loop {
            let frame = match tokio::time::timeout(QUIET, listener.recv()).await {
                Ok(f) => f.unwrap(),
                Err(_) if done.load(std::sync::atomic::Ordering::Relaxed) => {
                    return (seen, listener.dropped(), false);
                }
                Err(_) => continue,
            };
            let at = t0.elapsed().as_nanos() as u64;
            seen.push(Seen { at, frame });
            if is_stopping(&frame, true) {
                return (seen, listener.dropped(), true);
            }
        }
    });

    let replay = tokio::process::Command::new(bin_dir().join("gateway"))
        .arg("replay")
        .arg(&files[0])
        .args(["--to", &format!("can:{address}")])
        .args(["--exclude-can", "CONTROLLER,SerialMark"])
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .output();
    let replay = tokio::time::timeout(Duration::from_secs(120), replay)
        .await
        .expect("the replay ends in time")
        .unwrap();
    replay_done.store(true, std::sync::atomic::Ordering::Relaxed);
    assert!(replay.status.success(), "{}", text(&replay));
    let (seen, dropped, stopped) = collector.await.unwrap();
    if !stopped {
        board.start_kill().ok();
        let out = board.wait_with_output().await.unwrap();
        let plant_seen = seen.iter().filter(|s| !is_board(&s.frame)).count();
        panic!(
            "the board did not stop after the replay: {} frames seen ({plant_seen} of the \
             plant's, of {} recorded; the plant's Stopping heartbeat {} on the bus, {} in the \
             recording), {dropped} lost by this test, hub members {:?}\nreplay: {}\nboard: {}",
            seen.len(),
            recorded_plant.len(),
            if seen.iter().any(|s| is_stopping(&s.frame, false)) {
                "seen"
            } else {
                "not seen"
            },
            if recorded_plant.iter().any(|f| is_stopping(f, false)) {
                "present"
            } else {
                "absent"
            },
            hub.member_stats(),
            text(&replay),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let board_out = tokio::time::timeout(Duration::from_secs(30), board.wait())
        .await
        .expect("the board exits")
        .unwrap();
    assert!(board_out.success(), "bench controller: {board_out}");
    assert_eq!(dropped, 0, "frames this test lost on the bus");
    for m in hub.member_stats() {
        assert_eq!(m.dropped, 0, "{m:?}");
    }

    // Every plant frame, in order; none of the recorded board's came from the replay.
    let plant: Vec<CanFrame> = seen
        .iter()
        .map(|s| s.frame)
        .filter(|f| !is_board(f))
        .collect();
    assert!(
        plant == recorded_plant,
        "the plant's frames on the bus differ from the recording's ({} of {})",
        plant.len(),
        recorded_plant.len()
    );
    let stdout = String::from_utf8_lossy(&replay.stdout);
    assert!(
        stdout.contains(&format!("can:{address}: {} written", recorded_plant.len())),
        "{}",
        text(&replay)
    );
    let fresh_board: Vec<Seen> = seen
        .iter()
        .copied()
        .filter(|s| is_board(&s.frame))
        .collect();

    // The fresh board's commands: one per Sync, the recorded board's byte for byte.
    let commands = |v: &[Seen]| -> Vec<CanFrame> {
        v.iter()
            .map(|s| s.frame)
            .filter(|f| id(f) == 0x020)
            .collect()
    };
    let (fresh_cmds, recorded_cmds) = (commands(&fresh_board), commands(&recorded_board));
    assert_eq!(fresh_cmds.len(), recorded_syncs);
    let first_diff = fresh_cmds
        .iter()
        .zip(&recorded_cmds)
        .position(|(a, b)| a != b);
    assert!(
        fresh_cmds.len() == recorded_cmds.len() && first_diff.is_none(),
        "the fresh board's ValveCommands differ from the recorded board's: {} and {}, first \
         difference at {first_diff:?}",
        fresh_cmds.len(),
        recorded_cmds.len()
    );
    let statuses = |v: &[Seen]| -> Vec<CanFrame> {
        v.iter()
            .map(|s| s.frame)
            .filter(|f| id(f) == 0x200)
            .collect()
    };
    assert!(statuses(&fresh_board) == statuses(&recorded_board));

    // The phases: the same, at the same Syncs, and on the wall clock when the recording says.
    let (fresh_phases, recorded_phases) =
        (phase_changes(&fresh_board), phase_changes(&recorded_board));
    let names = |v: &[(messages::Phase, usize, u64)]| -> Vec<messages::Phase> {
        v.iter().map(|p| p.0).collect()
    };
    assert_eq!(
        names(&recorded_phases),
        [
            messages::Phase::Inflate,
            messages::Phase::Ascend,
            messages::Phase::Hold
        ]
    );
    assert_eq!(names(&fresh_phases), names(&recorded_phases));
    let first_sync = |v: &[Seen]| v.iter().find(|s| id(&s.frame) == 0x010).unwrap().at;
    let (fresh_t0, recorded_t0) = (first_sync(&seen), first_sync(&recorded));
    for (f, r) in fresh_phases.iter().zip(&recorded_phases).skip(1) {
        assert_eq!(f.1, r.1, "{:?} after another Sync", f.0);
        let (fresh_at, recorded_at) = (f.2 - fresh_t0, r.2 - recorded_t0);
        let off = fresh_at.abs_diff(recorded_at);
        eprintln!(
            "{:?}: recorded at {:.3} s, replayed at {:.3} s ({:.2} ms apart)",
            f.0,
            recorded_at as f64 * 1e-9,
            fresh_at as f64 * 1e-9,
            off as f64 * 1e-6
        );
        assert!(
            off <= WALL_TOLERANCE.as_nanos() as u64,
            "{:?} replayed {:.2} ms from its recorded time",
            f.0,
            off as f64 * 1e-6
        );
    }
}
