//! The boat on a network: the gateway in one network namespace, the boat's Zenoh router in a
//! second, the surface console and a stranger in a third, joined by veth pairs, TLS both ways
//! with certificates made here. The gateway and the router run the shipped configurations
//! (`gateway/config/boat.toml`, `gateway/config/boat-router.json5`) with only addresses, paths
//! and the key file changed.
//!
//! * The stranger (a certificate of the boat's CA, but not the console's) neither commands the
//!   board by query nor by a put on `mavlink/in`; the console's start is acknowledged by the
//!   board.
//! * The console's acknowledgement of an alarm (`salvage/alarm_ack`, as the dashboard puts it)
//!   is recorded by the boat's gateway; the stranger's is not.
//! * The gateway's link to the router is cut and restored: the recording loses nothing, and the
//!   console receives the board's telemetry again.
//!
//! Needs root and `ip netns` (iproute2). Where the kernel refuses namespaces the test fails and
//! says so, unless `SALVAGE_NO_NETNS=1`, where it says plainly that it skipped.

use crate::support;

use protocols::mavlink::dialect::{self, salvage};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use support::board::*;
use support::*;

const KEY: [u8; 32] = [0x3c; 32];
const BOAT_IP: &str = "10.201.1.1";
const ROUTER_BOAT_IP: &str = "10.201.1.2";
const ROUTER_SHORE_IP: &str = "10.201.2.2";
const SHORE_IP: &str = "10.201.2.1";

/// Runs `ip ARGS`; the error has its stderr.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Three namespaces joined by two veth pairs; deleted (with whatever runs in them) on drop.
struct Net {
    prefix: String,
}

impl Net {
    fn ns(&self, which: &str) -> String {
        format!("{}-{which}", self.prefix)
    }

    /// The namespaces, or `None` (with a line saying the test skipped) under `SALVAGE_NO_NETNS=1`.
    fn make() -> Option<Net> {
        let prefix = format!("sv{}", std::process::id() % 100_000);
        let net = Net { prefix };
        if let Err(e) = ip(&["netns", "add", &net.ns("boat")]) {
            if std::env::var("SALVAGE_NO_NETNS").is_ok_and(|v| v == "1") {
                eprintln!("SKIPPED the multi-host test: no network namespaces here ({e})");
                return None;
            }
            panic!(
                "the multi-host test needs network namespaces (root and iproute2): {e}; \
                 set SALVAGE_NO_NETNS=1 to skip it on a machine that cannot"
            );
        }
        let p = net.prefix.clone();
        let (boat, router, shore) = (net.ns("boat"), net.ns("router"), net.ns("shore"));
        for step in [
            format!("netns add {router}"),
            format!("netns add {shore}"),
            format!("link add {p}b type veth peer name {p}r1"),
            format!("link add {p}s type veth peer name {p}r2"),
            format!("link set {p}b netns {boat}"),
            format!("link set {p}r1 netns {router}"),
            format!("link set {p}r2 netns {router}"),
            format!("link set {p}s netns {shore}"),
        ] {
            ip(&step.split(' ').collect::<Vec<_>>()).unwrap();
        }
        for (ns, dev, addr) in [
            (&boat, format!("{p}b"), BOAT_IP),
            (&router, format!("{p}r1"), ROUTER_BOAT_IP),
            (&router, format!("{p}r2"), ROUTER_SHORE_IP),
            (&shore, format!("{p}s"), SHORE_IP),
        ] {
            let cidr = format!("{addr}/24");
            ip(&["-n", ns, "addr", "add", &cidr, "dev", &dev]).unwrap();
            ip(&["-n", ns, "link", "set", &dev, "up"]).unwrap();
            ip(&["-n", ns, "link", "set", "lo", "up"]).unwrap();
        }
        Some(net)
    }

    /// `ip netns exec NS PROGRAM ARGS...`, started.
    fn spawn(&self, which: &str, program: &Path, args: &[&str]) -> std::process::Child {
        Command::new("ip")
            .args(["netns", "exec", &self.ns(which)])
            .arg(program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap()
    }

    /// The boat's side of its link to the router, up or down.
    fn boat_link(&self, up: bool) {
        let dev = format!("{}b", self.prefix);
        ip(&[
            "-n",
            &self.ns("boat"),
            "link",
            "set",
            &dev,
            if up { "up" } else { "down" },
        ])
        .unwrap();
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for which in ["boat", "router", "shore"] {
            let _ = ip(&["netns", "del", &self.ns(which)]);
        }
    }
}

/// A process in a namespace, killed if the test ends before it does (a failed assertion must
/// not leave a gateway or a router running in a deleted namespace).
struct Running(Option<std::process::Child>);

impl Running {
    fn child(&mut self) -> &mut std::process::Child {
        self.0.as_mut().expect("running")
    }

