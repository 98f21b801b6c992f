//! The processes of a run: finding the sibling executables, starting them, waiting on them.

use std::path::{Path, PathBuf};
use std::process::Stdio;

use anyhow::{Context, bail};
use tokio::process::{Child, Command};

use super::gateway;

/// The sibling executable `name` next to this one (cargo puts every binary of a workspace in
/// one folder).
pub fn sibling_exe(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the bench executable")?;
    let dir = me.parent().context("the bench executable has no folder")?;
    // Test and bench binaries live one level down, in deps/.
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!(
        "{name} not found next to {}: build it (cargo build --release -p {name})",
        me.display()
    )
}

/// Kernel vcan where there is one, else `None` (then the userspace hub serves).
pub(super) fn kernel_vcan() -> Option<String> {
    transport::SocketCanBus::open("vcan0")
        .ok()
        .map(|_| "socketcan:vcan0".to_string())
}

pub(super) fn spawn(exe: &Path, args: &[String], what: &str) -> anyhow::Result<Child> {
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .with_context(|| format!("starting {what} ({})", exe.display()))
}

pub(super) async fn wait_child(c: &mut Option<Child>) -> std::io::Result<std::process::ExitStatus> {
    match c {
        Some(c) => c.wait().await,
        None => std::future::pending().await,
    }
}

pub(super) async fn wait_gateway(
    g: &mut Option<gateway::Gateway>,
) -> std::io::Result<std::process::ExitStatus> {
    match g {
        Some(g) => g.exited().await,
        None => std::future::pending().await,
    }
}
