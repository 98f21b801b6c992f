//! `gateway replay` as a process: a recording played at 10x reaches an eclipse-zenoh subscriber
//! whole, in order, on the live keys under `replay/`, with the recorded gaps scaled; a seek
//! while paused delivers the latest value of every topic before the seek point and nothing
//! after it, and the queryables drive the replay; in a terminal (a pty) its keys drive it and
//! its progress bar shows them; a `.tlog` replays to a MAVLink UDP peer, CAN frames to a
//! virtual bus and an NMEA capture to Zenoh and to a serial port, every frame in order; bad
//! input is refused with exit status 2 before anything plays.

use crate::listening_session;
use logbook::JsonLog;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use test_support::{free_port, python};
use transport::CanInterface;
use zenoh::Wait;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");
const T0: u64 = 1_765_000_000_000_000_000;
const MS: u64 = 1_000_000;

/// One recorded message: topic, log time, payload.
#[derive(Debug, Clone)]
struct Rec {
    topic: &'static str,
    t: u64,
    data: Vec<u8>,
}

/// A recording of the gateway's shape, 60 messages over about 42 s, gaps of 400 to 1000 ms:
/// raw CAN frames, decoded CAN signals, decoded MAVLink (with its header), a bench topic.
/// At 10x the gaps are 40 to 100 ms: long beside the few milliseconds a process waits for a
/// core when the test binary's other test runs beside it on a 2-core machine, so the check
/// measures the schedule, not the machine's load (the replay's own lateness is a benchmark).
fn make_recording(path: &Path) -> Vec<Rec> {
    let mut log = JsonLog::create(path).unwrap();
    let can_raw = log
        .raw_channel("/can_raw/can0", "candump", BTreeMap::new())
        .unwrap();
    let can = log
        .channel_with_schema("/can/can0/Depth", "can.Depth", b"{}")
        .unwrap();
    let hb = log
        .channel_with_schema("/mavlink/HEARTBEAT", "mavlink.HEARTBEAT", b"{}")
        .unwrap();
    let phase = log
        .channel_with_schema("/hil/phase", "hil.Phase", b"{}")
        .unwrap();
    let mut t = T0;
    let mut recs = Vec::new();
    for i in 0..60u64 {
        t += (400 + (i * 37) % 601) * MS;
        let (topic, ch, data) = match i % 4 {
            0 => ("/can_raw/can0", can_raw, format!("110#{:08X}", 1000 + i)),
            1 => (
                "/can/can0/Depth",
                can,
                format!(r#"{{"i":{i},"depth_m":{}}}"#, 30 - i / 4),
            ),
            2 => (
                "/mavlink/HEARTBEAT",
                hb,
                format!(
                    r#"{{"header":{{"system_id":1,"component_id":1,"sequence":{i}}},"message":{{"type":"HEARTBEAT","i":{i}}}}}"#
                ),
            ),
            _ => ("/hil/phase", phase, format!(r#"{{"i":{i}}}"#)),
        };
        log.write_bytes(ch, t, t, data.as_bytes()).unwrap();
        recs.push(Rec {
            topic,
            t,
            data: data.into_bytes(),
        });
    }
    log.finish().unwrap();
    recs
}

/// The keys a recorded message goes out on under the replay prefix, in order.
fn keys_of(r: &Rec) -> Vec<&'static str> {
    match r.topic {
        "/can_raw/can0" => vec!["replay/can_raw/can0"],
        "/can/can0/Depth" => vec!["replay/can/can0/Depth"],
        "/mavlink/HEARTBEAT" => vec!["replay/mavlink/out", "replay/mavlink/1/1/HEARTBEAT"],
        _ => vec!["replay/hil/phase"],
    }
}

const DATA_KEYS: &str = "replay/can_raw/**,replay/can/**,replay/mavlink/**,replay/hil/**";

/// The samples `recs` go out as, in order: key, payload, recorded time.
fn samples_of<'r>(recs: impl IntoIterator<Item = &'r Rec>) -> Vec<(&'static str, &'r [u8], u64)> {
    recs.into_iter()
        .flat_map(|r| keys_of(r).into_iter().map(|k| (k, r.data.as_slice(), r.t)))
        .collect()
}

/// What a seek to `at` sends first: the latest message of each topic before it, in recorded
/// order (a forward read of what was written, not the replay's index).
fn latest_before(recs: &[Rec], at: u64) -> Vec<&Rec> {
    let mut latest: BTreeMap<&str, &Rec> = BTreeMap::new();
    for r in recs.iter().filter(|r| r.t < at) {
        latest.insert(r.topic, r);
    }
    let mut want: Vec<&Rec> = latest.into_values().collect();
    want.sort_by_key(|r| r.t);
    want
}

fn replay(args: &[&str]) -> Child {
    Command::new(BIN)
        .arg("replay")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Starts `gateway replay LOG --to zenoh --connect ENDPOINT --paused --name NAME EXTRA...` and
/// waits for its liveliness token on `peer`.
async fn paused_replay(
    peer: &zenoh::Session,
    log: &Path,
    endpoint: &str,
    name: &str,
    extra: &[&str],
) -> Child {
    let mut args = vec![
        log.to_str().unwrap(),
        "--to",
        "zenoh",
        "--connect",
        endpoint,
    ];
    args.extend(["--paused", "--name", name]);
    args.extend_from_slice(extra);
    let child = replay(&args);
    wait_alive(peer, &format!("replay/{name}/alive")).await;
    child
}

/// Plays the replay `name` through its queryable; it must say it is playing.
async fn play(peer: &zenoh::Session, name: &str) {
    let status = control(peer, &format!("replay/{name}/play")).await.unwrap();
    assert_eq!(status["state"], "playing", "{status}");
}

fn finished(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

async fn wait_alive(session: &zenoh::Session, key: &str) {
    for _ in 0..300 {
        let replies = session.liveliness().get(key).await.unwrap();
        if let Ok(r) = replies.recv_async().await
            && r.result().is_ok()
        {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{key} never appeared");
}

/// Queries a control; `Ok(status)` or the error reply's text.
async fn control(session: &zenoh::Session, selector: &str) -> Result<serde_json::Value, String> {
    let replies = session
        .get(selector)
        .timeout(Duration::from_secs(10))
        .await
        .unwrap();
    let r = replies.recv_async().await.expect("a reply");
    match r.result() {
        Ok(s) => Ok(serde_json::from_slice(&s.payload().to_bytes()).unwrap()),
        Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
    }
}

/// A sample: key, payload, timestamp (ns).
type Sample = (String, Vec<u8>, u64);

#[derive(Clone, Default)]
struct Collected(Arc<Mutex<Vec<Sample>>>);

fn collect(
    session: &zenoh::Session,
    keys: &str,
) -> (Collected, Vec<zenoh::pubsub::Subscriber<()>>) {
    let c = Collected::default();
    let subs = keys
        .split(',')
        .map(|k| {
            let c = c.clone();
            session
                .declare_subscriber(k.to_owned())
                .callback(move |s| {
                    let t = s
                        .timestamp()
                        .map(|t| t.get_time().to_duration().as_nanos() as u64)
                        .unwrap_or(0);
                    c.0.lock().unwrap().push((
                        s.key_expr().as_str().to_owned(),
                        s.payload().to_bytes().into_owned(),
                        t,
                    ))
                })
                .wait()
                .unwrap()
        })
        .collect();
    (c, subs)
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_10x_a_python_subscriber_gets_every_message_in_order_on_the_replay_keys_with_the_gaps_scaled()
 {
    let dir = tempfile::tempdir().unwrap();
    let rec_path = dir.path().join("trial.mcap");
    let recs = make_recording(&rec_path);
    let expected: Vec<(&str, &[u8])> = recs
        .iter()
        .flat_map(|r| keys_of(r).into_iter().map(|k| (k, r.data.as_slice())))
        .collect();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let peer = listening_session(port).await;

    let mut sub = Command::new(python())
        .arg(test_support::workspace().join("tests/python/gateway_interop.py"))
        .args(["collect", &endpoint, DATA_KEYS, &expected.len().to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stdout = sub.stdout.take().unwrap();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines() {
            let _ = tx.send(l.unwrap());
        }
    });
    // The subscriber says it is ready once a probe of ours came to it through the peer: its
    // subscriptions are known there (declared before the probe's, on the same link).
    let mut ready = None;
    for _ in 0..1200 {
        peer.put("probe/replay", "probe").await.unwrap();
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(50)) {
            ready = Some(l);
            break;
        }
    }
    let ready: serde_json::Value = serde_json::from_str(&ready.expect("the subscriber")).unwrap();
    assert_eq!(ready["event"], "ready");

    let child = paused_replay(&peer, &rec_path, &endpoint, "trial", &["--rate", "10"]).await;
    play(&peer, "trial").await;

    let done: serde_json::Value =
        serde_json::from_str(&rx.recv_timeout(Duration::from_secs(90)).unwrap()).unwrap();
    assert_eq!(done["event"], "done");
    let out = finished(child);
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("60 messages sent"), "{}", text(&out));
    assert!(
        stdout.contains("lateness against the schedule over 60"),
        "{}",
        text(&out)
    );

    let samples = done["samples"].as_array().unwrap();
    let got: Vec<(String, Vec<u8>)> = samples
        .iter()
        .map(|s| {
            (
                s[0].as_str().unwrap().to_owned(),
                hex::decode(s[1].as_str().unwrap()).unwrap(),
            )
        })
        .collect();
    assert_eq!(
        got.len(),
        expected.len(),
        "every message once, nothing more"
    );
    for (i, ((k, d), (ek, ed))) in got.iter().zip(&expected).enumerate() {
        assert_eq!(
            (k.as_str(), d.as_slice()),
            (*ek, *ed),
            "sample {i} out of order or wrong"
        );
    }
    // Inter-arrival against the recorded gaps / 10: the first sample of each message.
    let mut arrivals = Vec::new();
    let mut i = 0;
    for r in &recs {
        arrivals.push(samples[i][2].as_u64().unwrap());
        i += keys_of(r).len();
    }
    let mut errors: Vec<f64> = recs
        .windows(2)
        .zip(arrivals.windows(2))
        .map(|(r, a)| {
            let want = (r[1].t - r[0].t) as f64 / 10.0;
            let got = a[1] as f64 - a[0] as f64;
            (got - want).abs() / want
        })
        .collect();
    let p90 = quantile(&mut errors, 0.9);
    assert!(
        p90 <= 0.10,
        "inter-arrival times off the scaled recording by {:.1} % at p90 (max {:.1} %)\n{}",
        p90 * 100.0,
        errors.last().unwrap() * 100.0,
        text(&out)
    );
    let _ = sub.wait();
    peer.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_seek_while_paused_delivers_the_latest_values_then_step_and_rate_drive_it() {
    let dir = tempfile::tempdir().unwrap();
    let rec_path = dir.path().join("trial.mcap");
    let recs = make_recording(&rec_path);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let peer = listening_session(port).await;
    let (got, _subs) = collect(&peer, DATA_KEYS);
    let (statuses, _ssub) = collect(&peer, "replay/seeker/status");
    let child = paused_replay(&peer, &rec_path, &endpoint, "seeker", &[]).await;

    // Seek to 7 s after the first message: the latest of each topic before it, checked against
    // a forward read of what was written.
    let at = recs[0].t + 7_000 * MS;
    let want_samples = samples_of(latest_before(&recs, at));
    let status = control(&peer, "replay/seeker/seek?t=7").await.unwrap();
    assert_eq!(status["state"], "paused");
    assert_eq!(status["position_ns"].as_u64(), Some(at));
    wait_for(|| (got.0.lock().unwrap().len() >= want_samples.len()).then_some(())).await;
    // Paused: nothing from the seek point on comes by itself.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let seen = got.0.lock().unwrap().clone();
    assert_eq!(
        seen.len(),
        want_samples.len(),
        "the latest values and no more"
    );
    for ((k, d, t), (wk, wd, wt)) in seen.iter().zip(&want_samples) {
        assert_eq!((k.as_str(), d.as_slice()), (*wk, *wd));
        // The sample's timestamp is the recorded time (to NTP64's 2^-32 s).
        assert!(
            t.abs_diff(*wt) <= 1,
            "timestamp {t} for a message recorded at {wt}"
        );
    }

    // Two messages by step, the first at or after the seek point.
    let next: Vec<&Rec> = recs.iter().filter(|r| r.t >= at).take(2).collect();
    let n_next: usize = next.iter().map(|r| keys_of(r).len()).sum();
    control(&peer, "replay/seeker/step?n=2").await.unwrap();
    wait_for(|| (got.0.lock().unwrap().len() >= want_samples.len() + n_next).then_some(())).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let after = got.0.lock().unwrap()[want_samples.len()..].to_vec();
    let after: Vec<&[u8]> = after.iter().map(|(_, d, _)| d.as_slice()).collect();
    let want_after: Vec<&[u8]> = next
        .iter()
        .flat_map(|r| keys_of(r).into_iter().map(|_| r.data.as_slice()))
        .collect();
    assert_eq!(after, want_after);

    // Refused controls say why; the replay goes on.
    let e = control(&peer, "replay/seeker/rate?x=5000")
        .await
        .unwrap_err();
    assert!(e.contains("0.01 to 1000"), "{e}");
    let e = control(&peer, "replay/seeker/seek?t=1h").await.unwrap_err();
    assert!(e.contains("outside the recording"), "{e}");
    // To the end at the fastest rate: the process ends by itself with every message sent.
    control(&peer, "replay/seeker/rate?x=max").await.unwrap();
    control(&peer, "replay/seeker/play").await.unwrap();
    let out = tokio::task::spawn_blocking(move || finished(child))
        .await
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let last: serde_json::Value =
        serde_json::from_slice(&statuses.0.lock().unwrap().last().unwrap().1).unwrap();
    assert_eq!(last["state"], "ended", "{last}");
    peer.close().await.unwrap();
}

async fn wait_for<T>(f: impl FnMut() -> Option<T>) -> T {
    wait_for_or(f, || "timed out".into()).await
}

/// Polls `f` every 25 ms until it gives a value; after 10 s, panics with `why()` (what was
/// awaited, and what came instead).
async fn wait_for_or<T>(mut f: impl FnMut() -> Option<T>, why: impl FnOnce() -> String) -> T {
    for _ in 0..400 {
        if let Some(v) = f() {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    panic!("timed out: {}", why());
}

/// A terminal for the replay under test, as a user's is when the replay starts: a pty in line
/// mode with echo, 24 rows of 120 columns. The replay has its slave end as standard input and
/// error; the test types on the master and reads what is drawn there (a thread reads it, so
/// the replay never waits on a full terminal).
struct Terminal {
    master: std::fs::File,
    slave: std::os::fd::OwnedFd,
    screen: Arc<Mutex<Vec<u8>>>,
}

impl Terminal {
    fn open() -> Terminal {
        use rustix::fs::{Mode, OFlags};
        use rustix::pty::OpenptFlags;
        let master =
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
                .unwrap();
        rustix::pty::grantpt(&master).unwrap();
        rustix::pty::unlockpt(&master).unwrap();
        let name = rustix::pty::ptsname(&master, Vec::new()).unwrap();
        let slave = rustix::fs::open(
            name.as_c_str(),
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC,
            Mode::empty(),
        )
        .unwrap();
        let size = rustix::termios::Winsize {
            ws_row: 24,
            ws_col: 120,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        rustix::termios::tcsetwinsize(&slave, size).unwrap();
        let screen = Arc::new(Mutex::new(Vec::new()));
        let mut reader = std::fs::File::from(master.try_clone().unwrap());
        let drawn = screen.clone();
        // Until the last descriptor of the slave end closes (EIO).
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n @ 1..) = std::io::Read::read(&mut reader, &mut buf) {
                drawn.lock().unwrap().extend_from_slice(&buf[..n]);
            }
        });
        Terminal {
            master: std::fs::File::from(master),
            slave,
            screen,
        }
    }

    /// The slave end, for a standard stream of the process under test.
    fn stdio(&self) -> Stdio {
        Stdio::from(self.slave.try_clone().unwrap())
    }

    /// Whether the terminal is in line mode with echo (as the replay must leave it).
    fn line_mode(&self) -> bool {
        use rustix::termios::LocalModes;
        let t = rustix::termios::tcgetattr(&self.slave).unwrap();
        t.local_modes
            .contains(LocalModes::ICANON | LocalModes::ECHO)
    }

    /// Whether the terminal is out of line mode and echo (keys reach the replay as pressed).
    fn raw_keys(&self) -> bool {
        use rustix::termios::LocalModes;
        let t = rustix::termios::tcgetattr(&self.slave).unwrap();
        !t.local_modes
            .intersects(LocalModes::ICANON | LocalModes::ECHO)
    }

    /// What was drawn from byte `from` of the screen on.
    fn drawn(&self, from: usize) -> String {
        String::from_utf8_lossy(&self.screen.lock().unwrap()[from..]).into_owned()
    }

    /// Presses `key`: where the statuses and the screen were before it.
    fn press(&mut self, key: &[u8], statuses: &Collected) -> Pressed {
        let before = Pressed {
            statuses: statuses.0.lock().unwrap().len(),
            screen: self.screen.lock().unwrap().len(),
        };
        std::io::Write::write_all(&mut self.master, key).unwrap();
        before
    }

    /// Waits for the progress bar to show `line` in what was drawn since `p`.
    async fn shows(&self, p: &Pressed, line: &str) {
        wait_for_or(
            || self.drawn(p.screen).contains(line).then_some(()),
            || {
                format!(
                    "the bar showing {line:?}; drawn since the key: {:?}",
                    self.drawn(p.screen)
                )
            },
        )
        .await
    }
}

/// Where the statuses and the screen were when a key was pressed.
struct Pressed {
    statuses: usize,
    screen: usize,
}

/// The replay's statuses, parsed, in the order they were published.
fn statuses(c: &Collected) -> Vec<serde_json::Value> {
    c.0.lock()
        .unwrap()
        .iter()
        .map(|(_, d, _)| serde_json::from_slice(d).unwrap())
        .collect()
}

/// The first status published after the key `p` for which `new` holds (what the key changes:
/// a status published before the key came in, still on its way, is not taken for its answer).
async fn status_after(
    c: &Collected,
    p: &Pressed,
    new: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    wait_for_or(
        || statuses(c).into_iter().skip(p.statuses).find(|s| new(s)),
        || {
            format!(
                "a new status after the key; published since: {:?}",
                &statuses(c)[p.statuses..]
            )
        },
    )
    .await
}

/// Waits for the samples `want` (key, payload, recorded time), then checks that they came in
/// that order, and nothing else.
async fn received(got: &Collected, want: &[(&str, &[u8], u64)]) {
    let seen = wait_for_or(
        || Some(got.0.lock().unwrap().clone()).filter(|s| s.len() >= want.len()),
        || {
            format!(
                "{} samples; got {}",
                want.len(),
                got.0.lock().unwrap().len()
            )
        },
    )
    .await;
    assert_eq!(seen.len(), want.len(), "these samples and no more");
    for (i, ((k, d, t), (wk, wd, wt))) in seen.iter().zip(want).enumerate() {
        assert_eq!((k.as_str(), d.as_slice()), (*wk, *wd), "sample {i}");
        // The sample's timestamp is the recorded time (to NTP64's 2^-32 s).
        assert!(
            t.abs_diff(*wt) <= 1,
            "sample {i}: timestamp {t}, recorded {wt}"
        );
    }
}

/// The progress bar's words for a status (`0.6 / 18.0 s  2x  paused  15664 sent`).
fn bar(offset_s: f64, length_s: f64, rate: f64, state: &str, sent: u64) -> String {
    format!("{offset_s:.1} / {length_s:.1} s  {rate}x  {state}  {sent} sent")
}

/// A replay killed if the test ends before it does: driven from a terminal, it waits at the
/// end for keys.
struct Replaying(Option<Child>);

impl Replaying {
    /// Waits (20 s at most) for the process to end by itself.
    fn exited(mut self) -> Output {
        let mut child = self.0.take().unwrap();
        for _ in 0..800 {
            if child.try_wait().unwrap().is_some() {
                return child.wait_with_output().unwrap();
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        let _ = child.kill();
        let out = child.wait_with_output().unwrap();
        panic!("the replay did not end\n{}", text(&out));
    }
}

impl Drop for Replaying {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The keys through a pty, as a user presses them, checked on the replay's published status
/// and on the progress bar it draws: `+` `+` `-` step the rate 1x, 2x, 5x, 2x; the right arrow,
/// paused, seeks 10 s on and sends the latest value of every topic before that point at once,
/// and nothing after it; the left arrow goes back to the start; `.` sends one message; space
/// plays and pauses; `q` stops it ("stopped before the end") with the terminal as it was.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_a_terminal_the_keys_drive_the_replay_and_its_bar_shows_them() {
    let dir = tempfile::tempdir().unwrap();
    let rec_path = dir.path().join("trial.mcap");
    let recs = make_recording(&rec_path);
    let start = recs[0].t;
    let length_s = (recs.last().unwrap().t + 1 - start) as f64 * 1e-9;
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let peer = listening_session(port).await;
    let (got, _subs) = collect(&peer, DATA_KEYS);
    let (published, _ssub) = collect(&peer, "replay/keys/status");
    let mut term = Terminal::open();
    assert!(term.line_mode(), "a fresh pty is in line mode with echo");
    let child = Replaying(Some(
        Command::new(BIN)
            .arg("replay")
            .args([rec_path.to_str().unwrap(), "--to", "zenoh", "--connect"])
            .args([endpoint.as_str(), "--paused", "--name", "keys"])
            .stdin(term.stdio())
            .stdout(Stdio::piped())
            .stderr(term.stdio())
            .spawn()
            .unwrap(),
    ));
    wait_alive(&peer, "replay/keys/alive").await;
    // A key pressed before the replay takes the terminal out of line mode would wait there for
    // a line end (and be echoed).
    wait_for_or(
        || term.raw_keys().then_some(()),
        || "the terminal out of line mode".into(),
    )
    .await;
    let field = |s: &serde_json::Value, k: &str| s[k].as_u64().unwrap();

    // `+` `+` `-`: the rates the keys step through from 1x.
    let mut rate = 1.0;
    for (key, want) in [(b"+", 2.0), (b"+", 5.0), (b"-", 2.0)] {
        let p = term.press(key, &published);
        let s = status_after(&published, &p, |s| s["rate"] != rate).await;
        assert_eq!(
            s["rate"].as_f64(),
            Some(want),
            "{} at {rate}x: {s}",
            key[0] as char
        );
        assert_eq!(s["state"], "paused", "{s}");
        term.shows(&p, &bar(0.0, length_s, want, "paused", 0)).await;
        rate = want;
    }

    // The right arrow, paused: 10 s on, the latest value of each topic before it sent at once
    // (the status says so once they have gone), nothing from the seek point on.
    let at = start + 10_000 * MS;
    let latest = latest_before(&recs, at);
    assert_eq!(latest.len(), 4, "every topic spoke in the first 10 s");
    let p = term.press(b"\x1b[C", &published);
    let s = status_after(&published, &p, |s| s["position_ns"] != start).await;
    assert_eq!(s["position_ns"].as_u64(), Some(at), "{s}");
    assert_eq!(s["state"], "paused", "{s}");
    let s = status_after(&published, &p, |s| s["sent"] != 0).await;
    assert_eq!(field(&s, "sent"), latest.len() as u64, "{s}");
    assert_eq!(s["position_ns"].as_u64(), Some(at), "{s}");
    term.shows(&p, &bar(10.0, length_s, 2.0, "paused", latest.len() as u64))
        .await;
    let mut want = samples_of(latest.iter().copied());
    received(&got, &want).await;

    // The left arrow: back to the start (nothing is before it to send).
    let p = term.press(b"\x1b[D", &published);
    let s = status_after(&published, &p, |s| s["position_ns"] != at).await;
    assert_eq!(s["position_ns"].as_u64(), Some(start), "{s}");
    assert_eq!(field(&s, "sent"), latest.len() as u64, "{s}");
    term.shows(&p, &bar(0.0, length_s, 2.0, "paused", latest.len() as u64))
        .await;

    // `.`: one message, the first, and paused still.
    let p = term.press(b".", &published);
    let sent = latest.len() as u64;
    let s = status_after(&published, &p, |s| field(s, "sent") != sent).await;
    assert_eq!(field(&s, "sent"), sent + 1, "one message: {s}");
    assert_eq!(s["state"], "paused", "{s}");
    assert_eq!(s["position_ns"].as_u64(), Some(start), "{s}");
    term.shows(&p, &bar(0.0, length_s, 2.0, "paused", sent + 1))
        .await;
    want.extend(samples_of(&recs[..1]));
    received(&got, &want).await;

    // Space plays on at 2x (two more messages on the schedule), space pauses.
    let p = term.press(b" ", &published);
    let s = status_after(&published, &p, |s| s["state"] != "paused").await;
    assert_eq!(s["state"], "playing", "{s}");
    assert_eq!(s["rate"].as_f64(), Some(2.0), "{s}");
    status_after(&published, &p, |s| field(s, "sent") >= sent + 3).await;
    term.shows(&p, "2x  playing").await;
    let p = term.press(b" ", &published);
    let s = status_after(&published, &p, |s| s["state"] != "playing").await;
    assert_eq!(s["state"], "paused", "{s}");
    let paused_at = field(&s, "sent");
    let played = (paused_at - sent) as usize;
    assert!(played >= 3, "{s}");
    let last = &recs[played - 1];
    assert_eq!(
        s["position_ns"].as_u64(),
        Some(last.t),
        "the last sent: {s}"
    );
    let offset_s = (last.t - start) as f64 * 1e-9;
    term.shows(&p, &bar(offset_s, length_s, 2.0, "paused", paused_at))
        .await;
    want.extend(samples_of(&recs[1..played]));
    received(&got, &want).await;

    // `q`: stopped, nothing sent after the pause, the terminal as it was.
    term.press(b"q", &published);
    let out = tokio::task::spawn_blocking(move || child.exited())
        .await
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!(
            "{paused_at} messages sent (stopped before the end)"
        )),
        "{}",
        text(&out)
    );
    let last = statuses(&published).pop().unwrap();
    assert_eq!(field(&last, "sent"), paused_at, "{last}");
    assert_eq!(last["state"], "paused", "{last}");
    assert!(
        term.line_mode(),
        "the terminal is back in line mode with echo"
    );
    peer.close().await.unwrap();
}

#[test]
fn a_tlog_replays_to_a_mavlink_udp_peer_every_frame_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("flight.tlog");
    let frames = crate::convert::make_tlog(&tlog);
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let to = format!("mavlink:udp:{}", sock.local_addr().unwrap());
    let child = replay(&[tlog.to_str().unwrap(), "--to", &to, "--max"]);
    let mut got = Vec::new();
    let mut buf = [0u8; 400];
    while got.len() < frames.len() {
        let n = sock.recv(&mut buf).expect("a datagram");
        got.push(buf[..n].to_vec());
    }
    let out = finished(child);
    assert!(out.status.success(), "{}", text(&out));
    let want: Vec<Vec<u8>> = frames.into_iter().map(|(_, f)| f).collect();
    assert_eq!(got, want);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{to}: {} written", want.len())),
        "{}",
        text(&out)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recorded_can_frames_replay_onto_a_virtual_bus_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let rec_path = dir.path().join("trial.mcap");
    let recs = make_recording(&rec_path);
    let hub = transport::VirtualBus::start("127.0.0.1:0").await.unwrap();
    let member = hub.join("can0", false).unwrap();
    let to = format!("can:{}", hub.address("can0"));
    let child = replay(&[rec_path.to_str().unwrap(), "--to", &to, "--rate", "1000"]);
    let want: Vec<Vec<u8>> = recs
        .iter()
        .filter(|r| r.topic == "/can_raw/can0")
        .map(|r| r.data.clone())
        .collect();
    let mut got = Vec::new();
    while got.len() < want.len() {
        let f = tokio::time::timeout(Duration::from_secs(20), member.recv())
            .await
            .expect("a frame")
            .unwrap();
        let mut text = Vec::new();
        protocols::candump::emit_frame(&protocols::can::AnyFrame::Classic(f), &mut text);
        got.push(text);
    }
    assert_eq!(got, want);
    let out = tokio::task::spawn_blocking(move || finished(child))
        .await
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_refused_by_name_with_status_2_before_anything_plays() {
    let dir = tempfile::tempdir().unwrap();
    let rec_path = dir.path().join("trial.mcap");
    make_recording(&rec_path);
    let rec = rec_path.to_str().unwrap();
    let junk = dir.path().join("notes.txt");
    std::fs::write(&junk, "not a log at all\n").unwrap();
    let refused = |args: &[&str], says: &str| {
        let out = finished(replay(args));
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "wanted {says:?} in:\n{}", text(&out));
        assert!(out.stdout.is_empty(), "{}", text(&out));
    };
    refused(
        &[junk.to_str().unwrap(), "--to", "zenoh"],
        "notes.txt: not a log",
    );
    refused(
        &[rec, "--to", "zenoh", "--topics", "^/nothing"],
        "no topic of",
    );
    refused(&[rec, "--to", "radio"], "--to radio: one of zenoh");
    refused(&[rec, "--to", "zenoh", "--rate", "0"], "--rate: rate 0");
    refused(
        &[rec, "--to", "zenoh", "--start", "1h"],
        "holds none of the recording",
    );
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let closed_port = closed.local_addr().unwrap().port();
    drop(closed);
    let to = format!("mavlink:tcp:127.0.0.1:{closed_port}");
    refused(&[rec, "--to", &to], &format!("--to {to}: "));

    // A live gateway's token on the keys: --as-live is refused, and nothing was published.
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let peer = listening_session(port).await;
    let _token = peer
        .liveliness()
        .declare_token("gateway/boat/alive")
        .await
        .unwrap();
    let (got, _subs) = collect(&peer, "mavlink/**,can/**,can_raw/**,hil/**");
    let args: Vec<String> = [
        rec,
        "--to",
        "zenoh",
        "--connect",
        &endpoint,
        "--as-live",
        "--max",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let out = tokio::task::spawn_blocking(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        finished(replay(&args))
    })
    .await
    .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("live gateway boat is on these keys"),
        "{}",
        text(&out)
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(got.0.lock().unwrap().is_empty());
    peer.close().await.unwrap();
}

/// A raw NMEA 0183 capture as a GPS receiver and the hull's transducers send it, CRLF line
/// ends: a pressure reading before the first fix, then three bursts, each a fix (RMC with its
/// date, or GGA) and the readings that follow it (GSA, XDR, MTW). Each line (without its end)
/// with the time it is paced at: its burst's UTC, the reading before the first fix at the
/// first. The times are Unix seconds from `date -u -d 2026-07-04T20:15:30Z +%s`, not from the
/// gateway's arithmetic.
fn make_nmea_capture(path: &Path) -> Vec<(String, u64)> {
    let t0 = 1_783_196_130 * 1000 * MS;
    let bursts: [(u64, &[&str]); 4] = [
        (t0, &["YXXDR,P,1.01325,B,BARO"]),
        (
            t0,
            &[
                "GPRMC,201530.00,A,4807.038,N,01131.000,E,022.4,084.4,040726,003.1,W",
                "GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1",
                "YXMTW,12.5,C",
                "YXXDR,C,12.5,C,WATER",
            ],
        ),
        (
            t0 + 1000 * MS,
            &[
                "GPGGA,201531.00,4807.040,N,01131.002,E,1,08,0.9,545.4,M,46.9,M,,",
                "YXXDR,P,1.01320,B,BARO",
                "YXMTW,12.6,C",
            ],
        ),
        (
            t0 + 2500 * MS,
            &[
                "GPRMC,201532.50,A,4807.042,N,01131.004,E,022.4,084.4,040726,003.1,W",
                "YXXDR,P,1.01318,B,BARO",
                "YXMTW,12.7,C",
            ],
        ),
    ];
    let lines: Vec<(String, u64)> = bursts
        .iter()
        .flat_map(|(t, bodies)| {
            bodies.iter().map(move |b| {
                let sum = protocols::nmea::checksum(b.as_bytes());
                (format!("${b}*{sum:02X}"), *t)
            })
        })
        .collect();
    let text: String = lines.iter().map(|(l, _)| format!("{l}\r\n")).collect();
    std::fs::write(path, text).unwrap();
    lines
}

/// An NMEA capture (named like a candump log: its content says what it is) replayed to Zenoh:
/// every line, in order, on the capture's raw key under `replay/`, stamped with the UTC time
/// its burst gave; nothing on the decoded sentences' keys.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_nmea_capture_replays_to_zenoh_every_sentence_in_order_at_its_own_utc_times() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("capture.log");
    let lines = make_nmea_capture(&cap);
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let peer = listening_session(port).await;
    let (got, _subs) = collect(&peer, "replay/nmea_raw/**,replay/nmea/**");
    let child = Replaying(Some(
        paused_replay(&peer, &cap, &endpoint, "gps", &["--rate", "10"]).await,
    ));
    play(&peer, "gps").await;
    let out = tokio::task::spawn_blocking(move || child.exited())
        .await
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{} messages sent;", lines.len())),
        "{}",
        text(&out)
    );
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("paced by the UTC times of its 3 RMC, GGA, GLL and ZDA sentences"),
        "{}",
        text(&out)
    );
    let want: Vec<(&str, &[u8], u64)> = lines
        .iter()
        .map(|(l, t)| ("replay/nmea_raw/capture", l.as_bytes(), *t))
        .collect();
    received(&got, &want).await;
    peer.close().await.unwrap();
}

/// The same capture to a serial port (a pty's far end): the bytes on the line are the
/// capture's, every sentence with its CRLF, in order, and nothing more.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_nmea_capture_replays_to_a_serial_port_byte_for_byte() {
    use tokio::io::AsyncReadExt;
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("capture.log");
    let lines = make_nmea_capture(&cap);
    let want = std::fs::read(&cap).unwrap();
    let mut line = transport::Pty::open().unwrap();
    let to = format!("nmea:{}@38400", line.path().display());
    let child = Replaying(Some(replay(&[
        cap.to_str().unwrap(),
        "--to",
        &to,
        "--rate",
        "10",
    ])));
    let mut got = Vec::new();
    let mut buf = [0u8; 1024];
    while got.len() < want.len() {
        let n = tokio::time::timeout(Duration::from_secs(20), line.read(&mut buf))
            .await
            .unwrap_or_else(|_| {
                panic!(
                    "{} of {} bytes came: {:?}",
                    got.len(),
                    want.len(),
                    String::from_utf8_lossy(&got)
                )
            })
            .unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(
        String::from_utf8_lossy(&got),
        String::from_utf8_lossy(&want),
        "the capture's bytes"
    );
    assert_eq!(got, want);
    let out = tokio::task::spawn_blocking(move || child.exited())
        .await
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{to}: {} written", lines.len())),
        "{}",
        text(&out)
    );
    // The replay has ended: anything more it wrote is in the pty already.
    let more = tokio::time::timeout(Duration::from_millis(200), line.read(&mut buf)).await;
    assert!(
        more.is_err(),
        "bytes after the capture: {:?}",
        more.map(|r| String::from_utf8_lossy(&buf[..r.unwrap()]).into_owned())
    );
}
