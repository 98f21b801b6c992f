//! `gateway run --config FILE` bridges the board's traffic to Zenoh and MCAP until SIGINT or
//! SIGTERM; `gateway recover BROKEN.mcap OUT.mcap` rebuilds a complete log from a damaged one;
//! `gateway check --config FILE` validates a configuration.

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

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
    /// Rebuilds a complete MCAP file from a truncated or damaged one.
    Recover {
        /// The damaged log.
        input: PathBuf,
        /// Where to write the rebuilt log.
        output: PathBuf,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { config } => {
            gateway::config::Config::load(&config)?;
            println!("{}: ok", config.display());
            Ok(())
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
            Ok(())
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
                anyhow::Ok(())
            })
        }
    }
}