    /// Ends it with SIGTERM (the gateway finishes its recording) and waits.
    fn stop(mut self) -> std::process::Output {
        let child = self.0.take().expect("running");
        let pid = child.id().to_string();
        let term = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        assert!(term.success());
        child.wait_with_output().unwrap()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The boat's CA and the certificates of the router, the gateway, the console and the stranger,
/// as PEM files in `dir` (`<name>.pem`, `<name>.key`).
fn certificates(dir: &Path) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "salvage boat CA");
    std::fs::write(dir.join("ca.pem"), ca.self_signed(&ca_key).unwrap().pem()).unwrap();
    let issuer = Issuer::new(ca, ca_key);
    for (name, common_name, sans) in [
        (
            "router",
            "boat-router",
            vec![ROUTER_BOAT_IP.to_owned(), ROUTER_SHORE_IP.to_owned()],
        ),
        ("gateway", "boat-gateway", vec!["boat-gateway".to_owned()]),
        (
            "console",
            "surface-console",
            vec!["surface-console".to_owned()],
        ),
        (
            "stranger",
            "deckhand-laptop",
            vec!["deckhand-laptop".to_owned()],
        ),
    ] {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(sans).unwrap();
        p.distinguished_name.push(DnType::CommonName, common_name);
        let cert = p.signed_by(&key, &issuer).unwrap();
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("{name}.key")), key.serialize_pem()).unwrap();
    }
}

/// `text` with each `(from, to)` replaced; each `from` must be there (the shipped file is what
/// is tested, so a change to it must show here).
fn edited(text: &str, edits: &[(&str, String)]) -> String {
    let mut t = text.to_owned();
    for (from, to) in edits {
        assert!(
            t.contains(from),
            "the shipped configuration has no {from:?}"
        );
        t = t.replace(from, to);
    }
    t
}

/// A client's Zenoh configuration: TLS to the router's shore side with `name`'s certificate.
fn client_config(tls: &Path, name: &str) -> String {
    let d = tls.display();
    format!(
        r#"{{
  mode: "client",
  connect: {{ endpoints: ["tls/{ROUTER_SHORE_IP}:7447"] }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{d}/ca.pem",
    connect_certificate: "{d}/{name}.pem",
    connect_private_key: "{d}/{name}.key",
    enable_mtls: true,
  }} }} }},
}}"#
    )
}

