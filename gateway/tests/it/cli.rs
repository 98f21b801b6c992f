//! The `gateway` binary as a process: configuration errors name the key, and a log written by a
//! gateway killed with SIGKILL reads back and is rebuilt whole by `gateway recover`.

use protocols::mavlink::{Header, Version, dialect};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use tokio::io::AsyncWriteExt;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");

#[test]
fn check_names_the_bad_key() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.toml");
    std::fs::write(&p, "[output.mcap]\ndir = \"x\"\nrotate_minutes = 0\n").unwrap();
    let out = Command::new(BIN)
        .args(["check", "--config"])
        .arg(&p)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("output.mcap.rotate_minutes"), "{err}");
    std::fs::write(&p, "[input]\nmavlink_serials = []\n").unwrap();
    let out = Command::new(BIN)
        .args(["check", "--config"])
        .arg(&p)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("mavlink_serials"), "{err}");
}

fn frame(seq: u16) -> Vec<u8> {
    let m = dialect::common::MavMessage::ATTITUDE(dialect::common::ATTITUDE_DATA {
        time_boot_ms: u32::from(seq),
        roll: f32::from(seq) * 0.01,
        ..Default::default()
    });
    dialect::encode(
        Version::V2,
        Header {
            seq: seq as u8,
            sysid: 1,
            compid: 1,
        },
        &m,
    )
    .unwrap()
    .as_bytes()
    .to_vec()
}

/// Kills the child when the test ends, passing or not.
struct Guard(std::process::Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn raw_count(path: &Path) -> usize {
    match logbook::LogFile::open(path) {
        Ok(f) => f
            .messages_until_damage()
            .0
            .iter()
            .filter(|m| m.topic == "/mavlink_raw/radio")
            .count(),
        Err(_) => 0,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_log_of_a_killed_gateway_reads_back_and_recover_rebuilds_it() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let logs = dir.path().join("logs");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let cfg = dir.path().join("g.toml");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    std::fs::write(
        &cfg,
        format!(
            "[[input.mavlink_serial]]\nname = \"radio\"\npath = \"{}\"\n\
             [output.mcap]\ndir = \"{}\"\nflush_ms = 200\n\
             [zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"tcp/127.0.0.1:{port}\"]\n",
            link.display(),
            logs.display()
        ),
    )
    .unwrap();
    let mut child = Guard(
        Command::new(BIN)
            .args(["run", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let n = 2000u16;
    let mut bytes = Vec::new();
    for seq in 0..n {
        bytes.extend(frame(seq));
    }
    pty.write_all(&bytes).await.unwrap();
    // Wait until the flushed chunks hold every frame (at most a flush period after they came).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    let file = loop {
        let files: Vec<_> = std::fs::read_dir(&logs)
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        if let Some(f) = files.iter().find(|f| raw_count(f) == usize::from(n)) {
            break f.clone();
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the log never held all {n} frames: {:?}",
            files
                .iter()
                .map(|f| (f.clone(), raw_count(f)))
                .collect::<Vec<_>>()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // SIGKILL: no chance to finish the file.
    child.0.kill().unwrap();
    child.0.wait().unwrap();

    let log = logbook::LogFile::open(&file).unwrap();
    assert!(log.messages().is_err(), "a killed writer leaves no summary");
    let (msgs, damage) = log.messages_until_damage();
    assert!(damage.is_some());
    let raw: Vec<&[u8]> = msgs
        .iter()
        .filter(|m| m.topic == "/mavlink_raw/radio")
        .map(|m| m.data.as_slice())
        .collect();
    assert_eq!(raw.len(), usize::from(n));
    for (seq, r) in raw.iter().enumerate() {
        assert_eq!(*r, frame(seq as u16).as_slice());
    }

    let fixed = dir.path().join("fixed.mcap");
    let out = Command::new(BIN)
        .arg("recover")
        .arg(&file)
        .arg(&fixed)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rebuilt = logbook::LogFile::open(&fixed).unwrap();
    let all = rebuilt.messages().expect("a rebuilt log reads whole");
    assert_eq!(all, msgs);
    let names: Vec<String> = rebuilt.attachments().into_iter().map(|a| a.0).collect();
    assert!(
        names.iter().any(|n| n == "mavlink/salvage.xml"),
        "{names:?}"
    );
    assert!(names.iter().any(|n| n == "gateway.toml"), "{names:?}");
}
