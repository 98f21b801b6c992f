//! `gateway watch --http` in headless Chromium (test_support::browser: Debian's chromium under
//! Playwright): the page loads without console errors, a depth put on Zenoh is on the page
//! within 500 ms, a `SALVAGE_ALARM` raises the banner and its acknowledgement reaches Zenoh and
//! the gateway's MCAP, a command without the token is refused and one with it is acknowledged
//! by the board on the pty, a killed gateway is shown down and a lost dashboard makes the page
//! say it is stale. Screenshots at 1280x800 and 390x844 go to `target/tmp/dashboard/`. With
//! `--tls-cert`/`--tls-key` the page is served over TLS to a client that trusts the
//! certificate's CA, and to nobody else.

use crate::support;

use serde_json::{Value, json};
use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use support::board::Board;
use support::*;
use zenoh::Wait;

const TOKEN: &str = "dashboard-test-token-0123456789";

/// Kills the child when the test ends, passing or not.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The watch's fixture telemetry of board 1/1 with `depth` and the `alarms` flags.
fn telemetry(depth: f64, alarms: &str) -> Vec<u8> {
    let path = workspace().join("gateway/tests/fixtures/watch/salvage_telemetry_1_1.json");
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["message"]["depth"] = json!(depth);
    v["message"]["alarms"] = json!(alarms);
    serde_json::to_vec(&v).unwrap()
}

