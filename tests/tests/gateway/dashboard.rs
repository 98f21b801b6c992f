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
use std::process::Command;
use std::time::{Duration, Instant};
use support::board::Board;
use support::dashboard::{self, Dashboard, TOKEN, call, shots, token_file};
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
/// `dir`); a second CA (`other-ca.pem`) that signed nothing for the server. The crew's client
/// certificates: `crew.pem`/`crew.key`, signed by the first CA for [`CREW`]; `stranger.pem`/
/// `stranger.key`, the same name signed by the second CA.
fn tls_files(dir: &std::path::Path) {
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    };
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
    let (other_pem, other) = ca("somebody else's CA");
    std::fs::write(dir.join("other-ca.pem"), other_pem).unwrap();
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(vec!["127.0.0.1".to_owned()]).unwrap();
    p.distinguished_name.push(DnType::CommonName, "dashboard");
    let cert = p.signed_by(&key, &issuer).unwrap();
    std::fs::write(dir.join("server.pem"), cert.pem()).unwrap();
    std::fs::write(dir.join("server.key"), key.serialize_pem()).unwrap();
    for (file, issuer) in [("crew", &issuer), ("stranger", &other)] {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.distinguished_name = rcgen::DistinguishedName::new();
        p.distinguished_name.push(DnType::CommonName, CREW);
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        let cert = p.signed_by(&key, issuer).unwrap();
        std::fs::write(dir.join(format!("{file}.pem")), cert.pem()).unwrap();
        std::fs::write(dir.join(format!("{file}.key")), key.serialize_pem()).unwrap();
    }
}

/// The crew member the client certificates of [`tls_files`] name.
const CREW: &str = "bosun Ana Lima";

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
    let token = token_file(rig.dir.path());
    let http = format!("127.0.0.1:{}", free_port());
    let dir = rig.dir.path();
    let (_watch, _out) = dashboard::watch(
        rig.port,
        &http,
        "https",
        [
            "--name".as_ref(),
            "watch@tls".as_ref(),
            "--token-file".as_ref(),
            token.as_os_str(),
            "--tls-cert".as_ref(),
            dir.join("server.pem").as_os_str(),
            "--tls-key".as_ref(),
            dir.join("server.key").as_os_str(),
        ],
    );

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

/// A TLS client trusting only `dir`'s `ca.pem`, presenting the client certificate in `dir`'s
/// `{client}.pem` and `{client}.key` if `client` names one.
fn connector(dir: &std::path::Path, client: Option<&str>) -> tokio_rustls::TlsConnector {
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_file_iter(dir.join("ca.pem")).unwrap() {
        roots.add(c.unwrap()).unwrap();
    }
    // ring, as the gateway's TLS in this build.
    #[allow(deprecated)]
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let builder = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots);
    let config = match client {
        None => builder.with_no_client_auth(),
        Some(name) => {
            let chain = CertificateDer::pem_file_iter(dir.join(format!("{name}.pem")))
                .unwrap()
                .collect::<Result<Vec<_>, _>>()
                .unwrap();
            let key = PrivateKeyDer::from_pem_file(dir.join(format!("{name}.key"))).unwrap();
            builder.with_client_auth_cert(chain, key).unwrap()
        }
    };
    tokio_rustls::TlsConnector::from(std::sync::Arc::new(config))
}

/// A TLS connection to `addr` as [`connector`] makes it.
async fn tls_connect(
    addr: &str,
    dir: &std::path::Path,
    client: Option<&str>,
) -> Result<tokio_rustls::client::TlsStream<tokio::net::TcpStream>, String> {
    use tokio_rustls::rustls::pki_types::ServerName;
    let tcp = tokio::net::TcpStream::connect(addr)
        .await
        .map_err(|e| e.to_string())?;
    let host = addr.rsplit_once(':').unwrap().0.to_owned();
    connector(dir, client)
        .connect(ServerName::try_from(host).unwrap(), tcp)
        .await
        .map_err(|e| e.to_string())
}

