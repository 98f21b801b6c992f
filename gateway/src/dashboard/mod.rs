//! `gateway watch --http ADDR`: the browser dashboard, a thin tokio driver around the sans-IO
//! [`crate::watch`] model, its alarms and its [`Page`].
//!
//! * `access`: the token, a client certificate's name, the authentication of a request and
//!   what it allows, where the page may listen, TLS.
//! * this module: the samples the binary's subscriptions deliver ([`Event`]) into the model,
//!   the page's assets (built in with `include_str!`: no CDN, nothing fetched), one WebSocket
//!   per open page pushing [`crate::watch::Snapshot`]s, the crew's acknowledgements put on
//!   [`Keys::alarm_ack`], commands sent as the Zenoh query on [`Keys::command`] that every
//!   other client sends (the gateway's command path and its access control, unchanged), and
//!   `GET /api/session`, who the page's connection is signed in as. Each connection's
//!   [`Peer`] (its address, and the name of its verified client certificate over TLS with a
//!   client CA) reaches the handlers through axum's `ConnectInfo`.
//!
//! Rules: a push goes out at most every `push_ms` and at least once a second; a WebSocket whose
//! `Origin` is not the page's own is refused, as is a POST without the page's `Origin`; a
//! command is refused unless commands are on and the request is authenticated (the token, or
//! its connection's crew certificate); an acknowledgement made over a crew certificate is in
//! that certificate's name; the token appears in no response, error or log.

pub mod access;

pub use access::{AccessError, ClientName, Tls, Token};

use crate::command::{CommandKind, SalvageCommand};
use crate::keys::{KeyKind, Keys};
use crate::watch::{AlarmAck, Page, Watch};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Path as UrlPath, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use thiserror::Error;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// What the binary's subscriptions deliver: a sample (key, payload, receive time) or a
/// liveliness change (key, alive, time).
#[derive(Debug)]
pub enum Event {
    /// A sample on a subscribed key.
    Sample(String, Vec<u8>, u64),
    /// A gateway's token appeared (`true`) or went.
    Alive(String, bool, u64),
}

/// How the dashboard runs.
#[derive(Debug, Clone)]
pub struct Options {
    /// Where the page listens (checked by [`access::check_listen`]).
    pub listen: SocketAddr,
    /// TLS, required outside loopback; with a client CA, crew certificates authenticate.
    pub tls: Option<Tls>,
    /// The crew's token.
    pub token: Option<Token>,
    /// Whether commands are taken (from an authenticated request).
    pub commands: bool,
    /// The shortest time between two pushes to a page.
    pub push: Duration,
    /// How long a command's query waits for the gateway's reply.
    pub command_timeout: Duration,
    /// This dashboard's name in its acknowledgements.
    pub name: String,
}

impl Options {
    /// The means of authentication configured.
    pub fn auth(&self) -> access::Auth {
        access::Auth {
            token: self.token.is_some(),
            client_ca: self.tls.as_ref().is_some_and(Tls::client_ca),
        }
    }
}

/// One connection to the page: the peer's address and, over TLS with a client CA, the name of
/// the crew certificate it presented (verified in the handshake).
#[derive(Debug, Clone)]
pub struct Peer {
    /// The peer's address.
    pub addr: SocketAddr,
    /// The verified client certificate's name, if it presented one.
    pub client: Option<ClientName>,
}

impl
    axum::extract::connect_info::Connected<axum::serve::IncomingStream<'_, tokio::net::TcpListener>>
    for Peer
{
    fn connect_info(stream: axum::serve::IncomingStream<'_, tokio::net::TcpListener>) -> Peer {
        Peer {
            addr: *stream.remote_addr(),
            client: None,
        }
    }
}

impl axum::extract::connect_info::Connected<axum::serve::IncomingStream<'_, TlsListener>> for Peer {
    fn connect_info(stream: axum::serve::IncomingStream<'_, TlsListener>) -> Peer {
        stream.remote_addr().clone()
    }
}

