//! `bench`: runs scenarios of the salvage bench and reports on them.
//!
//! Exit codes: 0 when every run passes MODEL.md section 7, 1 when one fails, 2 for bad input
//! (an unreadable or invalid scenario file, an unreadable log) or a failure to write the output.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use bench::judge::Summary;
use bench::record::McapSink;
use bench::report::{self, RunTrace};
use bench::sim::{self, RunOptions};
use bench::sink::Sink;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use plant_sim::{ScenarioFile, Truth};

mod run;

/// The paper's case 1 at its three depths: the built-in default of `bench sim`.
const DEFAULT_SCENARIOS: [(&str, &str); 3] = [
    (
        "case1-30.toml",
        include_str!("../../scenarios/case1-30.toml"),
    ),
    (
        "case1-40.toml",
        include_str!("../../scenarios/case1-40.toml"),
    ),
    (
        "case1-50.toml",
        include_str!("../../scenarios/case1-50.toml"),
    ),
];

#[derive(Parser)]
#[command(
    name = "bench",
    version,
    about = "Salvage lift-bag HIL bench: scenarios, judge and reports"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run scenarios in process (plant, sensors and the reference controller), judge them, log
    /// them to MCAP and write the report. With no scenario, the paper's case 1 at 30, 40 and 50 m.
    Sim {
        /// Scenario files (TOML).
        scenarios: Vec<PathBuf>,
        /// Output folder for the MCAP logs and the report [default: logs/sim-<UTC time>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override every scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Ground-truth recording rate, Hz.
        #[arg(long, default_value_t = 20.0)]
        truth_rate: f64,
    },
    /// The paper's figures 4 to 8 and the summary tables from run logs, as SVG files and one
    /// HTML page.
    Report {
        /// MCAP logs written by `bench sim`.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Output folder [default: the first log's folder].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The post-mortem of a field log: a gateway MCAP recording (files or folders), a bench
    /// recording, or a .tlog with an optional candump log. Prints the summary, the verdict from
    /// the measured signals, the timeline and the anomalies, and writes one HTML page with the
    /// figures; re-simulates the plant under the recorded valve commands.
    Postmortem {
        /// The log(s): MCAP files and folders (one recording), or a .tlog and/or a candump log.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// The parameters of the vessel (and its commanded depth) [default: a bench
        /// recording's own scenario, else MODEL.md's defaults].
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Output folder [default: postmortem-<first log's name> beside it].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also fit drag, displacement, pitch damping and the release to the log (seconds to
        /// tens of seconds) and write the field case as `fitted.toml` for `bench sim`.
        #[arg(long)]
        identify: bool,
    },
    // -- bench controller (the virtual controller board) --
    /// The virtual controller board: the scenario's controller in its own process, sensors in
    /// and valve commands out over CAN, backup sensors over NMEA, MAVLink to the surface.
    Controller(bench::board::driver::ControllerArgs),
    // -- bench run (hardware in the loop) --
    /// One hardware-in-the-loop run: the plant (`plant-sim`) and the controller board as separate
    /// processes over CAN and serial; judged as `bench sim` judges, one MCAP log plus the report.
    /// With no hardware flags: a virtual CAN bus on loopback, ptys, and the virtual board
    /// (`bench controller`). With --can (and --mavlink, --nmea): the board is the device under
    /// test and no virtual controller starts. With --gateway: the telemetry gateway as on the
    /// boat, on the board's radio and bus, to Zenoh and MCAP.
    Run(RunArgs),
    // -- bench sweep (Monte Carlo) --
    /// A Monte Carlo sweep: N in-process runs of a base scenario with dispersed parameters (a
    /// sweep file), on all cores; the pass rate with its 95 % Wilson interval, failures by
    /// criterion, histograms, what drives failure, the worst runs as scenario files. Resumes
    /// into the same --out; `bench sweep merge DIR...` joins shards.
    Sweep(SweepArgs),
}

// -- bench sweep (Monte Carlo) --
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct SweepArgs {
    #[command(subcommand)]
    merge: Option<SweepCommand>,
    /// The sweep file (TOML): a base scenario and the dispersions.
    #[arg(required = true)]
    sweep: Option<PathBuf>,
    /// Number of runs [default: the file's `runs`].
    #[arg(long)]
    runs: Option<usize>,
    /// Worker threads [default: every core].
    #[arg(long)]
    jobs: Option<usize>,
    /// The sweep's seed [default: the file's `seed`].
    #[arg(long)]
    seed: Option<u64>,
    /// Run one slice, I/N (I from 0 to N-1): the runs whose index modulo N is I.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Output folder [default: logs/sweep-<UTC time>]; a rerun into it resumes.
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Combines the output folders of a sweep's shards into one report.
    Merge {
        /// The shards' output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder [default: logs/sweep-merge-<UTC time>].
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

// -- bench run (hardware in the loop) --
#[derive(clap::Args)]
struct RunArgs {
    /// Scenario file (TOML) [default: case1-30].
    scenario: Option<PathBuf>,
    /// Output folder for the MCAP log and the report [default: logs/run-<UTC time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Lockstep: the plant steps alone to the next instant something must cross the bus (a
    /// reading, its heartbeat, the board's next tick, a fault's edge) and waits for the board's
    /// command there (the default with the virtual board).
    #[arg(long, conflicts_with = "realtime")]
    lockstep: bool,
    /// Lockstep with a round trip after every plant step (the same trajectory, for comparison).
    #[arg(long, conflicts_with = "realtime")]
    per_step: bool,
    /// Real time: the plant steps at 1 kHz on the wall clock (the default with a real board).
    #[arg(long)]
    realtime: bool,
    /// The real board's CAN interface, e.g. socketcan:can0 (no virtual board is started).
    #[arg(long)]
    can: Option<String>,
    /// The real board's telemetry serial port, PATH[@BAUD] (57600 by default).
    #[arg(long, requires = "can")]
    mavlink: Option<String>,
    /// The serial port of the backup sensors wired to the real board, PATH[@BAUD] (38400).
    #[arg(long, requires = "can")]
    nmea: Option<String>,
    /// Also start the telemetry gateway (the `gateway` binary, found next to the bench) as on the
    /// boat: it owns the surface end of the board's radio (the MAVLink line), joins the CAN bus,
    /// publishes on Zenoh and records MCAP under OUT/gateway; the bench, as the ground station
    /// behind the gateway's UDP forward endpoint, gets the board's MAVLink through it. Its
    /// configuration is kept in OUT/gateway.toml, its output in OUT/gateway.log.
    #[arg(long)]
    gateway: bool,
    /// With --gateway: the Zenoh endpoint the gateway listens on (peer mode, scouting off)
    /// [default: tcp/127.0.0.1:7447].
    #[arg(long, requires = "gateway", value_name = "ENDPOINT")]
    zenoh_listen: Option<String>,
    /// Ground-truth recording rate, Hz.
    #[arg(long, default_value_t = 20.0)]
    truth_rate: f64,
    /// Lockstep: wall-clock wait for one step's command before the plant goes on, ms.
    #[arg(long, default_value_t = 1000)]
    answer_timeout_ms: u64,
}

/// A failure that is the user's input, not the run's verdict.
struct BadInput(anyhow::Error);

impl<E: Into<anyhow::Error>> From<E> for BadInput {
    fn from(e: E) -> Self {
        BadInput(e.into())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim {
            scenarios,
            out,
            seed,
            truth_rate,
        } => sim_cmd(&scenarios, out, seed, truth_rate),
        Command::Report { logs, out } => report_cmd(&logs, out),
        Command::Postmortem {
            logs,
            scenario,
            out,
            identify,
        } => postmortem_cmd(&logs, scenario, out, identify),
        Command::Controller(args) => bench::board::driver::main(args).map_err(BadInput),
        Command::Run(args) => run_cmd(args),
        Command::Sweep(args) => sweep_cmd(args),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(BadInput(e)) => {
            eprintln!("error: {}", chain(&e));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes on one line, leaving out a cause whose text the message before it
/// already carries (the typed errors of the libraries print their source themselves).
fn chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

/// A file name from a scenario name: path separators and anything unusual become `_`, so a
/// name never writes outside the output folder.
fn file_stem(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_start_matches('.');
    if s.is_empty() {
        "run".into()
    } else {
        s.to_string()
    }
}

/// Keeps the truth for the report and writes everything to MCAP.
struct RunSink {
    mcap: McapSink,
    truth: Vec<Truth>,
}

impl Sink for RunSink {
    fn truth(&mut self, t: &Truth) {
        self.truth.push(*t);
        self.mcap.truth(t);
    }
    fn reading(&mut self, at: protocols::time::SimTime, r: &protocols::sensor::Reading) {
        self.mcap.reading(at, r);
    }
    fn control(&mut self, c: &bench::controller::ControlOutput) {
        self.mcap.control(c);
    }
    fn plant_event(&mut self, e: &plant_sim::Event) {
        self.mcap.plant_event(e);
    }
    fn controller_event(
        &mut self,
        t: protocols::time::SimTime,
        e: &bench::controller::ControllerEvent,
    ) {
        self.mcap.controller_event(t, e);
    }
}

fn load_scenarios(paths: &[PathBuf]) -> Result<Vec<ScenarioFile>, BadInput> {
    if paths.is_empty() {
        return DEFAULT_SCENARIOS
            .iter()
            .map(|(name, text)| {
                bench::scenario::parse(text, Path::new(name)).map_err(BadInput::from)
            })
            .collect();
    }
    paths
        .iter()
        .map(|p| bench::scenario::load(p).map_err(BadInput::from))
        .collect()
}

fn default_out(kind: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    PathBuf::from("logs").join(format!("{kind}-{}", stamp.replace(':', "-")))
}

fn sim_cmd(
    paths: &[PathBuf],
    out: Option<PathBuf>,
    seed: Option<u64>,
    truth_rate: f64,
) -> Result<bool, BadInput> {
    if !(truth_rate.is_finite() && truth_rate > 0.0 && truth_rate <= 1000.0) {
        return Err(anyhow::anyhow!(
            "--truth-rate must be between 0 and 1000 Hz (got {truth_rate})"
        )
        .into());
    }
    let mut files = load_scenarios(paths)?;
    if let Some(seed) = seed {
        for f in &mut files {
            f.scenario.seed = seed;
        }
    }
    let dir = out.unwrap_or_else(|| default_out("sim"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let opts = RunOptions { truth_rate };

    let mut summaries: Vec<Summary> = Vec::new();
    let mut traces = Vec::new();
    let mut used = std::collections::HashSet::new();
    for file in &files {
        let name = &file.scenario.name;
        let stem = file_stem(name);
        let mut unique = stem.clone();
        let mut k = 2;
        while !used.insert(unique.clone()) {
            unique = format!("{stem}-{k}");
            k += 1;
        }
        let log_path = dir.join(format!("{unique}.mcap"));
        let mcap = McapSink::create(&log_path, file)?;
        let mut sink = RunSink {
            mcap,
            truth: Vec::new(),
        };
        let bar = ProgressBar::new(file.scenario.duration.ceil() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{msg:>10} [{bar:40}] {pos}/{len} s simulated ({elapsed})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_message(name.clone());
        let summary = sim::run(file, &opts, &mut sink, |t| bar.set_position(t as u64));
        bar.finish_and_clear();
        let RunSink { mcap, truth } = sink;
        mcap.finish(&summary)
            .with_context(|| format!("writing {}", log_path.display()))?;
        eprintln!(
            "{name}: {} -> {}",
            if summary.pass { "PASS" } else { "FAIL" },
            log_path.display()
        );
        traces.push(RunTrace::from_truth(name, &truth, Some(summary.clone())));
        summaries.push(summary);
    }
    println!("{}", report::summary_text(&summaries));
    let page = report::write_report(&dir, &traces)?;
    println!("report: {}", page.display());
    Ok(summaries.iter().all(|s| s.pass))
}

fn report_cmd(logs: &[PathBuf], out: Option<PathBuf>) -> Result<bool, BadInput> {
    let traces = logs
        .iter()
        .map(|p| RunTrace::from_log(p))
        .collect::<Result<Vec<_>, _>>()?;
    let dir = out
        .or_else(|| {
            logs.first()
                .and_then(|p| p.parent())
                .map(|p| p.join("report"))
        })
        .unwrap_or_else(|| PathBuf::from("report"));
    let summaries: Vec<Summary> = traces.iter().filter_map(|t| t.summary.clone()).collect();
    if !summaries.is_empty() {
        println!("{}", report::summary_text(&summaries));
    }
    let page = report::write_report(&dir, &traces)?;
    println!("report: {}", page.display());
    Ok(true)
}

// -- bench sweep (Monte Carlo) --
fn sweep_cmd(a: SweepArgs) -> Result<bool, BadInput> {
    use bench::sweep;
    if let Some(SweepCommand::Merge { dirs, out }) = a.merge {
        let out = out.unwrap_or_else(|| default_out("sweep-merge"));
        let done = sweep::merge(&dirs, &out)?;
        print!("{}", done.report.text(&done.records));
        println!("report: {}", done.page.display());
        return Ok(true);
    }
    let path = a.sweep.expect("clap requires the sweep file");
    let shard = match &a.shard {
        Some(s) => sweep::Shard::parse(s)?,
        None => sweep::Shard::ALL,
    };
    let jobs = match a.jobs {
        Some(0) => return Err(anyhow::anyhow!("--jobs must be at least 1").into()),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let out = a.out.unwrap_or_else(|| default_out("sweep"));
    let prepared = sweep::prepare(&path, a.runs, a.seed, shard, &out)?;
    eprintln!(
        "sweep {}: {} runs{}, {} done already, {} to run on {jobs} threads -> {}",
        prepared.plan.name,
        prepared.in_shard,
        if shard == sweep::Shard::ALL {
            String::new()
        } else {
            format!(
                " in shard {}/{} (of {})",
                shard.index, shard.count, prepared.plan.runs
            )
        },
        prepared.done,
        prepared.todo.len(),
        out.display()
    );
    let bar = ProgressBar::new(prepared.todo.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs ({elapsed}, eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let (mut finished, mut passed) = (0usize, 0usize);
    bar.set_message("passed 0 of 0");
    let started = std::time::Instant::now();
    prepared.run(jobs, |r| {
        finished += 1;
        passed += usize::from(r.summary.pass);
        bar.set_message(format!("passed {passed} of {finished}"));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    if finished > 0 {
        eprintln!(
            "ran {finished} runs in {wall:.1} s ({:.1} runs/s on {jobs} threads)",
            finished as f64 / wall
        );
    }
    let done = prepared.report()?;
    print!("{}", done.report.text(&done.records));
    println!("report: {}", done.page.display());
    Ok(true)
}

fn postmortem_cmd(
    logs: &[PathBuf],
    scenario: Option<PathBuf>,
    out: Option<PathBuf>,
    identify: bool,
) -> Result<bool, BadInput> {
    let file = scenario.as_deref().map(bench::scenario::load).transpose()?;
    let started = std::time::Instant::now();
    let mut pm = bench::postmortem::analyse(logs, file.as_ref())?;
    if identify {
        pm.identify();
    }
    print!("{}", bench::postmortem::page::text(&pm));
    let dir = out.unwrap_or_else(|| {
        let first = &logs[0];
        let stem = first
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "log".into());
        first
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(format!("postmortem-{}", file_stem(&stem)))
    });
    let page = bench::postmortem::page::write(&pm, &dir)?;
    if let Some(path) = bench::postmortem::page::write_fitted(&pm, &dir)? {
        println!("fitted scenario: {} (bench sim runs it)", path.display());
    }
    println!(
        "page: {} ({:.2} s)",
        page.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(true)
}

// -- bench run (hardware in the loop) --
fn run_cmd(a: RunArgs) -> Result<bool, BadInput> {
    if a.gateway
        && let Some(can) = &a.can
        && can.starts_with("slcan:")
    {
        return Err(anyhow::anyhow!(
            "--gateway with --can {can}: an slcan adapter is one serial port, which the bench and the gateway cannot both hold; give the board's bus as socketcan: or socketcand:"
        )
        .into());
    }
    if !(a.truth_rate.is_finite() && a.truth_rate > 0.0 && a.truth_rate <= 1000.0) {
        return Err(anyhow::anyhow!(
            "--truth-rate must be between 0 and 1000 Hz (got {})",
            a.truth_rate
        )
        .into());
    }
    let (path, mut file) = match &a.scenario {
        Some(p) => (p.clone(), bench::scenario::load(p)?),
        None => {
            let p = PathBuf::from("scenarios/case1-30.toml");
            let f = bench::scenario::load(&p)
                .context("the default scenario (run from the repository)")?;
            (p, f)
        }
    };
    if let Some(seed) = a.seed {
        file.scenario.seed = seed;
    }
    let hardware = a.can.clone().map(|can| run::Hardware {
        can,
        mavlink: a.mavlink.clone(),
        nmea: a.nmea.clone(),
    });
    let mode = if a.realtime || (hardware.is_some() && !a.lockstep) {
        bench::board::Timing::Realtime
    } else {
        bench::board::Timing::Lockstep
    };
    let gateway_exe = if a.gateway {
        Some(run::sibling_exe("gateway")?)
    } else {
        None
    };
    let dir = a.out.unwrap_or_else(|| default_out("run"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let setup = run::Setup {
        scenario_path: path,
        file,
        mode,
        hardware,
        plant_exe: run::sibling_exe("plant-sim")?,
        bench_exe: std::env::current_exe().context("locating the bench executable")?,
        truth_rate: a.truth_rate,
        answer_timeout_ms: a.answer_timeout_ms,
        per_step: a.per_step,
        gateway: gateway_exe.map(|exe| run::gateway::GatewaySetup {
            exe,
            zenoh_listen: a
                .zenoh_listen
                .unwrap_or_else(|| "tcp/127.0.0.1:7447".into()),
            dir: dir.clone(),
        }),
    };
    let name = setup.file.scenario.name.clone();
    let log_path = dir.join(format!("{}.mcap", file_stem(&name)));
    let mut mcap = McapSink::create(&log_path, &setup.file)?;
    // One thread: the hub's sessions, the bench's bus member and the truth link hand frames to
    // each other without waking other threads (a futex per frame cost more than the work).
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let outcome = rt.block_on(run::run(&setup, &mut mcap))?;
    mcap.finish(&outcome.summary)
        .with_context(|| format!("writing {}", log_path.display()))?;
    let summary = &outcome.summary;
    eprintln!(
        "{name}: {} -> {}",
        if summary.pass { "PASS" } else { "FAIL" },
        log_path.display()
    );
    println!("{}", report::summary_text(std::slice::from_ref(summary)));
    println!("{}", run::timing_text(&outcome));
    if let Some(text) = run::gateway_text(&outcome) {
        println!("{text}");
    }
    for f in &summary.faults {
        println!("fault {}", f.line());
    }
    if let Some(e) = &setup.file.expect {
        let mut missed = bench::judge::check_expectations(summary, e);
        missed.extend(bench::judge::check_hil_expectations(
            e,
            &outcome.observations(&setup.file),
        ));
        if missed.is_empty() {
            println!("expected outcome met: {}", e.outcome);
        } else {
            println!("expected outcome NOT met: {}", e.outcome);
            for m in &missed {
                println!("  {m}");
            }
        }
    }
    let trace = RunTrace::from_truth(&name, &outcome.truth, Some(summary.clone()));
    let page = report::write_report(&dir, &[trace])?;
    println!("report: {}", page.display());
    Ok(summary.pass)
}