/// What the server says to a client of `client`'s certificate that sends nothing after its
/// handshake: the error its read ends with (the server's TLS alert when it refused the
/// certificate), or `Ok` with what it read.
async fn after_handshake(
    addr: &str,
    dir: &std::path::Path,
    client: Option<&str>,
) -> Result<Vec<u8>, String> {
    use tokio::io::AsyncReadExt;
    let mut tls = tls_connect(addr, dir, client).await?;
    let mut got = Vec::new();
    match tokio::time::timeout(Duration::from_secs(2), tls.read_to_end(&mut got)).await {
        Ok(Err(e)) => Err(e.to_string()),
        // Silence: the server waits for a request.
        Ok(Ok(_)) | Err(_) => Ok(got),
    }
}

/// `method path` with the JSON `body` over TLS to `addr`, as [`connector`] makes it, with the
/// page's own `Origin`: the status and the body, or why the handshake or the exchange failed
/// (a server that refused the client's certificate answers nothing).
async fn https_call(
    addr: &str,
    dir: &std::path::Path,
    client: Option<&str>,
    method: &str,
    path: &str,
    body: &str,
) -> Result<(u16, String), String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tls = tls_connect(addr, dir, client).await?;
    let ask = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nOrigin: https://{addr}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    tls.write_all(ask.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    let mut got = Vec::new();
    // A server may close without TLS's close_notify: what came before counts.
    let read = tls.read_to_end(&mut got).await;
    if got.is_empty() {
        return Err(match read {
            Err(e) => e.to_string(),
            Ok(_) => "closed without an answer".to_owned(),
        });
    }
    let got = String::from_utf8_lossy(&got).into_owned();
    let status = got
        .strip_prefix("HTTP/1.1 ")
        .and_then(|r| r.get(..3))
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| format!("not an HTTP response: {got:.200}"))?;
    let body = got
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_owned())
        .unwrap_or_default();
    Ok((status, body))
}