/// Why the dashboard stopped.
#[derive(Debug, Error)]
pub enum DashboardError {
    /// Refused by the access rules.
    #[error(transparent)]
    Access(#[from] AccessError),
    /// The address could not be bound.
    #[error("--http {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The server failed.
    #[error("the page's server: {0}")]
    Serve(std::io::Error),
}

struct Shared {
    watch: Watch,
    page: Page,
}

#[derive(Clone)]
struct App {
    state: Arc<Mutex<Shared>>,
    /// The generation of the last push (bumped by the driver; each page's socket follows it).
    pushes: tokio::sync::watch::Receiver<u64>,
    session: zenoh::Session,
    keys: Keys,
    opts: Arc<Options>,
    scheme: &'static str,
}

/// A started dashboard: its address and its end.
pub struct Dashboard {
    addr: SocketAddr,
    task: tokio::task::JoinHandle<Result<(), DashboardError>>,
}

impl Dashboard {
    /// The address it listens on (the port given, or the one chosen for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Waits until it ends (the events ended or `cancel` turned true).
    pub async fn join(self) -> Result<(), DashboardError> {
        match self.task.await {
            Ok(r) => r,
            Err(e) => Err(DashboardError::Serve(std::io::Error::other(e.to_string()))),
        }
    }
}

/// Checks the options, binds, and serves the page until `cancel` turns true or `events` ends.
/// `watch` is the model the binary's subscriptions feed through `events` (its keys' prefix is
/// the one used for acknowledgements and commands).
pub async fn start(
    opts: Options,
    session: zenoh::Session,
    watch: Watch,
    mut events: tokio::sync::mpsc::Receiver<Event>,
    mut cancel: crate::cancel::Cancel,
) -> Result<Dashboard, DashboardError> {
    access::check_listen(opts.listen, opts.tls.is_some(), opts.auth())?;
    access::check_commands(opts.commands, opts.auth())?;
    let listener = tokio::net::TcpListener::bind(opts.listen)
        .await
        .map_err(|source| DashboardError::Bind {
            addr: opts.listen,
            source,
        })?;
    let addr = listener.local_addr().map_err(DashboardError::Serve)?;
    let keys = watch.keys().clone();
    let state = Arc::new(Mutex::new(Shared {
        watch,
        page: Page::new(),
    }));
    let (push_tx, pushes) = tokio::sync::watch::channel(0u64);
    let tls = opts.tls.clone();
    let app = App {
        state: state.clone(),
        pushes,
        session,
        keys: keys.clone(),
        scheme: if tls.is_some() { "https" } else { "http" },
        opts: Arc::new(opts),
    };
    let push_every = app.opts.push;
    let router = axum::Router::new()
        .route("/", get(index))
        .route("/app.js", get(app_js))
        .route("/style.css", get(style_css))
        .route("/ws", get(socket))
        .route("/api/session", get(signed_in))
        .route("/api/ack", post(acknowledge))
        .route("/api/command/{name}", post(command))
        .with_state(app);
    let mut stop = cancel.clone();
    let task = tokio::spawn(async move {
        // The driver: events into the model as they come; a push when something changed, at
        // most every `push_every`, and once a second for the ages and the alarms of silence.
        let driver = async {
            let mut tick = tokio::time::interval(push_every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let mut dirty = true;
            let mut last_push = tokio::time::Instant::now();
            loop {
                tokio::select! {
                    ev = events.recv() => {
                        let Some(ev) = ev else { return };
                        let mut s = state.lock().unwrap_or_else(|p| p.into_inner());
                        take(&mut s, &keys, ev);
                        // Whatever else is queued, under the same lock.
                        while let Ok(ev) = events.try_recv() {
                            take(&mut s, &keys, ev);
                        }
                        dirty = true;
                    }
                    _ = tick.tick() => {
                        if dirty || last_push.elapsed() >= Duration::from_secs(1) {
                            {
                                let mut s = state.lock().unwrap_or_else(|p| p.into_inner());
                                let Shared { watch, page } = &mut *s;
                                page.observe(watch, crate::clock::now_ns());
                            }
                            push_tx.send_modify(|g| *g += 1);
                            dirty = false;
                            last_push = tokio::time::Instant::now();
                        }
                    }
                    _ = cancel.cancelled() => return,
                }
            }
        };
        let shutdown = async move { stop.cancelled().await };
        match tls {
            None => {
                let server = axum::serve(
                    listener,
                    router.into_make_service_with_connect_info::<Peer>(),
                )
                .with_graceful_shutdown(shutdown);
                tokio::select! {
                    r = server.into_future() => r.map_err(DashboardError::Serve),
                    _ = driver => Ok(()),
                }
            }
            Some(tls) => {
                let listener = TlsListener::new(listener, tls.config());
                let server = axum::serve(
                    listener,
                    router.into_make_service_with_connect_info::<Peer>(),
                )
                .with_graceful_shutdown(shutdown);
                tokio::select! {
                    r = server.into_future() => r.map_err(DashboardError::Serve),
                    _ = driver => Ok(()),
                }
            }
        }
    });
    Ok(Dashboard { addr, task })
}

fn take(s: &mut Shared, keys: &Keys, ev: Event) {
    match ev {
        Event::Sample(key, payload, at) => {
            if keys.parse(&key) == Some(KeyKind::AlarmAck) {
                // Another dashboard's (or this one's own, back from Zenoh).
                if let Ok(ack) = serde_json::from_slice::<AlarmAck>(&payload) {
                    s.page.acknowledge(ack);
                }
            } else {
                // Bad samples are counted by the model and shown in the page's footer.
                let _ = s.watch.sample(&key, &payload, at);
            }
        }
        Event::Alive(key, alive, at) => {
            let _ = s.watch.liveliness(&key, alive, at);
        }
    }
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-store"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (
                header::CONTENT_SECURITY_POLICY,
                "default-src 'self'; connect-src 'self'; img-src 'self' data:; \
                 frame-ancestors 'none'",
            ),
        ],
        body,
    )
        .into_response()
}

