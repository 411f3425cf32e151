//! `slk-train`: the paper's experiment end to end (docs/link.md, §4–§6).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use clap::Parser;
use slk_model::train::{DskConfig, LskConfig};
use slk_train::config::{Config, DEFAULT_TOML, McapEpisodes, Preset};
use slk_train::experiment::{Experiment, Progress, StepSettings, adapt, evaluate, fit, plant_of};
use slk_train::output::write_atomic;
use slk_train::output::{finish_run, utc_timestamp};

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
    #[arg(long, requires = "out", conflicts_with_all = ["config", "quick", "preset", "seeds", "d", "snr", "goal", "mcap", "efficiency"])]
    resume: bool,
    /// Training preset: `converged` (default), `plateau` (the earlier default, 2.5 times the
    /// training time) or `paper` (50 epochs, patience 10, constant learning rate); with --config,
    /// the file's own `preset` is used instead.
    #[arg(long, value_name = "NAME", value_enum, conflicts_with = "config")]
    preset: Option<Preset>,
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
    #[arg(long, value_name = "WHICH", value_enum)]
    mcap: Option<McapEpisodes>,
    /// Also compute the data-efficiency curves (1, 2 and 4 trajectories, then 5, 10, 20 and
    /// 50 % of the target's data, unless the config lists its own sizes).
    #[arg(long)]
    efficiency: bool,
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
    /// Phase 1 on one plant (a paper id or a plant TOML file): writes its `.slk`.
    Fit {
        #[command(flatten)]
        step: StepArgs,
        /// Latent dimension d.
        #[arg(long, default_value_t = 4)]
        d: usize,
        /// The model file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Phase 2: adapts a phase-1 `.slk` to a plant with a tenth of its data; writes its `.slk`.
    Adapt {
        #[command(flatten)]
        step: StepArgs,
        /// The phase-1 model.
        #[arg(long, value_name = "FILE")]
        from: PathBuf,
        /// The model file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Writes a `.slk` model as safetensors (tensor names and layouts in docs/format.md).
    Export {
        /// The model.
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// The safetensors file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Reads safetensors written by `export` (or by hand with its names) back into a `.slk`.
    Import {
        /// The safetensors file.
        #[arg(long, value_name = "FILE")]
        from: PathBuf,
        /// The model file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// The fleet on one shared cell: the config's `[fleet]` (docs/fleet.md); writes
    /// fleet.json, report.md, plots/capacity.png and timings.json into OUT.
    Fleet {
        /// TOML config (its `[fleet]` section and the training settings; default the embedded one).
        #[arg(long, value_name = "FILE", conflicts_with = "quick")]
        config: Option<PathBuf>,
        /// Small run: sizes 4 and 8, one seed, quick training (about a minute).
        #[arg(long)]
        quick: bool,
        /// Worker threads (0: one per core).
        #[arg(long, value_name = "N", default_value_t = 0)]
        threads: usize,
        /// The folder to write (must not exist).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// A model on a plant: NRMSE beside the floors and the closed loop with each controller,
    /// as a table on stdout and JSON with --json.
    Eval {
        #[command(flatten)]
        step: StepArgs,
        /// The model.
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// Also write the evaluation as JSON here.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
    },
}

/// What fit, adapt and eval share.
#[derive(clap::Args, Debug)]
struct StepArgs {
    /// The plant: a paper system id (1–5) or a TOML file with one plant's fields.
    #[arg(long, value_name = "FILE|ID")]
    system: String,
    /// Mean link SNR in dB.
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true)]
    snr_db: f64,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// L5 weight.
    #[arg(long, default_value_t = 10.0)]
    goal: f64,
    /// TOML config for the training and control settings (default the embedded one).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

type Outcome = Result<(), Box<dyn std::error::Error>>;

impl StepArgs {
    /// The config, the step's settings and the plant.
    fn resolve(
        &self,
        d: usize,
    ) -> Result<(Config, StepSettings, slk_sim::Scenario), Box<dyn std::error::Error>> {
        let cfg = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::default(),
        };
        let s = StepSettings { latent_dim: d, goal: self.goal, seed: self.seed, snr_db: self.snr_db };
        Ok((cfg, s, plant_of(&self.system)?))
    }
}

fn load_model(path: &std::path::Path) -> Result<slk_core::Model, Box<dyn std::error::Error>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(slk_core::Model::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()))?)
}

