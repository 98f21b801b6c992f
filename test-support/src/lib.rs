//! What the workspace's test crates share (a dev-dependency of each), so that no test copies
//! set-up from another:
//!
//! * [`workspace`]: the repository's root;
//! * [`python`]: the venv with the independent implementations the interop tests check against;
//! * [`field_log`]: the real ArduSub field log, which a user's clone does not have — under CI a
//!   missing log fails the test loudly, elsewhere the test says plainly that it skipped;
//! * [`free_port`]: a loopback port that no other test holds, in this process or another (two
//!   suites may run at once), and that the kernel never hands out for a port-0 bind;
//! * [`gateway_zenoh_tail`]: the end of a test gateway's configuration: its status period and
//!   a Zenoh peer that connects only to the test's session (no scouting);
//! * [`browser`], [`browser_of`]: a headless Chromium (Debian's `chromium`) driven by
//!   Playwright from the venv (`tests/browser/driver.py`), or a headless Firefox (Debian's
//!   `firefox-esr`) driven by puppeteer-core under Node (`tests/browser/firefox.mjs`), both
//!   behind one line protocol, for tests of the pages the workspace serves or writes — under
//!   CI a missing browser or driver fails the test, elsewhere the test says it skipped;
//! * [`bin_dir`]: the workspace's binaries, built in the calling test's profile with the very
//!   features `cargo test --workspace` builds with (so nothing is built twice).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// The repository's root (this crate sits one folder below it).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("test-support sits in the workspace")
        .to_path_buf()
}

/// Whether this is a CI run (`CI=true`, as CI services set it).
pub fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// The Python interpreter with pymavlink, eclipse-zenoh, mcap, python-can and cantools:
/// `SALVAGE_PYTHON` (which `scripts/test` exports), else the workspace's `.venv`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("SALVAGE_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace().join(".venv/bin/python");
    assert!(
        venv.is_file(),
        "no Python for the interop tests: set SALVAGE_PYTHON or run ./scripts/setup-python"
    );
    venv
}

/// The real field log `ardusub-small.tlog`: `SALVAGE_FIELD_LOG`, else `../shared/data/` beside
/// the repository. `None` (and a line saying the test skipped) where there is none; under CI
/// that is a failure, never a silent skip.
pub fn field_log(test: &str) -> Option<PathBuf> {
    let path = std::env::var_os("SALVAGE_FIELD_LOG")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared/data/ardusub-small.tlog"));
    if path.is_file() {
        return Some(path);
    }
    assert!(
        !under_ci(),
        "{test}: the field log {} is missing, and CI must run this test (set SALVAGE_FIELD_LOG)",
        path.display()
    );
    eprintln!(
        "SKIPPED {test}: no field log at {} (set SALVAGE_FIELD_LOG to run it)",
        path.display()
    );
    None
}

/// The system Chromium the browser tests use: `SALVAGE_CHROMIUM`, else `/usr/bin/chromium`
/// (Debian's package, which `scripts/test` installs), if it is there.
pub fn chromium() -> Option<PathBuf> {
    system_browser("SALVAGE_CHROMIUM", "/usr/bin/chromium")
}

/// The system Firefox the browser tests use: `SALVAGE_FIREFOX`, else `/usr/bin/firefox-esr`
/// (Debian's package, which `scripts/test` installs), if it is there.
pub fn firefox() -> Option<PathBuf> {
    system_browser("SALVAGE_FIREFOX", "/usr/bin/firefox-esr")
}

fn system_browser(var: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(default));
    p.is_file().then_some(p)
}

/// Which browser a [`Browser`] is, each behind a driver of the same line protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BrowserKind {
    /// [`chromium`] under Playwright, from the venv of [`python`] (`tests/browser/driver.py`).
    Chromium,
    /// [`firefox`] over WebDriver BiDi under puppeteer-core, run by Node from
    /// `tests/browser/node_modules` (`tests/browser/firefox.mjs`, installed by
    /// `scripts/setup-node`).
    Firefox,
}