async fn index() -> Response {
    asset("text/html; charset=utf-8", INDEX_HTML)
}

async fn app_js() -> Response {
    asset("text/javascript; charset=utf-8", APP_JS)
}

async fn style_css() -> Response {
    asset("text/css; charset=utf-8", STYLE_CSS)
}

/// Whether the request comes from the page itself: its `Origin` is this server's.
fn same_origin(app: &App, headers: &HeaderMap) -> bool {
    let (Some(origin), Some(host)) = (
        headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()),
        headers.get(header::HOST).and_then(|v| v.to_str().ok()),
    ) else {
        return false;
    };
    origin == format!("{}://{host}", app.scheme)
}

fn json_reply(status: StatusCode, v: serde_json::Value) -> Response {
    (
        status,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        v.to_string(),
    )
        .into_response()
}

/// Why an unauthenticated request is refused, in the terms of what this dashboard takes.
fn unauthenticated(app: &App) -> &'static str {
    match (app.opts.token.is_some(), app.opts.auth().client_ca) {
        (true, true) => "neither a crew certificate nor the right token",
        (false, true) => "no crew certificate",
        _ => "the token is missing or wrong",
    }
}

fn refuse(status: StatusCode, why: &str) -> Response {
    json_reply(status, serde_json::json!({ "error": why }))
}

/// How the request is authenticated: its connection's certificate, else its token.
fn authenticated(app: &App, peer: &Peer, headers: &HeaderMap) -> Option<access::Authenticated> {
    access::authenticate(
        app.opts.token.as_ref(),
        headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok()),
        peer.client.as_ref(),
    )
}

/// `GET /api/session`: who this connection is signed in as (the name of its crew certificate,
/// or `null`), and what the dashboard asks of a page (the token, a certificate, commands). The
/// token itself is never in it.
async fn signed_in(State(app): State<App>, ConnectInfo(peer): ConnectInfo<Peer>) -> Response {
    let auth = app.opts.auth();
    json_reply(
        StatusCode::OK,
        serde_json::json!({
            "signed_in_as": peer.client.as_ref().map(ClientName::as_str),
            "by": peer.client.as_ref().map(|_| "certificate"),
            "token": auth.token,
            "client_ca": auth.client_ca,
            "commands": app.opts.commands,
        }),
    )
}

async fn socket(State(app): State<App>, headers: HeaderMap, ws: WebSocketUpgrade) -> Response {
    if !same_origin(&app, &headers) {
        return refuse(StatusCode::FORBIDDEN, "not this page's origin");
    }
    ws.on_upgrade(move |s| follow(s, app))
}

