//! `slk-train`: the paper's experiment end to end (docs/link.md, §4–§6).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use clap::Parser;
use slk_train::config::{Config, DEFAULT_TOML};
use slk_train::experiment::{Experiment, Progress};
use slk_train::output::{finish_run, utc_timestamp};
use slk_train::train::{DskConfig, LskConfig};

/// Trains and evaluates the semantic logical Koopman autoencoder of the paper against its
/// baselines and the persistence and DMDc floors, on five cart-pole systems over lossy
/// wireless links, and closes the loop with three controllers.
///
/// With no arguments it runs the embedded default: systems 1–5, d ∈ {2, 4}, SNR ∈ {5, 15} dB,
/// 5 seeds, L5 weights 0 and 10, every method (a few minutes on two cores). The run folder
/// gets report.md, report.json, plots/*.png, episodes.mcap (Foxglove opens it), the trained
/// .slk models, config.toml and one file per finished unit under units/.
#[derive(Parser, Debug)]
#[command(name = "slk-train", version, about, long_about, args_conflicts_with_subcommands = true)]
struct Cli {
    /// A step other than the experiment (the default when none is given).
    #[command(subcommand)]
    command: Option<Command>,
    /// TOML config; fields left out keep their defaults (see --print-config).
    #[arg(long, value_name = "FILE", conflicts_with = "quick")]
    config: Option<PathBuf>,
    /// Small run: one seed, d = 2, 15 dB, 40 trajectories, 4 episodes (under a minute).
    #[arg(long)]
    quick: bool,
    /// Run folder (default runs/<UTC date-time>). Must not exist unless --resume.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Finish the run in --out DIR: units already on disk are kept, the rest computed, the
    /// report rewritten. The config is the one saved in DIR.
    #[arg(long, requires = "out", conflicts_with_all = ["config", "quick", "preset", "seeds", "d", "snr", "goal", "mcap"])]
    resume: bool,
    /// Training preset: `converged` (default) or `paper` (50 epochs, patience 10, constant
    /// learning rate); with --config, the file's own `preset` is used instead.
    #[arg(long, value_name = "NAME", conflicts_with = "config")]
    preset: Option<String>,
    /// Seeds, comma-separated (overrides the config).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    seeds: Option<Vec<u64>>,
    /// Latent dimensions, comma-separated (overrides the config).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    d: Option<Vec<usize>>,
    /// Mean SNRs in dB, comma-separated (overrides the config).
    #[arg(long, value_delimiter = ',', value_name = "LIST", allow_negative_numbers = true)]
    snr: Option<Vec<f64>>,
    /// L5 weights, comma-separated (overrides the config).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    goal: Option<Vec<f64>>,
    /// Worker threads (0: one per core).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Closed-loop episodes as MCAP: `first` (the first unit's, default), `all` (one file per
    /// unit under mcap/) or `none` (overrides the config).
    #[arg(long, value_name = "WHICH")]
    mcap: Option<String>,
    /// Print the default config with every field documented, and exit.
    #[arg(long)]
    print_config: bool,
    /// No progress bar on stderr.
    #[arg(long)]
    quiet: bool,
}

/// Steps other than the experiment.
#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Re-renders report.md, report.json, the plots and the MCAP logs of the finished run in
    /// DIR from its config.toml and units/, computing nothing (the same bytes as the run's own).
    Report {
        /// The run folder.
        dir: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(Command::Report { dir }) = &cli.command {
        return match report(dir) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("slk-train: error: {e}");
                ExitCode::from(2)
            }
        };
    }
    if cli.print_config {
        print!("{DEFAULT_TOML}");
        return ExitCode::SUCCESS;
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("slk-train: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn report(dir: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let exp = Experiment::open(dir)?;
    let results = exp.load_units()?;
    finish_run(&exp, &results)?;
    eprintln!("slk-train: report of {} units rewritten in {}", results.len(), dir.display());
    Ok(())
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    let out = cli.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(utc_timestamp()));
    let config = if cli.resume {
        let p = out.join("config.toml");
        Config::from_toml(&slk_train::output::read_text(&p)?, &p.display().to_string())?
    } else {
        let mut c = match (&cli.config, cli.quick) {
            (Some(p), _) => Config::load(p)?,
            (None, true) => Config::quick(),
            (None, false) => Config::default(),
        };
        if let Some(name) = &cli.preset {
            let text = format!("preset = {name:?}");
            let preset = Config::from_toml(&text, "--preset")?.preset;
            let base = Config::preset(preset);
            (c.preset, c.dsk, c.lsk) = (preset, DskConfig { ..base.dsk }, LskConfig { ..base.lsk });
            if cli.quick {
                (c.dsk.max_epochs, c.lsk.max_epochs) =
                    (Config::quick().dsk.max_epochs, Config::quick().lsk.max_epochs);
            }
        }
        if let Some(v) = cli.seeds {
            c.seeds = v;
        }
        if let Some(v) = cli.d {
            c.latent_dims = v;
        }
        if let Some(v) = cli.snr {
            c.snr_db = v;
        }
        if let Some(v) = cli.goal {
            c.goal_weights = v;
        }
        c
    };
    let mut config = config;
    if let Some(t) = cli.threads {
        config.threads = t;
    }
    if let Some(m) = &cli.mcap {
        config.mcap = Config::from_toml(&format!("mcap = {m:?}"), "--mcap")?.mcap;
    }
    let exp = Experiment::create(config, &out, cli.resume)?;
    eprintln!("slk-train: run folder {}", out.display());
    let start = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let last = Mutex::new(());
    let progress = |p: &Progress| {
        if cli.quiet {
            return;
        }
        let _guard = last.lock();
        let width = 30;
        let filled = width * p.done / p.total.max(1);
        let elapsed = start.elapsed().as_secs_f64();
        let eta = if p.done > 0 { elapsed / p.done as f64 * (p.total - p.done) as f64 } else { 0.0 };
        let line = format!(
            "[{}{}] {}/{} units  {} {}  elapsed {:.0} s, about {:.0} s to go",
            "#".repeat(filled),
            "-".repeat(width - filled),
            p.done,
            p.total,
            p.unit.name(),
            if p.resumed { "(from disk)" } else { "done" },
            elapsed,
            eta
        );
        let mut err = std::io::stderr().lock();
        let _ = if tty { write!(err, "\r{line}\x1b[K") } else { writeln!(err, "{line}") };
        let _ = err.flush();
    };
    let results = exp.run(&progress)?;
    if tty && !cli.quiet {
        eprintln!();
    }
    let report = finish_run(&exp, &results)?;
    eprintln!(
        "slk-train: {} units in {:.1} s; report in {}",
        results.len(),
        start.elapsed().as_secs_f64(),
        out.join("report.md").display()
    );
    for h in &report.headline {
        let ours = h.ours.map_or("undefined".into(), |v| format!("{v:.2} %"));
        println!(
            "{} vs {}: {ours}{}",
            h.quantity,
            h.baseline.name(),
            h.paper.map_or(String::new(), |p| format!(" (paper {p:.2} %)"))
        );
    }
    Ok(())
}
