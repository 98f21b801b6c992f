//! `vcan-hub`: a virtual CAN bus on loopback TCP, for machines without `vcan`.
//!
//! ```text
//! vcan-hub --listen 127.0.0.1:29536 --bus vcan0
//! vcan-hub --bus vcan0 --slcan-pty /tmp/vcan0-slcan     # also an emulated CANable on a pty
//! ```
//!
//! Members join with socketcand raw mode: python-can `interface="socketcand", host="127.0.0.1",
//! port=29536, channel="vcan0"`, or our `socketcand:127.0.0.1:29536/vcan0` address. A program
//! that speaks slcan opens the `--slcan-pty` path as its serial port.

use anyhow::{Context, bail};
use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;
use transport::{Pty, SlcanAdapter, VirtualBus, VirtualBusConfig, bridge};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "A virtual CAN bus hub speaking socketcand raw mode on loopback TCP"
)]
struct Args {
    /// Address to listen on. Keep it on loopback.
    #[arg(long, default_value = "127.0.0.1:29536")]
    listen: String,
    /// Bus name to serve; repeat for several. Without any, every name is served.
    #[arg(long = "bus")]
    buses: Vec<String>,
    /// Frames queued per member before that member drops.
    #[arg(long, default_value_t = transport::hub::DEFAULT_QUEUE_DEPTH)]
    queue: usize,
    /// Give TCP members their own frames back.
    #[arg(long)]
    loopback: bool,
    /// Also put an emulated slcan adapter (CANable) on a pty, linked at this path, on the
    /// first bus.
    #[arg(long)]
    slcan_pty: Option<PathBuf>,
    /// Print the counters every this many seconds (0: only on exit).
    #[arg(long, default_value_t = 0)]
    stats_every: u64,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.queue == 0 {
        bail!("--queue must be at least 1");
    }
    let config = VirtualBusConfig {
        buses: args.buses.clone(),
        queue_depth: args.queue,
        loopback: args.loopback,
    };
    let hub = VirtualBus::start_with(&args.listen, config)
        .await
        .with_context(|| format!("starting the hub on {}", args.listen))?;
    let buses = if args.buses.is_empty() {
        "any bus".to_owned()
    } else {
        args.buses.join(", ")
    };
    println!("vcan-hub listening on {} for {buses}", hub.addr());

    if let Some(link) = &args.slcan_pty {
        let bus = args
            .buses
            .first()
            .cloned()
            .unwrap_or_else(|| "vcan0".into());
        let member = hub.join(&bus, false)?;
        let link = link.clone();
        println!("slcan adapter for {bus} on {}", link.display());
        tokio::spawn(async move {
            // Each pty lives until its far end fails; then a fresh one takes the same name.
            loop {
                let pty = match Pty::open_linked(&link) {
                    Ok(p) => p,
                    Err(e) => {
                        eprintln!("slcan pty: {e}");
                        return;
                    }
                };
                let adapter = SlcanAdapter::new(pty, &link.to_string_lossy());
                let e = bridge(&adapter, &member).await;
                eprintln!("slcan pty: {e}; reopening");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        });
    }

    let print = |hub: &VirtualBus| {
        let s = hub.stats();
        println!(
            "members {} frames {} delivered {} dropped {} unsupported {} rejected {}",
            s.members, s.frames, s.delivered, s.dropped, s.unsupported, s.rejected
        );
    };
    if args.stats_every > 0 {
        let mut tick = tokio::time::interval(Duration::from_secs(args.stats_every));
        tick.tick().await;
        loop {
            tokio::select! {
                _ = tick.tick() => print(&hub),
                r = tokio::signal::ctrl_c() => { r?; break; }
            }
        }
    } else {
        tokio::signal::ctrl_c().await?;
    }
    print(&hub);
    Ok(())
}