fn call(b: &mut test_support::Browser, cmd: Value) -> Value {
    tokio::task::block_in_place(|| b.call(cmd))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_crews_page_shows_alarms_takes_acknowledgements_and_commands_only_with_the_token() {
    let Some(mut browser) = test_support::browser("dashboard") else {
        return;
    };
    let rig = Rig::new("dash").await;
    let board = Board::start(rig.pty(), None, true);
    let logs = rig.dir.path().join("logs");
    let rest = format!(
        "[command]\nretry_ms = 200\nretries = 1\n[output.mcap]\ndir = \"{}\"\nflush_ms = 100\n",
        logs.display()
    );
    let cfg = rig.dir.path().join("gateway.toml");
    std::fs::write(
        &cfg,
        radio_config(&rig.name, &rig.link, "", &rest, 200, rig.port),
    )
    .unwrap();
    let gateway_bin = bin_dir().join("gateway");
    let mut gw = Guard(
        Command::new(&gateway_bin)
            .args(["run", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    wait_alive(&rig.session, &rig.name).await;
    let _hb = rig.heard().await;

    let token = rig.dir.path().join("token");
    std::fs::write(&token, TOKEN).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let http = format!("127.0.0.1:{}", free_port());
    let mut watch = Guard(
        Command::new(&gateway_bin)
            .args(["watch", "--connect"])
            .arg(format!("tcp/127.0.0.1:{}", rig.port))
            .args(["--http", &http, "--commands", "--name", "watch@test"])
            .arg("--token-file")
            .arg(&token)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let mut out = std::io::BufReader::new(watch.0.stdout.take().unwrap());
    let mut line = String::new();
    tokio::task::block_in_place(|| out.read_line(&mut line)).unwrap();
    assert!(line.contains(&format!("http://{http}")), "{line:?}");
    let url = format!("http://{http}/");

    let shots = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    std::fs::create_dir_all(&shots).unwrap();
    let session = &rig.session;
    let put = |payload: Vec<u8>| {
        session
            .put("mavlink/out", payload)
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .wait()
            .unwrap();
    };
    put(telemetry(20.0, ""));
    call(
        &mut browser,
        json!({"op": "open", "url": url, "width": 1280, "height": 800}),
    );
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#conn", "attr": "data-state", "value": "live"}),
    );
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": ".gateway[data-name='dash'] .gw-state", "text": "UP"}),
    );

    // A changed depth is on the page within 500 ms of its put; a short trend before it.
    for i in 0..30 {
        put(telemetry(20.0 - f64::from(i) * 0.05, ""));
        tokio::time::sleep(Duration::from_millis(60)).await;
    }
    let t0 = Instant::now();
    put(telemetry(12.34, ""));
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": ".board[data-id='1/1'] span.depth", "text": "12.34",
               "timeout_ms": 5000}),
    );
    let took = t0.elapsed();
    assert!(took < Duration::from_millis(500), "the depth took {took:?}");

    // An alarm raises the banner; its acknowledgement reaches Zenoh and the gateway's MCAP.
    let (acks, _acks) = collect(session, "salvage/alarm_ack");
    put(telemetry(12.30, "SALVAGE_ALARM_ASCENT_FAST"));
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#banner", "attr": "data-level", "value": "critical"}),
    );
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": "#banner-text", "text": "SALVAGE_ALARM_ASCENT_FAST"}),
    );
    // With a token, acknowledging needs it too: typed once, as the crew does.
    call(
        &mut browser,
        json!({"op": "fill", "selector": "#token", "value": TOKEN}),
    );
    call(
        &mut browser,
        json!({"op": "fill", "selector": "#who", "value": "mate"}),
    );
    call(&mut browser, json!({"op": "click", "selector": "#ack"}));
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": "#ack-reply", "text": "Acknowledged by mate"}),
    );
    wait_until(10, "the acknowledgement on zenoh", || acks.len() > 0).await;
    let ack: Value = serde_json::from_slice(&acks.samples()[0].payload().to_bytes()).unwrap();
    assert_eq!(ack["who"], "mate", "{ack}");
    assert_eq!(ack["from"], "watch@test", "{ack}");
    assert_eq!(
        ack["alarms"],
        json!(["board 1/1: SALVAGE_ALARM_ASCENT_FAST"]),
        "{ack}"
    );
    wait_until(10, "the acknowledgement in the MCAP", || {
        !logged(&logs, gateway::topics::ALARM_ACK).is_empty()
    })
    .await;
    let recorded: Value =
        serde_json::from_slice(&logged(&logs, gateway::topics::ALARM_ACK)[0]).unwrap();
    assert_eq!(recorded, ack);
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#banner", "attr": "data-unacknowledged", "value": "0"}),
    );
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": "#ack-last", "text": "Last acknowledged by mate"}),
    );
    let errors = tokio::task::block_in_place(|| browser.errors());
    assert!(errors.is_empty(), "console errors: {errors:?}");

    // Both sizes, for review.
    call(
        &mut browser,
        json!({"op": "screenshot", "path": shots.join("1280x800.png")}),
    );
    call(
        &mut browser,
        json!({"op": "viewport", "width": 390, "height": 844}),
    );
    call(
        &mut browser,
        json!({"op": "screenshot", "path": shots.join("390x844.png")}),
    );
    call(
        &mut browser,
        json!({"op": "screenshot", "path": shots.join("390x844-full.png"), "full_page": true}),
    );
    call(
        &mut browser,
        json!({"op": "viewport", "width": 1280, "height": 800}),
    );

    // A command without the token is refused by the dashboard; nothing reaches the board.
    call(
        &mut browser,
        json!({"op": "fill", "selector": "#token", "value": ""}),
    );
    call(
        &mut browser,
        json!({"op": "fill", "selector": "#cmd-start-depth", "value": "12.5"}),
    );
    call(
        &mut browser,
        json!({"op": "click", "selector": "button[data-cmd='start']"}),
    );
    call(
        &mut browser,
        json!({"op": "click", "selector": "#confirm-yes"}),
    );
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#cmd-result", "attr": "data-outcome", "value": "refused"}),
    );
    let text = call(
        &mut browser,
        json!({"op": "text", "selector": "#cmd-result"}),
    );
    assert!(
        text["text"].as_str().unwrap().contains("401"),
        "{}",
        text["text"]
    );
    assert!(
        board.commands().is_empty(),
        "a refused command reached the board"
    );

    // With the token: confirmed, sent through the gateway's command query, the board's ACK shown.
    call(
        &mut browser,
        json!({"op": "fill", "selector": "#token", "value": TOKEN}),
    );
    call(
        &mut browser,
        json!({"op": "click", "selector": "button[data-cmd='start']"}),
    );
    call(
        &mut browser,
        json!({"op": "click", "selector": "#confirm-yes"}),
    );
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#cmd-result", "attr": "data-outcome", "value": "ack",
               "timeout_ms": 30000}),
    );
    let text = call(
        &mut browser,
        json!({"op": "text", "selector": "#cmd-result"}),
    );
    assert!(
        text["text"]
            .as_str()
            .unwrap()
            .contains("MAV_RESULT_ACCEPTED"),
        "{}",
        text["text"]
    );
    let sent = board.commands();
    assert_eq!(sent.len(), 1, "one START reached the board");
    assert_eq!(sent[0].param1, 12.5);

    // The gateway killed: its state turns down.
    gw.0.kill().unwrap();
    gw.0.wait().unwrap();
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": ".gateway[data-name='dash']", "attr": "data-state",
               "value": "down", "timeout_ms": 20000}),
    );
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": ".gateway[data-name='dash'] .gw-state", "text": "DOWN"}),
    );

    // The dashboard gone: the page says it is stale at once.
    let t0 = Instant::now();
    watch.0.kill().unwrap();
    watch.0.wait().unwrap();
    call(
        &mut browser,
        json!({"op": "wait_attr", "selector": "#conn", "attr": "data-state", "value": "stale",
               "timeout_ms": 5000}),
    );
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    call(
        &mut browser,
        json!({"op": "wait_text", "selector": "#conn", "text": "CONNECTION LOST"}),
    );
    call(
        &mut browser,
        json!({"op": "screenshot", "path": shots.join("1280x800-stale.png")}),
    );
    drop(board);
}