/// Runs `zenoh_node.py CONFIG ARGS...` in the shore namespace to its end; its JSON lines.
fn shore(net: &Net, config: &Path, args: &[&str]) -> Vec<serde_json::Value> {
    let script = workspace().join("tests/python/zenoh_node.py");
    let mut all = vec![script.to_str().unwrap(), config.to_str().unwrap()];
    all.extend_from_slice(args);
    let child = net.spawn("shore", &python(), &all);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "zenoh_node.py {args:?} failed");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn commands_at(board: &Board) -> Vec<salvage::COMMAND_LONG_DATA> {
    board
        .got
        .lock()
        .unwrap()
        .iter()
        .filter_map(|(f, _)| match dialect::decode_salvage(f.as_frame()) {
            Ok(salvage::MavMessage::COMMAND_LONG(c)) => Some(c),
            _ => None,
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn across_namespaces_only_the_console_commands_and_a_cut_link_loses_nothing() {
    let Some(net) = Net::make() else { return };
    let dir = tempfile::tempdir().unwrap();
    let tls = dir.path().join("tls");
    std::fs::create_dir(&tls).unwrap();
    certificates(&tls);
    let tls_prefix = format!("{}/", tls.display());

    // The router, from the shipped file.
    let router_text = edited(
        include_str!("../../../gateway/config/boat-router.json5"),
        &[
            ("/etc/salvage/tls/", tls_prefix.clone()),
            (
                r#"["tls/192.168.2.1:7447"]"#,
                format!(r#"["tls/{ROUTER_BOAT_IP}:7447", "tls/{ROUTER_SHORE_IP}:7447"]"#),
            ),
        ],
    );
    let router_conf = dir.path().join("router.json5");
    std::fs::write(&router_conf, router_text).unwrap();
    let script = workspace().join("tests/python/zenoh_node.py");
    let mut router = Running(Some(net.spawn(
        "router",
        &python(),
        &[
            script.to_str().unwrap(),
            router_conf.to_str().unwrap(),
            "router",
        ],
    )));
    {
        use std::io::BufRead;
        let mut line = String::new();
        std::io::BufReader::new(router.child().stdout.as_mut().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(line.trim(), "ready", "the router did not start");
    }

    // The board on the radio's pty, signing with the key the gateway reads from its file.
    let radio = dir.path().join("radio");
    let board = Board::start(
        transport::Pty::open_linked(&radio).unwrap(),
        Some(KEY),
        true,
    );
    let key_file = dir.path().join("board.key");
    std::fs::write(
        &key_file,
        KEY.iter().map(|b| format!("{b:02x}")).collect::<String>(),
    )
    .unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let logs = dir.path().join("logs");
    let gateway_text = edited(
        include_str!("../../../gateway/config/boat.toml"),
        &[
            ("/dev/serial/by-id/usb-radio", radio.display().to_string()),
            ("/etc/salvage/board.key", key_file.display().to_string()),
            ("/var/log/salvage", logs.display().to_string()),
            (
                r#"["tls/192.168.2.1:7447"]"#,
                format!(r#"["tls/{ROUTER_BOAT_IP}:7447"]"#),
            ),
            ("/etc/salvage/tls/", tls_prefix.clone()),
        ],
    );
    let gateway_conf = dir.path().join("boat.toml");
    std::fs::write(&gateway_conf, gateway_text).unwrap();
    let gateway = Running(Some(net.spawn(
        "boat",
        &bin_dir().join("gateway"),
        &["run", "--config", gateway_conf.to_str().unwrap()],
    )));

    // The console sees the board's telemetry through the router.
    let console = dir.path().join("console.json5");
    std::fs::write(&console, client_config(&tls, "console")).unwrap();
    let stranger = dir.path().join("stranger.json5");
    std::fs::write(&stranger, client_config(&tls, "stranger")).unwrap();
    let seen = shore(
        &net,
        &console,
        &["count", "mavlink/1/1/HEARTBEAT", "20", "60"],
    );
    assert!(
        seen.iter().any(|v| v["count"].as_u64() >= Some(20)),
        "the console did not get the board's heartbeats: {seen:?}"
    );

    // The stranger: a query and a put on mavlink/in, neither reaching the board.
    let asked = shore(
        &net,
        &stranger,
        &["get", "salvage/command/start?depth=4", "10"],
    );
    assert!(
        !asked.iter().any(|v| v.get("ok").is_some()),
        "the stranger's query was answered: {asked:?}"
    );
    let put = serde_json::json!({
        "header": {"system_id": 255, "component_id": 190, "sequence": 9},
        "message": {
            "type": "COMMAND_LONG", "target_system": 1, "target_component": 1,
            "command": {"type": "MAV_CMD_SALVAGE_START"}, "confirmation": 0,
            "param1": 4.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0
        }
    })
    .to_string();
    shore(&net, &stranger, &["put", "mavlink/in", &put]);
    assert!(
        commands_at(&board).is_empty(),
        "a stranger's command reached the board: {:?}",
        commands_at(&board)
    );

    // The console's start: acknowledged by the board.
    let answered = shore(
        &net,
        &console,
        &["get", "salvage/command/start?depth=4", "30"],
    );
    let reply: serde_json::Value = answered
        .iter()
        .find_map(|v| v["ok"].as_str())
        .map(|s| serde_json::from_str(s).unwrap())
        .unwrap_or_else(|| panic!("the console's start was not answered: {answered:?}"));
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert_eq!(reply["result"], "MAV_RESULT_ACCEPTED", "{reply}");
    assert!(
        commands_at(&board)
            .iter()
            .all(|c| c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START && c.param1 == 4.0),
        "{:?}",
        commands_at(&board)
    );

    // Acknowledgements of an alarm, as the dashboard puts them: the console's and the
    // stranger's (who the recording below must not hold).
    let ack = |who: &str| {
        serde_json::json!({"who": who, "at_ns": 1, "alarms": ["supply low"], "from": who})
            .to_string()
    };
    shore(
        &net,
        &stranger,
        &["put", "salvage/alarm_ack", &ack("stranger")],
    );
    shore(&net, &console, &["put", "salvage/alarm_ack", &ack("deck")]);

    // The link to the router is cut for three seconds and restored. (The shipped router and
    // gateway rules once kept the gateway from learning of subscribers: its publishers went
    // silent after the reconnection. This is what caught it.)
    net.boat_link(false);
    tokio::time::sleep(Duration::from_secs(3)).await;
    net.boat_link(true);
    let again = shore(
        &net,
        &console,
        &["count", "mavlink/1/1/HEARTBEAT", "20", "60"],
    );
    assert!(
        again.iter().any(|v| v["count"].as_u64() >= Some(20)),
        "the gateway did not publish again after the link came back: {again:?}"
    );

    // Stopped, the recording holds every frame the board sent, in sequence.
    let out = gateway.stop();
    assert!(out.status.success(), "the gateway failed: {:?}", out.status);
    drop(router);
    let acks: Vec<String> = logged(&logs, "/gateway/alarm_ack")
        .iter()
        .map(|d| serde_json::from_slice::<serde_json::Value>(d).unwrap()["who"].to_string())
        .collect();
    assert_eq!(acks, ["\"deck\""], "the recorded acknowledgements");
    let seqs: Vec<u8> = logged(&logs, "/mavlink_raw/radio")
        .iter()
        .filter_map(|d| {
            let f = protocols::mavlink::FrameRef::parse_unchecked(d).ok()?;
            (f.header().sysid == 1).then(|| f.header().seq)
        })
        .collect();
    assert!(
        seqs.len() > 100,
        "{} of the board's frames recorded",
        seqs.len()
    );
    let gaps: Vec<(u8, u8)> = seqs
        .windows(2)
        .filter(|w| w[1] != w[0].wrapping_add(1))
        .map(|w| (w[0], w[1]))
        .collect();
    assert!(
        gaps.is_empty(),
        "frames of the board missing from the recording: {gaps:?}"
    );
}
