//! `gateway run --config FILE` bridges the board's traffic to Zenoh and MCAP until SIGINT or
//! SIGTERM; `gateway recover BROKEN.mcap OUT.mcap` rebuilds a complete log from a damaged one;
//! `gateway check --config FILE` validates a configuration; `gateway watch` shows what the
//! gateways publish (boards' live values, alarms, the gateways' health) as a table in the
//! terminal, redrawn until Ctrl-C, or once (`--once`) for scripts and tests. `gateway info
//! LOG...` describes field logs and `gateway convert IN... OUT` converts them (see
//! [`gateway::logs`]).

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(version, about = "MAVLink, CAN and NMEA to Zenoh and MCAP")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs the gateway.
    Run {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
    },
    /// Validates a configuration file and exits.
    Check {
        /// The configuration file (TOML).
        #[arg(long)]
        config: PathBuf,
    },
    /// Subscribes to the gateways' Zenoh keys and shows the boards' live values, the alarms and
    /// the gateways' health as a table.
    Watch(WatchArgs),
    /// Describes logs (MCAP recordings, .tlog, candump -l, NMEA 0183; the kind is read from the
    /// content): times, channels and rates, MAVLink sources and losses, CAN ids and periods,
    /// gaps, the definitions it was decoded with, damage.
    Info(InfoArgs),
    /// Converts a .tlog or candump log to an MCAP recording of the live gateway's shape, an MCAP
    /// recording to .tlog or candump, or to MCAP by time range and topics.
    Convert(ConvertArgs),
    /// Plays a recording back on its recorded schedule: to Zenoh (the live keys under
    /// `replay/`), to the Foxglove app, to a CAN bus, to a MAVLink peer, to an NMEA port. Keys in a terminal: space
    /// pause/resume, arrows seek 10 s, + and - the rate, . one message, q quit.
    Replay(ReplayArgs),
    /// Rebuilds a complete MCAP file from a truncated or damaged one.
    Recover {
        /// The damaged log.
        input: PathBuf,
        /// Where to write the rebuilt log.
        output: PathBuf,
    },
}

