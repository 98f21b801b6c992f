//! `gateway watch --http` in headless Chromium (test_support::browser: Debian's chromium under
//! Playwright): the page loads without console errors, a depth put on Zenoh is on the page
//! within 500 ms, a `SALVAGE_ALARM` raises the banner and its acknowledgement reaches Zenoh and
//! the gateway's MCAP, a command without the token is refused and one with it is acknowledged
//! by the board on the pty, a killed gateway is shown down and a lost dashboard makes the page
//! say it is stale. In headless Firefox (Debian's firefox-esr under puppeteer-core), at both
//! sizes, the page loads without errors, shows a depth in time and raises the banner.
//! Screenshots at 1280x800 and 390x844 go to `target/tmp/dashboard/`. With
//! `--tls-cert`/`--tls-key` the page is served over TLS to a client that trusts the
//! certificate's CA, and to nobody else.

use crate::support;

use serde_json::{Value, json};
use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::dashboard::{Dashboard, Guard, TOKEN, call, shots};
use support::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_crews_page_shows_alarms_takes_acknowledgements_and_commands_only_with_the_token() {
    let Some(mut browser) = test_support::browser("dashboard") else {
        return;
    };
    let mut dash = Dashboard::start("dash").await;
    let shots = shots();
    let session = &dash.rig.session;
    dash.put(20.0, "");
    dash.open(&mut browser, 1280, 800);

    // A changed depth is on the page within 500 ms of its put; a short trend before it.
    dash.shows_depth_in_time(&mut browser, 12.34).await;

    // An alarm raises the banner; its acknowledgement reaches Zenoh and the gateway's MCAP.
    let (acks, _acks) = collect(session, "salvage/alarm_ack");
    dash.raises_the_banner(&mut browser, 12.30);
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
        !logged(&dash.logs, gateway::topics::ALARM_ACK).is_empty()
    })
    .await;
    let recorded: Value =
        serde_json::from_slice(&logged(&dash.logs, gateway::topics::ALARM_ACK)[0]).unwrap();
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
        dash.board.commands().is_empty(),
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
    let sent = dash.board.commands();
    assert_eq!(sent.len(), 1, "one START reached the board");
    assert_eq!(sent[0].param1, 12.5);

    // The gateway killed: its state turns down.
    dash.gateway.0.kill().unwrap();
    dash.gateway.0.wait().unwrap();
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
    dash.watch.0.kill().unwrap();
    dash.watch.0.wait().unwrap();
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
}

/// The same page in headless Firefox (Debian's firefox-esr over WebDriver BiDi,
/// `test_support::BrowserKind::Firefox`), opened afresh at each of the crew's sizes, a laptop's
/// 1280x800 and a phone's 390x844: live, the gateway up, a depth put on Zenoh on the page within
/// 500 ms, an alarm raising the banner, then cleared; no console or page error, no failed
/// request; screenshots beside Chromium's (`firefox-*.png`).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_crews_page_works_in_firefox_on_a_laptop_and_a_phone() {
    let Some(mut browser) =
        test_support::browser_of(test_support::BrowserKind::Firefox, "dashboard in firefox")
    else {
        return;
    };
    let dash = Dashboard::start("dash-firefox").await;
    let shots = shots();
    dash.put(20.0, "");
    for ((width, height), depth) in [((1280, 800), 12.34), ((390, 844), 11.22)] {
        dash.open(&mut browser, width, height);
        dash.shows_depth_in_time(&mut browser, depth).await;
        dash.raises_the_banner(&mut browser, depth - 0.04);
        let name = format!("firefox-{width}x{height}");
        call(
            &mut browser,
            json!({"op": "screenshot", "path": shots.join(format!("{name}.png"))}),
        );
        call(
            &mut browser,
            json!({"op": "screenshot", "path": shots.join(format!("{name}-full.png")), "full_page": true}),
        );
        // Cleared, so that the next size sees it raised, not already there.
        dash.put(depth - 0.05, "");
        call(
            &mut browser,
            json!({"op": "wait_attr", "selector": "#banner", "attr": "data-level", "value": "none"}),
        );
    }
    let errors = tokio::task::block_in_place(|| browser.errors());
    assert!(errors.is_empty(), "errors in firefox: {errors:?}");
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
