//! The crew's page under test, as every browser test of it starts: a board on a pty behind a
//! `gateway run` (MCAP recorder, command retries short), and `gateway watch --http` with
//! `--commands` and a token file, both the workspace's binaries; then the steps each browser
//! is put through (the page opened live, a depth shown in time, an alarm's banner).

use super::board::Board;
use super::{Collected, Rig, bin_dir, free_port, wait_alive, workspace};
use serde_json::{Value, json};
use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The dashboard's token in these tests.
pub const TOKEN: &str = "dashboard-test-token-0123456789";

/// Kills the child when the test ends, passing or not.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The watch's fixture telemetry of board 1/1 with `depth` and the `alarms` flags.
pub fn telemetry(depth: f64, alarms: &str) -> Vec<u8> {
    let path = workspace().join("gateway/tests/fixtures/watch/salvage_telemetry_1_1.json");
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["message"]["depth"] = json!(depth);
    v["message"]["alarms"] = json!(alarms);
    serde_json::to_vec(&v).unwrap()
}

/// One browser command from async code (the driver blocks on its pipe); fails the test if the
/// command failed.
pub fn call(b: &mut test_support::Browser, cmd: Value) -> Value {
    tokio::task::block_in_place(|| b.call(cmd))
}

/// Where the browser tests leave their screenshots for review: `target/tmp/dashboard/`.
pub fn shots() -> PathBuf {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The crew's token in a file of `dir` only its owner may read, as `--token-file` wants.
pub fn token_file(dir: &std::path::Path) -> PathBuf {
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    token
}

/// `gateway watch --connect` to the gateway listening on `port`, serving on `http` with `args`
/// besides, once its first line says it serves `scheme://http`; its standard output is kept
/// open while it runs.
pub fn watch<I, S>(
    port: u16,
    http: &str,
    scheme: &str,
    args: I,
) -> (Guard, std::io::BufReader<ChildStdout>)
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let mut watch = Guard(
        Command::new(bin_dir().join("gateway"))
            .args(["watch", "--connect"])
            .arg(format!("tcp/127.0.0.1:{port}"))
            .args(["--http", http])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let mut out = std::io::BufReader::new(watch.0.stdout.take().unwrap());
    let mut line = String::new();
    tokio::task::block_in_place(|| out.read_line(&mut line)).unwrap();
    assert!(line.contains(&format!("{scheme}://{http}")), "{line:?}");
    (watch, out)
}

/// The page's processes and what the tests look at beside the page. Dropped in field order:
/// the dashboard, the gateway, the board, then the Zenoh peer and the directory.
pub struct Dashboard {
    /// `gateway watch --http`.
    pub watch: Guard,
    /// Its standard output, kept open while it runs (its first line gave the address).
    _watch_out: std::io::BufReader<ChildStdout>,
    /// `gateway run`, whose name is the rig's.
    pub gateway: Guard,
    /// The board on the gateway's radio, answering commands.
    pub board: Board,
    _heartbeats: (Collected, zenoh::pubsub::Subscriber<()>),
    /// The gateway's MCAP folder.
    pub logs: PathBuf,
    /// The page, `http://127.0.0.1:PORT/`.
    pub url: String,
    pub rig: Rig,
}

impl Dashboard {
    /// The gateway `name` alive with the board's heartbeats on Zenoh, and the dashboard serving.
    pub async fn start(name: &str) -> Dashboard {
        let rig = Rig::new(name).await;
        let board = Board::start(rig.pty(), None, true);
        let logs = rig.dir.path().join("logs");
        let rest = format!(
            "[command]\nretry_ms = 200\nretries = 1\n[output.mcap]\ndir = \"{}\"\nflush_ms = 100\n",
            logs.display()
        );
        let cfg = rig.dir.path().join("gateway.toml");
        std::fs::write(
            &cfg,
            super::radio_config(&rig.name, &rig.link, "", &rest, 200, rig.port),
        )
        .unwrap();
        let gateway_bin = bin_dir().join("gateway");
        let gateway = Guard(
            Command::new(&gateway_bin)
                .args(["run", "--config"])
                .arg(&cfg)
                .stdout(Stdio::null())
                .stderr(Stdio::inherit())
                .spawn()
                .unwrap(),
        );
        wait_alive(&rig.session, &rig.name).await;
        let heartbeats = rig.heard().await;

        let token = token_file(rig.dir.path());
        let http = format!("127.0.0.1:{}", free_port());
        let (watch, out) = watch(
            rig.port,
            &http,
            "http",
            [
                "--commands".as_ref(),
                "--name".as_ref(),
                "watch@test".as_ref(),
                "--token-file".as_ref(),
                token.as_os_str(),
            ],
        );
        Dashboard {
            watch,
            _watch_out: out,
            gateway,
            board,
            _heartbeats: heartbeats,
            logs,
            url: format!("http://{http}/"),
            rig,
        }
    }

    /// Board 1/1's telemetry with `depth` and `alarms` put on Zenoh, as the gateway puts it.
    pub fn put(&self, depth: f64, alarms: &str) {
        self.rig
            .session
            .put("mavlink/out", telemetry(depth, alarms))
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .wait()
            .unwrap();
    }

    /// The page opened at `width` x `height`, until it says it is live and shows the gateway up.
    pub fn open(&self, b: &mut test_support::Browser, width: u32, height: u32) {
        call(
            b,
            json!({"op": "open", "url": self.url, "width": width, "height": height}),
        );
        call(
            b,
            json!({"op": "wait_attr", "selector": "#conn", "attr": "data-state", "value": "live"}),
        );
        let up = format!(".gateway[data-name='{}'] .gw-state", self.rig.name);
        call(b, json!({"op": "wait_text", "selector": up, "text": "UP"}));
    }

    /// A short trend from 20 m up, then `depth` (two decimals) put: on the page within 500 ms.
    pub async fn shows_depth_in_time(&self, b: &mut test_support::Browser, depth: f64) {
        for i in 0..30 {
            self.put(20.0 - f64::from(i) * 0.05, "");
            tokio::time::sleep(Duration::from_millis(60)).await;
        }
        let t0 = Instant::now();
        self.put(depth, "");
        call(
            b,
            json!({"op": "wait_text", "selector": ".board[data-id='1/1'] span.depth",
                   "text": format!("{depth:.2}"), "timeout_ms": 5000}),
        );
        let took = t0.elapsed();
        assert!(took < Duration::from_millis(500), "the depth took {took:?}");
    }

    /// `SALVAGE_ALARM_ASCENT_FAST` put at `depth`: the banner turns critical and names it.
    pub fn raises_the_banner(&self, b: &mut test_support::Browser, depth: f64) {
        self.put(depth, "SALVAGE_ALARM_ASCENT_FAST");
        call(
            b,
            json!({"op": "wait_attr", "selector": "#banner", "attr": "data-level", "value": "critical"}),
        );
        call(
            b,
            json!({"op": "wait_text", "selector": "#banner-text", "text": "SALVAGE_ALARM_ASCENT_FAST"}),
        );
    }
}