/// `--tls-client-ca`: a board on a pty behind a gateway, and a dashboard with commands whose
/// only authentication is the crew's CA (no token). A client holding a crew certificate is
/// signed in as its name, sends a command with no token that the board acknowledges (through
/// the gateway's command query), and acknowledges alarms in the certificate's name whatever it
/// typed; a client without a certificate sees the page but is refused 401 for both; a
/// certificate of the same name from another CA fails the handshake and reaches nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_crew_certificate_signs_the_page_in_for_commands_and_acknowledgements_without_the_token()
{
    let rig = Rig::new("dash-cert").await;
    let board = Board::start(rig.pty(), None, true);
    let _gw = rig
        .start(&radio_config(
            &rig.name,
            &rig.link,
            "",
            "[command]\nretry_ms = 200\nretries = 1\n",
            200,
            rig.port,
        ))
        .await;
    let _hb = rig.heard().await;
    let dir = rig.dir.path();
    tls_files(dir);
    let http = format!("127.0.0.1:{}", free_port());
    let (pem, key, ca) = (
        dir.join("server.pem"),
        dir.join("server.key"),
        dir.join("ca.pem"),
    );
    let (_watch, _out) = dashboard::watch(
        rig.port,
        &http,
        "https",
        [
            "--commands".as_ref(),
            "--name".as_ref(),
            "watch@cert".as_ref(),
            "--tls-cert".as_ref(),
            pem.as_os_str(),
            "--tls-key".as_ref(),
            key.as_os_str(),
            "--tls-client-ca".as_ref(),
            ca.as_os_str(),
        ],
    );
    let call =
        |client: Option<&'static str>, method: &'static str, path: &'static str, body: String| {
            let http = http.clone();
            async move { https_call(&http, dir, client, method, path, &body).await }
        };

    // Who each connection is signed in as.
    let (status, body) = call(Some("crew"), "GET", "/api/session", String::new())
        .await
        .unwrap();
    assert_eq!(status, 200, "{body}");
    let session: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(session["signed_in_as"], CREW, "{session}");
    assert_eq!(session["by"], "certificate", "{session}");
    assert_eq!(session["client_ca"], true, "{session}");
    assert_eq!(session["token"], false, "{session}");
    let (status, body) = call(None, "GET", "/api/session", String::new())
        .await
        .unwrap();
    assert_eq!(status, 200, "{body}");
    let session: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(session["signed_in_as"], Value::Null, "{session}");
    // Without a certificate the page is still served.
    let (status, page) = call(None, "GET", "/", String::new()).await.unwrap();
    assert_eq!(status, 200);
    assert!(page.contains("id=\"session\""), "{page:.300}");

    // No certificate and no token: refused, nothing reaches the board.
    let start = json!({"depth": 12.5}).to_string();
    let (status, body) = call(None, "POST", "/api/command/start", start.clone())
        .await
        .unwrap();
    assert_eq!(status, 401, "{body}");
    assert!(body.contains("no crew certificate"), "{body}");
    // Another CA's certificate with the crew's name: the handshake refuses it (the server's
    // alert), so a command over it is answered by nobody.
    let why = after_handshake(&http, dir, Some("stranger"))
        .await
        .expect_err("the server took a certificate of another CA");
    assert!(why.contains("received fatal alert: UnknownCA"), "{why}");
    assert_eq!(
        after_handshake(&http, dir, Some("crew")).await,
        Ok(Vec::new()),
        "the crew's certificate is taken"
    );
    call(
        Some("stranger"),
        "POST",
        "/api/command/start",
        start.clone(),
    )
    .await
    .expect_err("a certificate of another CA was answered");
    assert!(
        board.commands().is_empty(),
        "a refused command reached the board"
    );

    // The crew's certificate, no token: the command's query, the board's ACK.
    let (status, body) = call(Some("crew"), "POST", "/api/command/start", start.clone())
        .await
        .unwrap();
    assert_eq!(status, 200, "{body}");
    let reply: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(reply["reply"]["outcome"], "ack", "{reply}");
    assert_eq!(reply["reply"]["result"], "MAV_RESULT_ACCEPTED", "{reply}");
    let sent = board.commands();
    assert_eq!(sent.len(), 1, "one START reached the board");
    assert_eq!(sent[0].param1, 12.5);

    // Acknowledgements: refused without a certificate (no token here) or with the stranger's;
    // with the crew's, published in the certificate's name, not the typed one.
    let (acks, _acks) = collect(&rig.session, "salvage/alarm_ack");
    let ack = json!({"who": "somebody typed", "alarms": ["board 1/1: SALVAGE_ALARM_ASCENT_FAST"]})
        .to_string();
    let (status, body) = call(None, "POST", "/api/ack", ack.clone()).await.unwrap();
    assert_eq!(status, 401, "{body}");
    assert!(
        call(Some("stranger"), "POST", "/api/ack", ack.clone())
            .await
            .is_err()
    );
    let (status, body) = call(Some("crew"), "POST", "/api/ack", ack.clone())
        .await
        .unwrap();
    assert_eq!(status, 200, "{body}");
    wait_until(10, "the acknowledgement on zenoh", || acks.len() > 0).await;
    let samples = acks.samples();
    assert_eq!(
        samples.len(),
        1,
        "only the crew's acknowledgement is published"
    );
    let got: Value = serde_json::from_slice(&samples[0].payload().to_bytes()).unwrap();
    assert_eq!(got["who"], CREW, "{got}");
    assert_eq!(got["from"], "watch@cert", "{got}");
    assert_eq!(
        got["alarms"],
        json!(["board 1/1: SALVAGE_ALARM_ASCENT_FAST"]),
        "{got}"
    );
    drop(board);
}

/// `--tls-client-ca` refused before anything opens: without `--tls-cert`/`--tls-key`, and with
/// a file holding no certificate; each exit status 2 with the reason.
#[test]
fn a_client_ca_without_tls_or_without_a_certificate_is_refused() {
    let bin = bin_dir().join("gateway");
    let dir = tempfile::tempdir().unwrap();
    tls_files(dir.path());
    let ca = dir.path().join("ca.pem");
    let run = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(&bin).arg("watch").args(args).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let os = |s: &str| std::ffi::OsString::from(s);
    let (code, err) = run(&[
        &os("--http"),
        &os("127.0.0.1:8080"),
        &os("--tls-client-ca"),
        ca.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--tls-cert") && err.contains("--tls-key"),
        "{err}"
    );
    let empty = dir.path().join("empty.pem");
    std::fs::write(&empty, "no certificate here\n").unwrap();
    let (code, err) = run(&[
        &os("--http"),
        &os("127.0.0.1:8080"),
        &os("--tls-cert"),
        dir.path().join("server.pem").as_os_str(),
        &os("--tls-key"),
        dir.path().join("server.key").as_os_str(),
        &os("--tls-client-ca"),
        empty.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--tls-client-ca") && err.contains("no certificate"),
        "{err}"
    );
    assert!(!err.contains("PRIVATE KEY"), "{err}");
}