impl BrowserKind {
    /// The browser's executable, or why it cannot be run.
    fn executable(self) -> Result<PathBuf, String> {
        match self {
            BrowserKind::Chromium => chromium().ok_or_else(|| {
                "no chromium (apt-get install chromium, or set SALVAGE_CHROMIUM)".to_owned()
            }),
            BrowserKind::Firefox => firefox().ok_or_else(|| {
                "no firefox-esr (apt-get install firefox-esr, or set SALVAGE_FIREFOX)".to_owned()
            }),
        }
    }

    /// The driver's command line for `browser`, or why it cannot be run: its interpreter must
    /// load the driver's library.
    fn driver(self, browser: &Path) -> Result<std::process::Command, String> {
        use std::process::Command;
        let dir = workspace().join("tests/browser");
        let (mut check, mut run, why) = match self {
            BrowserKind::Chromium => {
                let mut check = Command::new(python());
                check.args(["-c", "import playwright.sync_api"]);
                let mut run = Command::new(python());
                run.arg(dir.join("driver.py")).arg("--chromium");
                let why = format!(
                    "no Playwright in {} (run ./scripts/setup-python)",
                    python().display()
                );
                (check, run, why)
            }
            BrowserKind::Firefox => {
                let mut check = Command::new(node());
                check
                    .args([
                        "--input-type=module",
                        "-e",
                        "await import('puppeteer-core')",
                    ])
                    .current_dir(&dir);
                let mut run = Command::new(node());
                run.arg(dir.join("firefox.mjs")).arg("--firefox");
                let why = format!(
                    "no Node ({}) with puppeteer-core in {} (run ./scripts/setup-node)",
                    node().display(),
                    dir.join("node_modules").display()
                );
                (check, run, why)
            }
        };
        let ok = check.output().is_ok_and(|o| o.status.success());
        if !ok {
            return Err(why);
        }
        run.arg(browser);
        Ok(run)
    }
}

/// The Node.js that runs the Firefox driver: `SALVAGE_NODE`, else `node` on the `PATH`.
pub fn node() -> PathBuf {
    std::env::var_os("SALVAGE_NODE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("node"))
}

/// A headless Chromium driven through `tests/browser/driver.py`: [`browser_of`] with
/// [`BrowserKind::Chromium`].
pub fn browser(test: &str) -> Option<Browser> {
    browser_of(BrowserKind::Chromium, test)
}

/// A headless browser of `kind` behind its driver, one JSON command per line (the same
/// commands for both; see `tests/browser/driver.py`). `None` (and a line saying `test`
/// skipped) where the browser or its driver's library is missing; under CI that is a failure.
pub fn browser_of(kind: BrowserKind, test: &str) -> Option<Browser> {
    match kind.executable().and_then(|exe| kind.driver(&exe)) {
        Ok(driver) => Some(Browser::start(kind, driver)),
        Err(why) => {
            assert!(!under_ci(), "{test}: {why}, and CI must run this test");
            eprintln!("SKIPPED {test}: {why}");
            None
        }
    }
}

/// The browser driver's process (ended when dropped).
pub struct Browser {
    kind: BrowserKind,
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    stdout: std::io::BufReader<std::process::ChildStdout>,
}

impl Browser {
    fn start(kind: BrowserKind, mut driver: std::process::Command) -> Browser {
        use std::process::Stdio;
        let mut child = driver
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("starting the {kind:?} driver {driver:?}: {e}"));
        let stdin = child.stdin.take().expect("piped");
        let stdout = std::io::BufReader::new(child.stdout.take().expect("piped"));
        let mut b = Browser {
            kind,
            child,
            stdin,
            stdout,
        };
        let ready = b.answer();
        assert_eq!(
            ready["event"], "ready",
            "the {kind:?} driver did not start: {ready}"
        );
        b
    }

    fn answer(&mut self) -> serde_json::Value {
        use std::io::BufRead;
        let mut line = String::new();
        let n = self
            .stdout
            .read_line(&mut line)
            .unwrap_or_else(|e| panic!("reading the {:?} driver: {e}", self.kind));
        assert!(n > 0, "the {:?} driver ended", self.kind);
        serde_json::from_str(&line).expect("the browser driver's answer is JSON")
    }

    /// Sends one command and returns its answer, which may say it failed (`"ok": false`).
    pub fn try_call(&mut self, cmd: serde_json::Value) -> serde_json::Value {
        use std::io::Write;
        writeln!(self.stdin, "{cmd}").expect("writing to the browser driver");
        self.stdin.flush().expect("writing to the browser driver");
        self.answer()
    }

    /// Sends one command; fails the test if it failed.
    pub fn call(&mut self, cmd: serde_json::Value) -> serde_json::Value {
        let a = self.try_call(cmd.clone());
        assert_eq!(
            a["ok"], true,
            "browser command {cmd} failed: {}",
            a["error"]
        );
        a
    }

    /// The console and page errors seen so far.
    pub fn errors(&mut self) -> Vec<String> {
        self.call(serde_json::json!({"op": "errors"}))["errors"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|e| e.as_str().map(str::to_owned))
                    .collect()
            })
            .unwrap_or_default()
    }
}