#[derive(clap::Args)]
struct InfoArgs {
    /// The logs: MCAP files and folders of them (one recording), or .tlog, candump and NMEA
    /// files (each described on its own).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// A DBC file naming the CAN ids (default: the DBC attached to the recording).
    #[arg(long)]
    dbc: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ConvertArgs {
    /// The input: one .tlog or candump log, or MCAP files and folders (one recording).
    #[arg(required = true, num_args = 1..)]
    input: Vec<PathBuf>,
    /// The output file (never overwritten).
    output: PathBuf,
    /// The output's kind; default from its extension (.mcap, .tlog, .log or .candump).
    #[arg(long, value_enum)]
    to: Option<OutKind>,
    /// From this time: an offset from the start (90s, 1m30s) or a UTC time.
    #[arg(long)]
    start: Option<gateway::logs::TimeArg>,
    /// Up to this time (excluded): an offset from the start or a UTC time.
    #[arg(long)]
    end: Option<gateway::logs::TimeArg>,
    /// Only the topics matching this regular expression (MCAP topics, e.g. '^/mavlink/').
    #[arg(long)]
    topics: Option<String>,
    /// Leave out the topics matching this regular expression.
    #[arg(long)]
    exclude: Option<String>,
    /// The link name a .tlog's frames are recorded under (/mavlink_raw/LINK).
    #[arg(long, default_value = "tlog")]
    link: String,
    /// The DBC that decodes a candump log's frames (default: the salvage catalogue).
    #[arg(long)]
    dbc: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ReplayArgs {
    /// The logs: MCAP files and folders of them (one recording, played in time order), or one
    /// .tlog or candump log.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// An output (repeat for several): zenoh, foxglove:HOST:PORT (the Foxglove app's
    /// WebSocket, loopback only; the replay then waits at the end for the app's controls until
    /// Ctrl-C), can:ADDR (a transport address such as socketcand:127.0.0.1:29536/can0),
    /// mavlink:udp:HOST:PORT, mavlink:tcp:HOST:PORT, mavlink:serial:PATH@BAUD, nmea:PATH@BAUD.
    #[arg(long = "to", required = true, value_name = "OUTPUT")]
    to: Vec<String>,
    /// Times real time, 0.01 to 1000.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max")]
    rate: f64,
    /// As fast as the outputs take it (nothing dropped).
    #[arg(long)]
    max: bool,
    /// From this time: an offset from the start (90s, 1m30s) or a UTC time.
    #[arg(long)]
    start: Option<gateway::logs::TimeArg>,
    /// Up to this time (excluded): an offset from the start or a UTC time.
    #[arg(long)]
    end: Option<gateway::logs::TimeArg>,
    /// From the start again at the end, until stopped.
    #[arg(long = "loop")]
    looping: bool,
    /// Start paused: wait for space, or a `play` query.
    #[arg(long)]
    paused: bool,
    /// Only the topics matching this regular expression (MCAP topics, e.g. '^/can').
    #[arg(long)]
    topics: Option<String>,
    /// Leave out the topics matching this regular expression.
    #[arg(long)]
    exclude: Option<String>,
    /// Leave out these CAN frames on every output (repeat, or separate with commas): an
    /// identifier in hex (0x20), a DBC message (ValveCommand), or a DBC node (CONTROLLER: every
    /// message it transmits). Replaying a trial's bus to a live board: --exclude-can
    /// CONTROLLER,SerialMark plays only the plant's frames.
    #[arg(long, value_name = "ID|MESSAGE|NODE", value_delimiter = ',')]
    exclude_can: Vec<String>,
    /// The replay's name in its Zenoh keys (replay/NAME/status, ...); default the first log's
    /// file name.
    #[arg(long)]
    name: Option<String>,
    /// Publish on the live keys, without the replay/ prefix; refused while a live gateway's
    /// liveliness token is on them.
    #[arg(long)]
    as_live: bool,
    /// Listen here for the monitors to connect to (peer mode; repeat for several), e.g.
    /// tcp/127.0.0.1:7447 when no router or gateway is there to connect to.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    #[command(flatten)]
    session: SessionArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum OutKind {
    Mcap,
    Tlog,
    Candump,
}

/// How a command that only connects to Zenoh (`watch`, `replay`) finds the gateways.
#[derive(clap::Args)]
struct SessionArgs {
    /// A Zenoh endpoint to connect to (repeat for several); default tcp/127.0.0.1:7447, or the
    /// `[zenoh]` section's `connect.endpoints` when `--config` gives some.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// The session's mode; default client, or the `[zenoh]` section's `mode`.
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// The gateways' key prefix (empty, or ending in `/`); default the file's
    /// `output.zenoh.prefix`, else empty.
    #[arg(long)]
    prefix: Option<String>,
    /// A gateway configuration file: only its `[zenoh]` section (mode, connect endpoints, TLS,
    /// access control, ...) and `output.zenoh.prefix` are used. This command listens nowhere
    /// and multicast scouting stays off whatever the file says.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(clap::Args)]
struct WatchArgs {
    #[command(flatten)]
    session: SessionArgs,
    /// Redraw period.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(10..))]
    interval_ms: u64,
    /// Print one table (no terminal codes) once a board and a gateway status were seen, one
    /// interval later, and exit 0; exit 1 if none were seen within `--wait-ms`.
    #[arg(long)]
    once: bool,
    /// With `--once`: how long to wait for a board and a gateway.
    #[arg(long, default_value_t = 10_000)]
    wait_ms: u64,
    /// Serve the crew's page in a browser at this address (e.g. 127.0.0.1:8080) instead of the
    /// table. Loopback unless TLS and authentication (a token, a client CA) are given.
    #[arg(long, value_name = "ADDR", conflicts_with = "once")]
    http: Option<std::net::SocketAddr>,
    /// The crew's token (a file only its owner may read): needed for commands, and for
    /// acknowledging alarms when given.
    #[arg(long, requires = "http")]
    token_file: Option<PathBuf>,
    /// Take the salvage commands from a page holding the token or a crew certificate.
    #[arg(long, requires = "http")]
    commands: bool,
    /// TLS certificate chain (PEM) of the page.
    #[arg(long, requires_all = ["http", "tls_key"])]
    tls_cert: Option<PathBuf>,
    /// TLS private key (PEM) of the page.
    #[arg(long, requires_all = ["http", "tls_cert"])]
    tls_key: Option<PathBuf>,
    /// The crew's CA (PEM): the page asks for a client certificate, verified against it; one
    /// signs the page in as its common name, for commands and acknowledgements without the
    /// token. A page without a certificate still sees. Needs --tls-cert and --tls-key.
    #[arg(long, value_name = "FILE", requires_all = ["http", "tls_cert", "tls_key"])]
    tls_client_ca: Option<PathBuf>,
    /// The shortest time between two pushes to a page.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(10..=1000))]
    push_ms: u64,
    /// This dashboard's name in the acknowledgements it publishes (default watch@HOSTNAME).
    #[arg(long)]
    name: Option<String>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Mode {
    Client,
    Peer,
}

/// A command whose every failure is bad input (a file that is not a log, a filter matching
/// nothing, an output that cannot be written): said on stderr, exit status 2.
fn bad_input_is_2(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn info(args: InfoArgs) -> anyhow::Result<()> {
    let dbc = match &args.dbc {
        Some(p) => {
            let d = gateway::logs::convert::Dbc::load(p)?;
            Some(gateway::logs::info::DbcArg {
                name: d.name,
                db: d.db,
            })
        }
        None => None,
    };
    let infos = gateway::logs::info::describe(&args.logs, dbc.as_ref())?;
    for (i, info) in infos.iter().enumerate() {
        if i > 0 {
            println!();
        }
        print!("{info}");
    }
    Ok(())
}

fn regex_arg(flag: &str, r: &Option<String>) -> anyhow::Result<Option<regex::Regex>> {
    r.as_deref()
        .map(|r| regex::Regex::new(r).with_context(|| format!("{flag} {r:?}")))
        .transpose()
}

fn convert(args: ConvertArgs) -> anyhow::Result<()> {
    use gateway::logs::{LogKind, convert as c};
    let to = match args.to {
        Some(OutKind::Mcap) => LogKind::Mcap,
        Some(OutKind::Tlog) => LogKind::Tlog,
        Some(OutKind::Candump) => LogKind::Candump,
        None => c::kind_of_output(&args.output).with_context(|| {
            format!(
                "{}: say the output's kind with --to mcap|tlog|candump (or name it .mcap,                  .tlog, .log)",
                args.output.display()
            )
        })?,
    };
    let mut opts = c::ConvertOptions {
        topics: regex_arg("--topics", &args.topics)?,
        exclude: regex_arg("--exclude", &args.exclude)?,
        link: gateway::keys::chunk(&args.link),
        dbc: args.dbc.as_deref().map(c::Dbc::load).transpose()?,
        ..Default::default()
    };
    if args.start.is_some() || args.end.is_some() {
        let first = gateway::logs::first_time(&args.input)?.unwrap_or(0);
        opts.start = args.start.map(|t| t.resolve(first));
        opts.end = args.end.map(|t| t.resolve(first));
        if let (Some(s), Some(e)) = (opts.start, opts.end)
            && e <= s
        {
            anyhow::bail!("--end must come after --start");
        }
    }
    let done = c::convert(&args.input, &args.output, to, &opts)?;
    for n in &done.notes {
        eprintln!("note: {n}");
    }
    println!(
        "{}: {} messages written{}",
        args.output.display(),
        done.written,
        if done.filtered > 0 {
            format!(", {} left out by the filters", done.filtered)
        } else {
            String::new()
        }
    );
    Ok(())
}

fn main() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { config } => {
            gateway::config::Config::load(&config)?;
            println!("{}: ok", config.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Watch(args) => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("starting the runtime")?;
            rt.block_on(watch(args))
        }
        Command::Info(args) => Ok(bad_input_is_2(info(args))),
        Command::Convert(args) => Ok(bad_input_is_2(convert(args))),
        Command::Replay(args) => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("starting the runtime")?;
            rt.block_on(replay(args))
        }
        Command::Recover { input, output } => {
            let r = logbook::recover(&input, &output)?;
            println!(
                "{}: {} messages, {} attachments, {} metadata records written to {}{}",
                input.display(),
                r.messages,
                r.attachments,
                r.metadata,
                output.display(),
                if r.damaged {
                    " (the input was damaged or incomplete; what followed the damage is lost)"
                } else {
                    ""
                }
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Run { config } => {
            let cfg = gateway::config::Config::load(&config)?;
            let text = std::fs::read_to_string(&config)
                .with_context(|| format!("reading {}", config.display()))?;
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .context("starting the runtime")?;
            rt.block_on(async move {
                let (tx, rx) = tokio::sync::watch::channel(false);
                let gw = tokio::spawn(gateway::run::run(cfg, text, gateway::Cancel(rx)));
                let mut term =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                        .context("installing the SIGTERM handler")?;
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {},
                    _ = term.recv() => {},
                }
                let _ = tx.send(true);
                gw.await.context("the gateway task")??;
                anyhow::Ok(ExitCode::SUCCESS)
            })
        }
    }
}

/// The session's configuration and the key prefix, from the arguments and the optional file;
/// also the endpoints in words for messages. With `listen` endpoints (a replay others connect
/// to) the session is a peer listening there, connecting only where it is told.
fn session_setup(
    args: &SessionArgs,
    listen: &[String],
) -> anyhow::Result<(zenoh::Config, String, String)> {
    let (mut table, file_prefix) = match &args.config {
        None => (serde_json::json!({}), None),
        Some(path) => read_session_file(path)?,
    };
    let obj = table
        .as_object_mut()
        .context("the [zenoh] section is a table")?;
    match args.mode {
        Some(Mode::Client) => {
            obj.insert("mode".into(), "client".into());
        }
        Some(Mode::Peer) => {
            obj.insert("mode".into(), "peer".into());
        }
        None if !listen.is_empty() => {
            obj.insert("mode".into(), "peer".into());
        }
        None => {
            obj.entry("mode").or_insert("client".into());
        }
    }
    let file_endpoints: Vec<String> = obj
        .get("connect")
        .and_then(|c| c.get("endpoints"))
        .and_then(|e| e.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|e| e.as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default();
    let endpoints = if !args.connect.is_empty() {
        args.connect.clone()
    } else if !file_endpoints.is_empty() {
        file_endpoints
    } else if !listen.is_empty() {
        Vec::new()
    } else {
        vec!["tcp/127.0.0.1:7447".to_owned()]
    };
    let connect = obj
        .entry("connect")
        .or_insert_with(|| serde_json::json!({}));
    connect
        .as_object_mut()
        .context("zenoh.connect is a table")?
        .insert("endpoints".into(), serde_json::json!(endpoints));
    // It listens only where `listen` says, nowhere by default (a peer would otherwise listen
    // on every interface), whatever the file says (a gateway's file may listen on a port of
    // its own).
    obj.insert("listen".into(), serde_json::json!({ "endpoints": listen }));
    // No multicast scouting, whatever the file says; no gossip unless the file asks for it.
    let scouting = obj
        .entry("scouting")
        .or_insert_with(|| serde_json::json!({}));
    let scouting = scouting
        .as_object_mut()
        .context("zenoh.scouting is a table")?;
    scouting.insert("multicast".into(), serde_json::json!({"enabled": false}));
    scouting
        .entry("gossip")
        .or_insert_with(|| serde_json::json!({"enabled": false}));
    let config = zenoh::Config::from_json5(&table.to_string())
        .map_err(anyhow::Error::from_boxed)
        .context("the zenoh configuration")?;
    let prefix = args.prefix.clone().or(file_prefix).unwrap_or_default();
    if !prefix.is_empty()
        && (!prefix.ends_with('/')
            || prefix.starts_with('/')
            || prefix.contains(['*', '$', '?', '#']))
    {
        anyhow::bail!(
            "--prefix {prefix:?}: must be empty or end with '/' (no leading '/', no wildcards)"
        );
    }
    Ok((config, prefix, endpoints.join(", ")))
}

/// The `[zenoh]` section (as JSON for zenoh's parser) and `output.zenoh.prefix` of a gateway
/// configuration file.
fn read_session_file(path: &Path) -> anyhow::Result<(serde_json::Value, Option<String>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut file: toml::Table =
        toml::from_str(&text).with_context(|| format!("{}: not TOML", path.display()))?;
    let zenoh = match file.remove("zenoh") {
        None => toml::Table::new(),
        Some(toml::Value::Table(t)) => t,
        Some(_) => anyhow::bail!("{}: zenoh: must be a table", path.display()),
    };
    let prefix = match file
        .get("output")
        .and_then(|o| o.get("zenoh"))
        .and_then(|z| z.get("prefix"))
    {
        None => None,
        Some(toml::Value::String(s)) => Some(s.clone()),
        Some(_) => anyhow::bail!("{}: output.zenoh.prefix: must be a string", path.display()),
    };
    let zenoh = serde_json::to_value(zenoh).context("the [zenoh] section")?;
    Ok((zenoh, prefix))
}

use gateway::dashboard::Event;

/// The dashboard's options from the arguments, every refusal said before anything opens.
fn dashboard_options(
    args: &WatchArgs,
    http: std::net::SocketAddr,
) -> Result<gateway::dashboard::Options, gateway::dashboard::AccessError> {
    use gateway::dashboard::{Token, access};
    let token = args.token_file.as_deref().map(Token::load).transpose()?;
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(c), Some(k)) => Some((c, k)),
        _ => None,
    };
    let auth = access::Auth {
        token: token.is_some(),
        client_ca: args.tls_client_ca.is_some(),
    };
    access::check_listen(http, tls.is_some(), auth)?;
    access::check_commands(args.commands, auth)?;
    let tls = tls
        .map(|(c, k)| access::tls_config(c, k, args.tls_client_ca.as_deref()))
        .transpose()?;
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "localhost".into());
    Ok(gateway::dashboard::Options {
        listen: http,
        tls,
        token,
        commands: args.commands,
        push: Duration::from_millis(args.push_ms),
        command_timeout: Duration::from_secs(20),
        name: args.name.clone().unwrap_or_else(|| format!("watch@{host}")),
    })
}

/// `gateway watch`: the session, the subscriptions feeding a [`gateway::watch::Watch`], and the
/// redraws (or the one table of `--once`).
async fn watch(args: WatchArgs) -> anyhow::Result<ExitCode> {
    use std::io::Write as _;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};
    let dashboard = match args.http {
        None => None,
        Some(addr) => match dashboard_options(&args, addr) {
            Ok(o) => Some(o),
            Err(e) => {
                eprintln!("error: {e}");
                return Ok(ExitCode::from(2));
            }
        },
    };
    let (config, prefix, endpoints) = session_setup(&args.session, &[])?;
    let mut model = gateway::watch::Watch::new(&prefix);
    let keys = model.keys().clone();
    // Live, a session that does not open yet (no router there) is retried until Ctrl-C;
    // once open, zenoh reconnects by itself.
    let session = loop {
        match zenoh::open(config.clone()).await {
            Ok(s) => break s,
            Err(e) if args.once => {
                eprintln!("no gateway seen on {endpoints}: the session did not open: {e}");
                return Ok(ExitCode::FAILURE);
            }
            Err(e) => {
                eprintln!("waiting for {endpoints}: {e}");
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = tokio::signal::ctrl_c() => return Ok(ExitCode::SUCCESS),
                }
            }
        }
    };
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Event>(16_384);
    let dropped = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    let mut subscribed = vec![
        keys.mavlink_out(),
        keys.status_any(),
        keys.can_message_any(),
    ];
    if dashboard.is_some() {
        // The crew's acknowledgements, this dashboard's and every other's.
        subscribed.push(keys.alarm_ack());
    }
    for key in subscribed {
        let tx = tx.clone();
        let dropped = dropped.clone();
        let sub = session
            .declare_subscriber(key.as_str())
            .callback(move |s| {
                let ev = Event::Sample(
                    s.key_expr().as_str().to_owned(),
                    s.payload().to_bytes().into_owned(),
                    gateway::now_ns(),
                );
                if tx.try_send(ev).is_err() {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(anyhow::Error::from_boxed)
            .with_context(|| format!("subscribing to {key}"))?;
        subscribers.push(sub);
    }
    let alive_tx = tx.clone();
    let alive_dropped = dropped.clone();
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive_any())
        .history(true)
        .callback(move |s| {
            let ev = Event::Alive(
                s.key_expr().as_str().to_owned(),
                s.kind() == zenoh::sample::SampleKind::Put,
                gateway::now_ns(),
            );
            if alive_tx.try_send(ev).is_err() {
                alive_dropped.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(anyhow::Error::from_boxed)
        .context("subscribing to the gateways' liveliness")?;
    drop(tx);

    if let Some(opts) = dashboard {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let d = match gateway::dashboard::start(
            opts,
            session.clone(),
            model,
            rx,
            gateway::Cancel(stop_rx),
        )
        .await
        {
            Ok(d) => d,
            Err(e) => {
                eprintln!("error: {e}");
                return Ok(ExitCode::from(2));
            }
        };
        let scheme = if args.tls_cert.is_some() {
            "https"
        } else {
            "http"
        };
        println!("dashboard: open {scheme}://{} in a browser", d.addr());
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .context("installing the SIGTERM handler")?;
        let mut joined = std::pin::pin!(d.join());
        let r = tokio::select! {
            _ = tokio::signal::ctrl_c() => None,
            _ = term.recv() => None,
            r = &mut joined => Some(r),
        };
        let r = match r {
            Some(r) => r,
            None => {
                let _ = stop_tx.send(true);
                joined.await
            }
        };
        drop(alive);
        drop(subscribers);
        let _ = session.close().await;
        r.context("the dashboard")?;
        return Ok(ExitCode::SUCCESS);
    }

    let interval = Duration::from_millis(args.interval_ms);
    let deadline = tokio::time::Instant::now() + Duration::from_millis(args.wait_ms);
    let mut tick = tokio::time::interval(interval);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut print_at: Option<tokio::time::Instant> = None;
    let mut code = ExitCode::SUCCESS;
    let mut stdout = std::io::stdout();
    let mut first = true;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    loop {
        tokio::select! {
            ev = rx.recv() => {
                // Bad samples are counted by the model and shown in the table.
                let _ = match ev {
                    Some(Event::Sample(key, payload, at)) => model.sample(&key, &payload, at),
                    Some(Event::Alive(key, alive, at)) => model.liveliness(&key, alive, at),
                    None => break,
                };
                continue;
            }
            _ = tick.tick() => {}
            _ = &mut ctrl_c => break,
        }
        let now = gateway::now_ns();
        let lost = dropped.load(Ordering::Relaxed);
        if args.once {
            let seen = model.seen();
            let ready = seen.boards > 0 && seen.gateway_statuses > 0;
            if ready && print_at.is_none() {
                // One more interval, so the table holds a whole moment of traffic.
                print_at = Some(tokio::time::Instant::now() + interval);
            }
            if let Some(at) = print_at
                && tokio::time::Instant::now() >= at
            {
                let mut text = model.render(now);
                if lost > 0 {
                    text.push_str(&format!(
                        "\n{lost} samples not shown (the watch fell behind)\n"
                    ));
                }
                stdout.write_all(text.as_bytes())?;
                stdout.flush()?;
                break;
            }
            if print_at.is_none() && tokio::time::Instant::now() >= deadline {
                if seen.gateway_statuses == 0 {
                    eprintln!(
                        "no gateway seen on {endpoints} within {} ms (no status on {}{})",
                        args.wait_ms,
                        keys.status_any(),
                        if seen.boards > 0 {
                            "; boards were seen"
                        } else {
                            ""
                        }
                    );
                } else {
                    eprintln!(
                        "no board seen on {endpoints} within {} ms (gateway status arrived, \
                         but no HEARTBEAT or SALVAGE_TELEMETRY on {})",
                        args.wait_ms,
                        keys.mavlink_out()
                    );
                }
                code = ExitCode::FAILURE;
                break;
            }
        } else {
            // Home, the table with each line's rest cleared, then the rest of the screen.
            let mut frame = String::from(if first { "\x1b[2J\x1b[H" } else { "\x1b[H" });
            first = false;
            for line in model.render(now).lines() {
                frame.push_str(line);
                frame.push_str("\x1b[K\n");
            }
            if lost > 0 {
                frame.push_str(&format!(
                    "{lost} samples not shown (the watch fell behind)\x1b[K\n"
                ));
            }
            frame.push_str("Ctrl-C to quit\x1b[K\n\x1b[J");
            stdout.write_all(frame.as_bytes())?;
            stdout.flush()?;
        }
    }
    drop(alive);
    drop(subscribers);
    let _ = session.close().await;
    Ok(code)
}

/// `gateway replay`: everything is checked and opened before the first message goes (bad
/// input: exit status 2, nothing played), then the recording plays to the end (or until
/// Ctrl-C or `q`) and the summary says what went where and how late.
async fn replay(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    use gateway::replay::{self, engine::Rate, term};
    let prepared = match prepare_replay(&args).await {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(ExitCode::from(2));
        }
    };
    let PreparedReplay {
        source,
        mut outputs,
        surface,
        requests,
    } = prepared;
    // The app's clock and playback state follow the status (a handle of its own: the driver
    // holds the outputs).
    let foxglove = outputs.foxglove.clone();
    let (start, end) = source.range();
    let progress = term::Progress::new((end - start) as f64 * 1e-9);
    let terminal = term::Keys::start();
    let (held_keys, keys) = match terminal {
        Some((k, rx)) => (Some(k), rx),
        None => (None, tokio::sync::mpsc::channel(1).1),
    };
    let opts = replay::Options {
        rate: if args.max {
            Rate::Max
        } else {
            Rate::times(args.rate).expect("checked in prepare_replay")
        },
        paused: args.paused,
        looping: args.looping,
        // The Foxglove app scrubs the recording after its end, as a terminal's keys do.
        stay: held_keys.is_some() || foxglove.is_some(),
    };
    let (cancel_tx, cancel_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        let _ = tokio::signal::ctrl_c().await;
        let _ = cancel_tx.send(true);
    });
    let mut sink = |s: &replay::engine::Status| {
        if let Some(z) = &surface {
            z.status(s);
        }
        if let Some(f) = &foxglove {
            f.status(s);
        }
        progress.show(s);
    };
    let done = replay::play(
        source,
        &mut outputs,
        opts,
        replay::Controls { requests, keys },
        &mut sink,
        gateway::Cancel(cancel_rx),
    )
    .await;
    if let Some(z) = &surface {
        z.finish().await;
    }
    drop(foxglove);
    outputs.close().await;
    progress.finish();
    drop(held_keys);
    let done = match done {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::FAILURE);
        }
    };
    for d in &done.damage {
        eprintln!("note: {d}");
    }
    let (p50, p99, max, n) = done.lateness;
    let ms = |ns: u64| ns as f64 * 1e-6;
    println!(
        "{} messages sent{}; lateness against the schedule over {n}: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        done.status.sent,
        if done.stopped {
            " (stopped before the end)"
        } else {
            ""
        },
        ms(p50),
        ms(p99),
        ms(max),
    );
    for (to, sent, skipped) in &done.wires {
        println!(
            "{to}: {sent} written{}",
            if *skipped > 0 {
                format!(
                    ", {skipped} skipped (CAN FD on a classic bus, not a frame, or no UDP listener)"
                )
            } else {
                String::new()
            }
        );
    }
    if let (n @ 1.., last) = &done.zenoh_errors {
        eprintln!(
            "warning: {n} Zenoh puts failed (last: {})",
            last.as_deref().unwrap_or("?")
        );
    }
    Ok(ExitCode::SUCCESS)
}

struct PreparedReplay {
    source: gateway::replay::source::Source,
    outputs: gateway::replay::Outputs,
    surface: Option<gateway::replay::zenoh::Surface>,
    requests: tokio::sync::mpsc::Receiver<gateway::replay::control::Request>,
}

/// The replay's checks and openings, in the order a mistake is cheapest to say: arguments,
/// the recording, the outputs.
async fn prepare_replay(args: &ReplayArgs) -> anyhow::Result<PreparedReplay> {
    use gateway::replay::{engine::Rate, source, wire, zenoh as rz};
    if !args.max {
        Rate::times(args.rate).map_err(|e| anyhow::anyhow!("--rate: {e}"))?;
    }
    let mut zenoh = false;
    let mut foxglove = None;
    let mut wires = Vec::new();
    for t in &args.to {
        if t == "zenoh" {
            zenoh = true;
        } else if let Some(a) = t.strip_prefix("foxglove:") {
            let addr: std::net::SocketAddr = a.parse().map_err(|_| {
                anyhow::anyhow!("--to {t}: give HOST:PORT with an IP address, e.g. 127.0.0.1:8765")
            })?;
            foxglove = Some(addr);
        } else {
            wires.push(t.parse::<wire::WireTarget>().map_err(anyhow::Error::msg)?);
        }
    }
    if args.as_live && !zenoh {
        anyhow::bail!("--as-live is for --to zenoh");
    }
    let filter = source::TopicFilter {
        topics: regex_arg("--topics", &args.topics)?,
        exclude: regex_arg("--exclude", &args.exclude)?,
    };
    let (start_arg, end_arg) = (args.start, args.end);
    let can = source::CanExclude(args.exclude_can.clone());
    let mut source = source::Source::open(&args.logs, &filter, &can, |first| {
        (
            start_arg.map(|t| t.resolve(first)),
            end_arg.map(|t| t.resolve(first)),
        )
    })?;
    // Zenoh and Foxglove carry every topic; wires alone, only their own.
    if !zenoh && foxglove.is_none() {
        let to: Vec<String> = wires.iter().map(|w| format!("--to {w}")).collect();
        source.retain_topics(|t| wires.iter().any(|w| w.wants(t)), &to.join(", "))?;
    }
    for d in source.damage() {
        eprintln!("note: {d}; the replay plays what was kept");
    }
    for n in source.notes() {
        eprintln!("note: {n}");
    }
    let (start, end) = source.range();
    let length_s = (end - start) as f64 * 1e-9;
    for w in &wires {
        let Some(cap) = w.serial_bytes_per_s() else {
            continue;
        };
        let bytes = source.bytes_of(|t| w.wants(t), |d| w.bytes_on_wire(d))? as f64;
        if bytes == 0.0 {
            anyhow::bail!("--to {w}: the recording has nothing for it in the range");
        }
        if args.max || length_s <= 0.0 {
            continue;
        }
        let need = bytes * args.rate / length_s;
        if need > cap {
            eprintln!(
                "warning: --to {w}: the recording needs {need:.0} B/s at {}x and the link carries \
                 {cap:.0} B/s: the replay will fall behind its schedule (nothing is lost); up to \
                 {:.2}x keeps up",
                args.rate,
                cap * length_s / bytes
            );
        }
    }
    let mut outputs = gateway::replay::Outputs::default();
    for w in &wires {
        outputs
            .wires
            .push(wire::Wire::open(w).await.map_err(anyhow::Error::msg)?);
    }
    let (tx, requests) = tokio::sync::mpsc::channel(16);
    let name = gateway::keys::chunk(&match &args.name {
        Some(n) => n.clone(),
        None => args.logs[0]
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "replay".into()),
    });
    if let Some(addr) = foxglove {
        let f = gateway::replay::foxglove::FoxgloveOut::start(
            addr,
            &name,
            (start, end),
            &source.channels(),
            tx.clone(),
        )
        .await?;
        eprintln!(
            "Foxglove: open a connection to ws://{}:{} in the app",
            addr.ip(),
            f.port()
        );
        outputs.foxglove = Some(f);
    }
    let mut surface = None;
    if zenoh {
        let (config, prefix, endpoints) = session_setup(&args.session, &args.listen)?;
        let session = zenoh::open(config)
            .await
            .map_err(anyhow::Error::from_boxed)
            .with_context(|| {
                format!(
                    "--to zenoh: opening the session (connect: {endpoints}; listen: {})",
                    args.listen.join(", ")
                )
            })?;
        let keys = gateway::keys::Keys::new(&prefix);
        let data_keys = if args.as_live {
            let live = rz::live_gateways(&session, &keys)
                .await
                .map_err(anyhow::Error::msg)?;
            if !live.is_empty() {
                anyhow::bail!(
                    "--as-live: live gateway {} is on these keys; a replay must not be taken \
                     for it (leave out --as-live, or use another --prefix)",
                    live.join(", ")
                );
            }
            keys.clone()
        } else {
            keys.replayed()
        };
        surface = Some(
            rz::Surface::declare(&session, &keys, &name, start, tx)
                .await
                .map_err(anyhow::Error::msg)?,
        );
        outputs.zenoh = Some(rz::ZenohOut::new(session, data_keys));
    }
    Ok(PreparedReplay {
        source,
        outputs,
        surface,
        requests,
    })
}
