//! The gateway's integration tests, one binary (`tests/it`): its CLI, commands, log
//! conversion, `replay`, the Foxglove output and `watch`.

mod cli;
mod command;
mod convert;
mod foxglove;
mod replay;
mod watch;
mod watch_e2e;

/// A Zenoh peer of the test's own listening on `tcp/127.0.0.1:port`, no scouting: what the
/// processes under test connect to.
pub(crate) async fn listening_session(port: u16) -> zenoh::Session {
    let cfg = test_support::zenoh_listening_peer(port);
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}