impl Drop for Browser {
    /// Asks the driver to close its browser first: killed at once, the driver would leave the
    /// browser it started running (puppeteer's clean-up runs only on a normal exit). Killed
    /// after 10 s if it has not ended.
    fn drop(&mut self) {
        use std::io::Write;
        let asked = writeln!(self.stdin, "{}", serde_json::json!({"op": "close"}))
            .and_then(|()| self.stdin.flush())
            .is_ok();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while asked && std::time::Instant::now() < deadline {
            match self.child.try_wait() {
                Ok(Some(_)) => return,
                Ok(None) => std::thread::sleep(std::time::Duration::from_millis(20)),
                Err(_) => break,
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The ports [`free_port`] chooses from: below the kernel's ephemeral range, so no program
/// that binds port 0 (a gateway's forward socket, a bus, a Zenoh client) is ever given one.
const PORTS: std::ops::Range<u16> = 20_000..32_000;

/// Locks of the ports this process holds, kept until it exits.
static HELD: Mutex<Vec<File>> = Mutex::new(Vec::new());

/// A loopback TCP (and UDP) port free now that no other test holds. Each port is claimed by
/// an exclusive lock on a file named after it in the temporary folder, held until this process
/// exits, so tests in other processes pass it over; a port some other program has bound is
/// passed over too. For a server the test itself starts, prefer binding port 0 and reading the
/// address back; this is for the programs (Zenoh, a child process) that must be told a port.
pub fn free_port() -> u16 {
    let dir = std::env::temp_dir().join("salvage-test-ports");
    std::fs::create_dir_all(&dir).expect("making the port lock folder");
    let span = PORTS.end - PORTS.start;
    // Different processes start in different places, so they rarely contend for one lock.
    let seed = std::process::id().wrapping_mul(2_654_435_761) as u16;
    let mut held = HELD.lock().unwrap_or_else(|p| p.into_inner());
    for i in 0..span {
        let port = PORTS.start + (seed.wrapping_add(i) % span);
        let Ok(lock) = File::create(dir.join(port.to_string())) else {
            continue;
        };
        if lock.try_lock().is_err() {
            continue;
        }
        let bound = std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
            && std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok();
        if bound {
            held.push(lock);
            return port;
        }
    }
    panic!(
        "no free loopback port in {}..{} (locks in {})",
        PORTS.start,
        PORTS.end,
        dir.display()
    );
}

/// The command that builds every binary of the workspace as the test build does:
/// `cargo build --workspace --bins --tests`. With `--tests` the dev-dependencies take part in
/// feature resolution exactly as in `cargo test --workspace` (and `cargo bench`), so after that
/// build this one is a no-op, and `scripts/test` runs the same command before the tests. A
/// narrower build (`-p gateway --bins`) resolves other features and rebuilds most of the
/// dependency graph a second time.
pub const BUILD_BINS: [&str; 5] = ["build", "--locked", "--workspace", "--bins", "--tests"];

/// The folder holding the workspace's binaries (`bench`, `plant-sim`, `gateway`, `vcan-hub`) in
/// the profile the calling test or benchmark was built in (`target/<profile>`), after building
/// them with [`BUILD_BINS`] once per process.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("the test's own path");
        // target/<profile>/deps/<test>-HASH
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("a test runs from target/<profile>/deps")
            .to_owned();
        let mut c = std::process::Command::new(env!("CARGO"));
        c.current_dir(workspace()).args(BUILD_BINS);
        if dir.file_name().is_some_and(|n| n == "release") {
            c.arg("--release");
        }
        if let Some(target) = dir.parent() {
            c.env("CARGO_TARGET_DIR", target);
        }
        // What cargo sets for the running test (the package's name, version, folder, ...):
        // ring's build script asks cargo to watch several of these, so with them the whole
        // Zenoh stack would be rebuilt here and again by the next build from a shell.
        for (k, _) in std::env::vars_os() {
            let k = k.to_string_lossy();
            if [
                "CARGO_PKG_",
                "CARGO_MANIFEST_",
                "CARGO_CRATE_",
                "CARGO_BIN_",
                "CARGO_CFG_",
                "CARGO_PRIMARY_PACKAGE",
                "CARGO_TARGET_TMPDIR",
                "CARGO_RUSTC_CURRENT_DIR",
                "OUT_DIR",
            ]
            .iter()
            .any(|p| k.starts_with(p))
            {
                c.env_remove(k.as_ref());
            }
        }
        let st = c.status().expect("running cargo");
        assert!(st.success(), "building the workspace's binaries failed");
        for b in ["bench", "plant-sim", "gateway", "vcan-hub"] {
            assert!(dir.join(b).is_file(), "{b} missing in {}", dir.display());
        }
        dir
    })
}

/// The `[health]` and `[zenoh]` tables that end a test gateway's configuration: a status every
/// `status_ms`, and a Zenoh peer that connects to the test's session on loopback `port` and
/// finds nobody else (multicast scouting is off by the gateway's default, gossip off here).
pub fn gateway_zenoh_tail(status_ms: u64, port: u16) -> String {
    format!(
        "[health]\nstatus_ms = {status_ms}\n[zenoh]\nmode = \"peer\"\n\
         connect.endpoints = [\"tcp/127.0.0.1:{port}\"]\nscouting.gossip.enabled = false\n"
    )
}

/// The Zenoh configuration (JSON5) of a test's own peer listening on loopback `port`, that no
/// one finds by scouting: what the processes under test connect to.
pub fn zenoh_listening_peer(port: u16) -> String {
    format!(
        r#"{{mode: "peer", listen: {{endpoints: ["tcp/127.0.0.1:{port}"]}},
            scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}}}"#
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_are_distinct_and_bindable() {
        let ports: Vec<u16> = (0..50).map(|_| free_port()).collect();
        let mut sorted = ports.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), ports.len(), "{ports:?}");
        for p in ports {
            assert!(PORTS.contains(&p));
            std::net::TcpListener::bind(("127.0.0.1", p)).unwrap();
        }
    }

    #[test]
    fn another_process_never_gets_a_port_this_one_holds() {
        let mine = free_port();
        // The lock is what another process sees: a second handle on the same file cannot take it.
        let f = File::create(
            std::env::temp_dir()
                .join("salvage-test-ports")
                .join(mine.to_string()),
        )
        .unwrap();
        assert!(f.try_lock().is_err());
    }
}