/// One open page: a hello, a full snapshot, then an update on every push.
async fn follow(mut ws: WebSocket, app: App) {
    let hello = serde_json::json!({
        "type": "hello",
        "commands": app.opts.commands,
        "token_required": app.opts.token.is_some(),
        "name": app.opts.name,
        "prefix": app.keys.prefix(),
        "commands_list": CommandKind::ALL.iter().map(|k| serde_json::json!({
            "name": k.name(),
            "parameters": k.parameters().iter().map(|p| serde_json::json!({
                "name": p.0, "required": p.2,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    if ws
        .send(Message::Text(hello.to_string().into()))
        .await
        .is_err()
    {
        return;
    }
    let mut pushes = app.pushes.clone();
    let mut since = 0u64;
    loop {
        let text = {
            let s = app.state.lock().unwrap_or_else(|p| p.into_inner());
            let snap = s.page.snapshot(&s.watch, crate::clock::now_ns(), since);
            since = snap.seq;
            let mut v = match serde_json::to_value(&snap) {
                Ok(v) => v,
                Err(_) => return,
            };
            v["type"] = "snapshot".into();
            v.to_string()
        };
        if ws.send(Message::Text(text.into())).await.is_err() {
            return;
        }
        tokio::select! {
            changed = pushes.changed() => if changed.is_err() { return },
            msg = ws.recv() => match msg {
                // The page says nothing on the socket; a close or an error ends it.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

/// `POST /api/ack` `{"who": NAME, "alarms": [ID, ...]}`: the acknowledgement put on Zenoh
/// (with `Block`, never dropped) and taken at once. With a token or a client CA, only from an
/// authenticated request ([`access::may_acknowledge`]); over a crew certificate `who` is the
/// certificate's name, whatever the page sent.
async fn acknowledge(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<Peer>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> Response {
    if !same_origin(&app, &headers) {
        return refuse(StatusCode::FORBIDDEN, "not this page's origin");
    }
    let by = authenticated(&app, &peer, &headers);
    if !access::may_acknowledge(app.opts.auth(), by.as_ref()) {
        return refuse(StatusCode::UNAUTHORIZED, unauthenticated(&app));
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Ask {
        who: String,
        alarms: Vec<String>,
    }
    let ask: Ask = match serde_json::from_slice(&body) {
        Ok(a) => a,
        Err(e) => return refuse(StatusCode::BAD_REQUEST, &e.to_string()),
    };
    let who = match by.as_ref().and_then(access::Authenticated::who) {
        Some(name) => Ok(name),
        None => AlarmAck::check_who(&ask.who),
    };
    let who = match who {
        Ok(w) => w.to_owned(),
        Err(e) => return refuse(StatusCode::BAD_REQUEST, e),
    };
    if ask.alarms.is_empty() || ask.alarms.len() > 256 {
        return refuse(StatusCode::BAD_REQUEST, "name 1 to 256 alarms");
    }
    let ack = AlarmAck {
        who,
        at_ns: crate::clock::now_ns(),
        alarms: ask.alarms,
        from: app.opts.name.clone(),
    };
    let Ok(json) = serde_json::to_vec(&ack) else {
        return refuse(StatusCode::INTERNAL_SERVER_ERROR, "encoding");
    };
    let put = app
        .session
        .put(app.keys.alarm_ack(), json)
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await;
    if let Err(e) = put {
        return refuse(
            StatusCode::BAD_GATEWAY,
            &format!("publishing on Zenoh: {e}"),
        );
    }
    app.state
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .page
        .acknowledge(ack.clone());
    json_reply(StatusCode::OK, serde_json::json!({ "ack": ack }))
}

/// `POST /api/command/NAME` `{"depth": 12.5, ...}` with `Authorization: Bearer TOKEN` or over
/// a crew certificate: checked as the gateway checks a query ([`SalvageCommand::from_query`]),
/// then sent as the query on [`Keys::command`]; the reply is the gateway's JSON (the board's
/// `COMMAND_ACK`, a timeout, `not_written`), or why there was none.
async fn command(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<Peer>,
    UrlPath(name): UrlPath<String>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> Response {
    if !same_origin(&app, &headers) {
        return refuse(StatusCode::FORBIDDEN, "not this page's origin");
    }
    if !app.opts.commands {
        return refuse(
            StatusCode::FORBIDDEN,
            "commands are off on this dashboard (gateway watch --commands)",
        );
    }
    let by = authenticated(&app, &peer, &headers);
    if !access::may_command(app.opts.commands, by.as_ref()) {
        return refuse(StatusCode::UNAUTHORIZED, unauthenticated(&app));
    }
    let Some(kind) = CommandKind::from_name(&name) else {
        return refuse(StatusCode::NOT_FOUND, "no such command");
    };
    let params: serde_json::Map<String, serde_json::Value> =
        if body.iter().all(u8::is_ascii_whitespace) {
            Default::default()
        } else {
            match serde_json::from_slice(&body) {
                Ok(p) => p,
                Err(e) => return refuse(StatusCode::BAD_REQUEST, &e.to_string()),
            }
        };
    let mut selector = Vec::new();
    for (k, v) in &params {
        let Some(x) = v.as_f64() else {
            return refuse(StatusCode::BAD_REQUEST, &format!("{k}: not a number"));
        };
        selector.push(format!("{k}={x}"));
    }
    let selector = selector.join(";");
    if let Err(e) = SalvageCommand::from_query(kind, &selector, None) {
        return refuse(StatusCode::BAD_REQUEST, &e.to_string());
    }
    let key = app.keys.command(kind.name());
    let full = if selector.is_empty() {
        key.clone()
    } else {
        format!("{key}?{selector}")
    };
    let replies = match app
        .session
        .get(full.as_str())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .timeout(app.opts.command_timeout)
        .await
    {
        Ok(r) => r,
        Err(e) => return refuse(StatusCode::BAD_GATEWAY, &format!("query {key}: {e}")),
    };
    let sent = serde_json::json!({ "command": kind.name(), "parameters": params });
    match replies.recv_async().await {
        Ok(r) => match r.result() {
            Ok(sample) => {
                let bytes = sample.payload().to_bytes();
                let reply: serde_json::Value = serde_json::from_slice(&bytes)
                    .unwrap_or_else(|_| String::from_utf8_lossy(&bytes).into_owned().into());
                json_reply(
                    StatusCode::OK,
                    serde_json::json!({ "sent": sent, "reply": reply }),
                )
            }
            Err(e) => {
                let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                json_reply(
                    StatusCode::OK,
                    serde_json::json!({ "sent": sent, "refused": why }),
                )
            }
        },
        Err(_) => json_reply(
            StatusCode::OK,
            serde_json::json!({
                "sent": sent,
                "reply": { "outcome": "no_reply", "after_s": app.opts.command_timeout.as_secs_f64() },
            }),
        ),
    }
}

/// TLS over a TCP listener for [`axum::serve`]: each handshake on a task of its own (bounded
/// in time), so a slow client holds up nobody. A client certificate the configuration's
/// verifier refused has failed the handshake; one it accepted gives the connection's
/// [`Peer::client`], or none when it names nobody usable (said on stderr, without the
/// certificate).
pub struct TlsListener {
    rx: tokio::sync::mpsc::Receiver<(tokio_rustls::server::TlsStream<tokio::net::TcpStream>, Peer)>,
    addr: SocketAddr,
    _accept: tokio::task::JoinHandle<()>,
}

impl TlsListener {
    fn new(
        listener: tokio::net::TcpListener,
        config: Arc<tokio_rustls::rustls::ServerConfig>,
    ) -> TlsListener {
        let addr = listener
            .local_addr()
            .unwrap_or_else(|_| ([0, 0, 0, 0], 0).into());
        let acceptor = tokio_rustls::TlsAcceptor::from(config);
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let accept = tokio::spawn(async move {
            loop {
                let Ok((tcp, peer)) = listener.accept().await else {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                };
                let acceptor = acceptor.clone();
                let tx = tx.clone();
                tokio::spawn(async move {
                    let hs = tokio::time::timeout(Duration::from_secs(10), acceptor.accept(tcp));
                    if let Ok(Ok(tls)) = hs.await {
                        let client = tls
                            .get_ref()
                            .1
                            .peer_certificates()
                            .and_then(|chain| chain.first())
                            .and_then(|leaf| match ClientName::from_der(leaf) {
                                Ok(name) => Some(name),
                                Err(why) => {
                                    eprintln!(
                                        "dashboard: the client certificate of {peer} verified \
                                         but {why}: taken as no certificate"
                                    );
                                    None
                                }
                            });
                        let _ = tx.send((tls, Peer { addr: peer, client })).await;
                    }
                });
            }
        });
        TlsListener {
            rx,
            addr,
            _accept: accept,
        }
    }
}

impl axum::serve::Listener for TlsListener {
    type Io = tokio_rustls::server::TlsStream<tokio::net::TcpStream>;
    type Addr = Peer;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.rx.recv().await {
            Some(c) => c,
            // The accepting task never ends while the listener lives.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Peer> {
        Ok(Peer {
            addr: self.addr,
            client: None,
        })
    }
}

impl Drop for TlsListener {
    fn drop(&mut self) {
        self._accept.abort();
    }
}