/// Refusals before anything opens: a non-loopback address without TLS and a token, commands
/// without a token, a token file others may read; each exit status 2 with the reason.
#[test]
fn the_dashboard_refuses_what_it_must_not_serve() {
    let bin = bin_dir().join("gateway");
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, TOKEN).unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(&bin).arg("watch").args(args).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["--http", "0.0.0.0:8080"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not a loopback address"), "{err}");
    assert!(err.contains("missing: TLS and a token"), "{err}");
    let (code, err) = run(&["--http", "127.0.0.1:8080", "--commands"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--commands needs --token-file"), "{err}");
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    let t = token.to_str().unwrap();
    let (code, err) = run(&["--http", "127.0.0.1:8080", "--token-file", t]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("chmod 600"), "{err}");
    assert!(!err.contains(TOKEN), "the token is never said: {err}");
}

/// A CA and a certificate it signs for `127.0.0.1` (`server.pem`, `server.key`, `ca.pem` in
/// `dir`); a second CA (`other-ca.pem`) that signed nothing here.
fn tls_files(dir: &std::path::Path) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let ca = |name: &str| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name.push(DnType::CommonName, name);
        let cert = p.self_signed(&key).unwrap();
        (cert.pem(), Issuer::new(p, key))
    };
    let (pem, issuer) = ca("the boat's CA");
    std::fs::write(dir.join("ca.pem"), pem).unwrap();
    std::fs::write(dir.join("other-ca.pem"), ca("somebody else's CA").0).unwrap();
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(vec!["127.0.0.1".to_owned()]).unwrap();
    p.distinguished_name.push(DnType::CommonName, "dashboard");
    let cert = p.signed_by(&key, &issuer).unwrap();
    std::fs::write(dir.join("server.pem"), cert.pem()).unwrap();
    std::fs::write(dir.join("server.key"), key.serialize_pem()).unwrap();
}

/// `GET path` over TLS to `addr`, trusting only the CA in `ca`: the response, or why the
/// handshake or the exchange failed.
async fn https_get(addr: &str, ca: &std::path::Path, path: &str) -> Result<String, String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::pki_types::{CertificateDer, ServerName};
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_file_iter(ca).unwrap() {
        roots.add(c.unwrap()).unwrap();
    }
    // ring, as the gateway's TLS in this build.
    #[allow(deprecated)]
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(std::sync::Arc::new(config));
    let tcp = tokio::net::TcpStream::connect(addr)
        .await
        .map_err(|e| e.to_string())?;
    let host = addr.rsplit_once(':').unwrap().0.to_owned();
    let mut tls = connector
        .connect(ServerName::try_from(host).unwrap(), tcp)
        .await
        .map_err(|e| e.to_string())?;
    let ask = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    tls.write_all(ask.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    let mut got = Vec::new();
    // A server may close without TLS's close_notify: what came before counts.
    let _ = tls.read_to_end(&mut got).await;
    Ok(String::from_utf8_lossy(&got).into_owned())
}

/// The page over TLS: a client trusting the certificate's CA gets it; one trusting another CA
/// refuses the handshake; plain HTTP to the same port gets no page.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_is_served_over_tls_to_who_trusts_its_certificate_only() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let rig = Rig::new("dash-tls").await;
    tls_files(rig.dir.path());
    let token = rig.dir.path().join("token");
    std::fs::write(&token, TOKEN).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let http = format!("127.0.0.1:{}", free_port());
    let mut watch = Guard(
        Command::new(bin_dir().join("gateway"))
            .args(["watch", "--connect"])
            .arg(format!("tcp/127.0.0.1:{}", rig.port))
            .args(["--http", &http, "--name", "watch@tls"])
            .arg("--token-file")
            .arg(&token)
            .arg("--tls-cert")
            .arg(rig.dir.path().join("server.pem"))
            .arg("--tls-key")
            .arg(rig.dir.path().join("server.key"))
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let mut out = std::io::BufReader::new(watch.0.stdout.take().unwrap());
    let mut line = String::new();
    tokio::task::block_in_place(|| out.read_line(&mut line)).unwrap();
    assert!(line.contains(&format!("https://{http}")), "{line:?}");

    let page = https_get(&http, &rig.dir.path().join("ca.pem"), "/")
        .await
        .unwrap();
    assert!(page.starts_with("HTTP/1.1 200"), "{page:.300}");
    assert!(page.to_ascii_lowercase().contains("<html"), "{page:.300}");

    let refused = https_get(&http, &rig.dir.path().join("other-ca.pem"), "/").await;
    let why = refused.expect_err("a client of another CA was served");
    assert!(why.contains("UnknownIssuer"), "{why}");

    let mut plain = tokio::net::TcpStream::connect(&http).await.unwrap();
    plain
        .write_all(
            format!("GET / HTTP/1.1\r\nHost: {http}\r\nConnection: close\r\n\r\n").as_bytes(),
        )
        .await
        .unwrap();
    let mut got = Vec::new();
    let _ = plain.read_to_end(&mut got).await;
    let got = String::from_utf8_lossy(&got);
    assert!(
        !got.contains("<html"),
        "plain HTTP was served the page: {got:.300}"
    );
}
