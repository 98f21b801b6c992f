//! python-can against our CAN transports, both directions:
//!
//! * python-can's `socketcand` interface joins our `VirtualBus` next to a Rust member (our
//!   `socketcand:` client);
//! * python-can's `slcan` interface (with `sleep_after_open=0`) opens a pty whose master runs
//!   our emulated slcan adapter.
//!
//! The interpreter is `$SALVAGE_PYTHON` (exported by `scripts/test`), else the workspace's
//! `.venv` made by `./scripts/setup-python`. Every step has a timeout and the child is killed
//! when a test ends, so a failure never hangs.

use serde_json::Value;
use std::path::PathBuf;
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader, Lines};
use tokio::process::{Child, ChildStdout, Command};
use tokio::time::timeout;
use transport::{CanBus, CanFrame, CanId, CanInterface, Pty, SlcanAdapter, VirtualBus};

const STEP: Duration = Duration::from_secs(5);
const WHOLE: Duration = Duration::from_secs(20);

use test_support::python;

struct Py {
    child: Child,
    lines: Lines<BufReader<ChildStdout>>,
}

impl Py {
    fn spawn(args: &[&str]) -> Py {
        let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("python/can_interop.py");
        let mut child = Command::new(python())
            .arg(script)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .expect("python starts");
        let lines = BufReader::new(child.stdout.take().unwrap()).lines();
        Py { child, lines }
    }

    async fn event(&mut self) -> Value {
        let line = timeout(STEP, self.lines.next_line())
            .await
            .expect("python answered in time")
            .unwrap()
            .expect("python printed a line (see its stderr above)");
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"))
    }

    async fn expect(&mut self, event: &str) -> Value {
        let v = self.event().await;
        assert_eq!(v["event"], event, "{v}");
        v
    }

    async fn finish(mut self) {
        self.expect("done").await;
        let status = timeout(STEP, self.child.wait()).await.unwrap().unwrap();
        assert!(status.success(), "python exited with {status}");
    }
}

fn std_frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::standard(id).unwrap(), data).unwrap()
}

fn ext_frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::extended(id).unwrap(), data).unwrap()
}

/// What `can_interop.py` sends (its `SENT`).
fn python_sends() -> Vec<CanFrame> {
    vec![
        std_frame(0x321, &[1, 2, 3]),
        ext_frame(0x18FF_50E5, &[0, 1, 2, 3, 4, 5, 6, 7]),
        std_frame(0x7FF, &[]),
    ]
}

fn rust_sends() -> Vec<CanFrame> {
    vec![
        std_frame(0x042, &[0x2A, 0x36, 0x6C]),
        ext_frame(0x0000_0123, &[0xFF; 8]),
        std_frame(0x000, &[]),
    ]
}

fn as_json(f: &CanFrame) -> Value {
    let hex: String = f.data().iter().map(|b| format!("{b:02x}")).collect();
    serde_json::json!({
        "event": "rx",
        "id": f.id().raw(),
        "ext": f.id().is_extended(),
        "rtr": f.is_remote(),
        "data": hex,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_can_socketcand_joins_the_virtual_bus() {
    timeout(WHOLE, async {
        let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
        let rust = CanBus::open(&hub.address("vcan0")).await.unwrap();
        let port = hub.addr().port().to_string();
        let mut py = Py::spawn(&["socketcand", "127.0.0.1", &port, "vcan0"]);
        py.expect("ready").await;
        assert_eq!(hub.stats().members, 2);

        for f in rust_sends() {
            rust.send(&f).await.unwrap();
        }
        for f in rust_sends() {
            assert_eq!(py.event().await, as_json(&f));
        }
        for f in python_sends() {
            let got = timeout(STEP, rust.recv())
                .await
                .expect("python's frame")
                .unwrap();
            assert_eq!(got, f);
        }
        py.finish().await;
        let s = hub.stats();
        assert_eq!(
            (s.frames, s.delivered, s.dropped, s.rejected),
            (6, 6, 0, 0),
            "{s:?}"
        );
    })
    .await
    .expect("test finished in time");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_can_slcan_talks_to_our_emulated_adapter_over_a_pty() {
    timeout(WHOLE, async {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("ttyACM-emulated");
        let adapter = Arc::new(SlcanAdapter::new(
            Pty::open_linked(&link).unwrap(),
            "emulated CANable",
        ));
        let mut py = Py::spawn(&["slcan", link.to_str().unwrap()]);

        let mut expected = python_sends();
        expected.push(CanFrame::new_remote(CanId::standard(0x123).unwrap(), 2).unwrap());
        for f in &expected {
            let got = timeout(STEP, adapter.recv())
                .await
                .expect("python's frame")
                .unwrap();
            assert_eq!(got, *f);
        }
        let st = adapter.state();
        assert!(st.open && !st.listen_only, "{st:?}");
        assert_eq!(st.bitrate, Some(protocols::slcan::Bitrate::S6));

        // Keep answering python's commands while frames go the other way.
        let serving = {
            let adapter = adapter.clone();
            tokio::spawn(async move { while adapter.recv().await.is_ok() {} })
        };
        for f in rust_sends() {
            adapter.send(&f).await.unwrap();
        }
        for f in rust_sends() {
            assert_eq!(py.event().await, as_json(&f));
        }
        py.finish().await;
        serving.abort();
        let s = adapter.stats();
        assert_eq!(
            (s.from_host, s.to_host, s.dropped_closed),
            (4, 3, 0),
            "{s:?}"
        );
    })
    .await
    .expect("test finished in time");
}