/// The fleet experiment into `out`.
fn fleet(config: Option<&std::path::Path>, quick: bool, threads: usize, out: &std::path::Path) -> Outcome {
    let cfg = match (config, quick) {
        (Some(p), _) => Config::load(p)?,
        (None, true) => Config::fleet_quick(),
        (None, false) => Config::default(),
    };
    cfg.validate()?;
    cfg.fleet.validate()?;
    slk_train::output::create_run_dir(out)?;
    let t0 = Instant::now();
    let (result, timings) = slk_train::experiment::run_fleet_experiment(&cfg, threads)?;
    slk_train::output::write_fleet(out, &cfg, &result, Some(&timings))?;
    eprintln!(
        "slk-train: fleet of up to {} plants in {:.0} s → {}",
        cfg.fleet.max_size(),
        t0.elapsed().as_secs_f64(),
        out.join("report.md").display()
    );
    Ok(())
}

/// Runs a step other than the experiment.
fn step(command: &Command) -> Outcome {
    match command {
        Command::Report { dir } => report(dir),
        Command::Fit { step, d, out } => {
            let (cfg, s, plant) = step.resolve(*d)?;
            let o = fit(&plant, &cfg, &s)?;
            write_atomic(out, &o.model.to_bytes())?;
            eprintln!(
                "slk-train: phase 1 on system {} in {} epochs → {}",
                plant.system.id,
                o.best_epoch + 1,
                out.display()
            );
            Ok(())
        }
        Command::Adapt { step, from, out } => {
            let reference = load_model(from)?;
            let (cfg, s, plant) = step.resolve(reference.dims().d)?;
            let o = adapt(&reference, &plant, &cfg, &s)?;
            write_atomic(out, &o.model.to_bytes())?;
            let rule = o.rule.as_ref().map_or("none".to_string(), |r| r.text.clone());
            eprintln!(
                "slk-train: adapted to system {} in {} epochs (latent rule {rule}) → {}",
                plant.system.id,
                o.best_epoch + 1,
                out.display()
            );
            Ok(())
        }
        Command::Export { model, out } => {
            write_atomic(out, &slk_model::to_safetensors(&load_model(model)?)?)?;
            Ok(())
        }
        Command::Import { from, out } => {
            let bytes = std::fs::read(from).map_err(|e| format!("{}: {e}", from.display()))?;
            write_atomic(out, &slk_model::from_safetensors(&bytes)?.to_bytes())?;
            Ok(())
        }
        Command::Fleet { config, quick, threads, out } => fleet(config.as_deref(), *quick, *threads, out),
        Command::Eval { step, model, json } => {
            let m = load_model(model)?;
            let (cfg, s, plant) = step.resolve(m.dims().d)?;
            let e = evaluate(&m, &plant, &cfg, &s)?;
            print!("{}", e.table());
            if let Some(path) = json {
                write_atomic(path, serde_json::to_string_pretty(&e)?.as_bytes())?;
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(command) = &cli.command {
        return match step(command) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("slk-train: error: {}", slk_train::error::readable(&e.to_string()));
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
            eprintln!("slk-train: error: {}", slk_train::error::readable(&e.to_string()));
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

/// The experiment from the command line: config, run folder, progress, units, report. (Over
/// 80 lines on purpose: one flow from arguments to files, each step a few lines.)
/// The run's config from the arguments (and the files they name): the config file, `--quick`
/// or the default, then the preset and the grid overrides; with `--resume`, the run folder's
/// own `config.toml`. Reads files, writes nothing.
fn resolve_config(cli: &Cli, out: &std::path::Path) -> Result<Config, Box<dyn std::error::Error>> {
    let config = if cli.resume {
        let p = out.join("config.toml");
        Config::from_toml(&slk_train::output::read_text(&p)?, &p.display().to_string())?
    } else {
        let mut c = match (&cli.config, cli.quick) {
            (Some(p), _) => Config::load(p)?,
            (None, true) => Config::quick(),
            (None, false) => Config::default(),
        };
        if let Some(preset) = cli.preset {
            let base = Config::preset(preset);
            (c.preset, c.dsk, c.lsk) = (preset, DskConfig { ..base.dsk }, LskConfig { ..base.lsk });
            if cli.quick {
                (c.dsk.max_epochs, c.lsk.max_epochs) =
                    (Config::quick().dsk.max_epochs, Config::quick().lsk.max_epochs);
            }
        }
        if let Some(v) = &cli.seeds {
            c.seeds.clone_from(v);
        }
        if let Some(v) = &cli.d {
            c.latent_dims.clone_from(v);
        }
        if let Some(v) = &cli.snr {
            c.snr_db.clone_from(v);
        }
        if let Some(v) = &cli.goal {
            c.goal_weights.clone_from(v);
        }
        c
    };
    let mut config = config;
    if let Some(t) = cli.threads {
        config.threads = t;
    }
    if let Some(m) = cli.mcap {
        config.mcap = m;
    }
    if cli.efficiency && !config.efficiency_on() {
        config.efficiency_trajectories = vec![1, 2, 4];
        config.efficiency = vec![0.05, 0.1, 0.2, 0.5];
    }
    Ok(config)
}

/// The run's progress on stderr: on a terminal an indicatif bar (rate, ETA), otherwise one log
/// line a unit (for CI logs); nothing when quiet.
struct ProgressDisplay {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    start: Instant,
    /// Keeps the log lines of two workers apart.
    line: Mutex<()>,
}

impl ProgressDisplay {
    fn new(total: u64, quiet: bool, start: Instant) -> ProgressDisplay {
        let bar = (std::io::stderr().is_terminal() && !quiet).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} units  {per_sec}  ETA {eta}  {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            b
        });
        ProgressDisplay { bar, quiet, start, line: Mutex::new(()) }
    }

    fn show(&self, p: &Progress) {
        if let Some(why) = &p.redone {
            // A warning, shown even when quiet.
            let line = format!("slk-train: warning: {why}; computed the unit again");
            match &self.bar {
                Some(b) => b.println(line),
                None => eprintln!("{line}"),
            }
        }
        if self.quiet {
            return;
        }
        let what = if p.resumed { "(from disk)" } else { "done" };
        match &self.bar {
            Some(b) => {
                b.set_position(p.done as u64);
                b.set_message(format!("{} {what}", p.unit.name()));
            }
            None => {
                let _guard = self.line.lock();
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = if p.done > 0 { elapsed / p.done as f64 * (p.total - p.done) as f64 } else { 0.0 };
                let mut err = std::io::stderr().lock();
                let _ = writeln!(
                    err,
                    "{}/{} units  {} {what}  elapsed {elapsed:.0} s, about {eta:.0} s to go",
                    p.done,
                    p.total,
                    p.unit.name()
                );
                let _ = err.flush();
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    let out = cli.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(utc_timestamp()));
    let config = resolve_config(&cli, &out)?;
    let exp = Experiment::create(config, &out, cli.resume).map_err(|e| match e {
        slk_train::error::Error::RunExists { path } => {
            format!("{} exists; pass --resume to finish that run, or choose another folder", path.display())
                .into()
        }
        e => Box::<dyn std::error::Error>::from(e),
    })?;
    eprintln!("slk-train: run folder {}", out.display());
    let start = Instant::now();
    let total = slk_train::experiment::units(&exp.config).len() as u64;
    let display = ProgressDisplay::new(total, cli.quiet, start);
    let results = exp.run(&|p: &Progress| display.show(p))?;
    display.finish();
    if exp.config.efficiency_on() && !cli.quiet {
        eprintln!(
            "slk-train: data-efficiency curves ({} sizes × {} cells × {} seeds)",
            exp.config.efficiency.len() + exp.config.efficiency_trajectories.len(),
            slk_train::experiment::efficiency_cells(&exp.config).len(),
            exp.config.seeds.len()
        );
    }
    exp.run_efficiency()?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn config_of(args: &[&str]) -> Config {
        let cli = Cli::try_parse_from(std::iter::once("slk-train").chain(args.iter().copied())).unwrap();
        resolve_config(&cli, std::path::Path::new("unused")).unwrap()
    }

    #[test]
    fn arguments_resolve_to_the_config_they_name() {
        assert_eq!(config_of(&[]), Config::default());
        let c = config_of(&["--quick", "--seeds", "3,4", "--d", "4", "--snr", "-2.5", "--mcap", "none"]);
        assert_eq!((c.seeds, c.latent_dims, c.snr_db), (vec![3, 4], vec![4], vec![-2.5]));
        assert_eq!(c.mcap, McapEpisodes::None);
        assert_eq!(c.trajectories, Config::quick().trajectories);
        let p = config_of(&["--preset", "paper"]);
        assert_eq!((p.preset, p.dsk.restarts, p.lsk.restarts), (Preset::Paper, 1, 1));
        assert_eq!(p.dsk.max_epochs, Config::preset(Preset::Paper).dsk.max_epochs);
        // --quick keeps its short epochs under a preset.
        let q = config_of(&["--quick", "--preset", "plateau"]);
        assert_eq!((q.preset, q.dsk.max_epochs), (Preset::Plateau, Config::quick().dsk.max_epochs));
        assert_eq!(config_of(&["--efficiency"]).efficiency, vec![0.05, 0.1, 0.2, 0.5]);
        assert_eq!(config_of(&["--efficiency"]).efficiency_trajectories, vec![1, 2, 4]);
    }

    #[test]
    fn a_value_outside_an_enum_is_refused_by_the_parser() {
        for args in [["--preset", "fast"], ["--mcap", "some"]] {
            let e = Cli::try_parse_from(std::iter::once("slk-train").chain(args)).unwrap_err();
            assert!(e.to_string().contains(args[1]), "{e}");
        }
    }
}
