//! The run folder: its config, the unit files written atomically, resuming from them, and
//! the run over the grid with its progress.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::config::{Config, McapEpisodes};
use crate::error::{Error, Result};
use crate::experiment::efficiency::{EfficiencyResult, efficiency_units, run_efficiency};
use crate::experiment::grid::{Unit, units};
use crate::experiment::pool::par_map;
use crate::experiment::schema::UnitResult;
use crate::experiment::shared::RunCache;
use crate::experiment::unit::run_unit_with;
use crate::output::{create_dir, read_text, write_atomic};

/// Removes the temporary files (`.NAME.tmpPID`) a killed writer left in `dir`.
fn remove_stale_temporaries(dir: &Path) -> Result<()> {
    let io = |e: std::io::Error| Error::Io { path: dir.to_path_buf(), source: e };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.starts_with('.') && name.contains(".tmp") && path.is_file() {
            std::fs::remove_file(&path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        }
    }
    Ok(())
}

/// Where a run writes, and what it has.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The validated config.
    pub config: Config,
    /// The run folder.
    pub out: PathBuf,
    /// What the run's units share (docs/protocol.md); clones share it.
    shared: std::sync::Arc<RunCache>,
}

/// What a progress callback is told.
#[derive(Debug, Clone)]
pub struct Progress {
    /// Units finished (computed or resumed).
    pub done: usize,
    /// Units in all.
    pub total: usize,
    /// The unit just finished.
    pub unit: Unit,
    /// Whether it came from an earlier run's file.
    pub resumed: bool,
    /// Why an earlier run's file of this unit was not used (it was computed again), if one was
    /// there and could not be read back.
    pub redone: Option<String>,
}

/// What a run folder holds of its grid: the units still to compute, the finished ones, and the
/// unit files that could not be read back (each with its index in [`units`] order).
#[derive(Debug, Default)]
pub struct Pending {
    /// Units still to compute.
    pub todo: Vec<(usize, Unit)>,
    /// Units read back from their files.
    pub finished: Vec<(usize, UnitResult)>,
    /// Unit files that could not be read back, with the path and why (their units are in
    /// `todo`).
    pub damaged: Vec<(usize, String)>,
}

impl Experiment {
    /// Prepares the run folder `out` for `config`: a new folder must not exist yet unless
    /// `resume`, in which case its saved config must equal `config`.
    pub fn create(config: Config, out: &Path, resume: bool) -> Result<Experiment> {
        config.validate()?;
        let saved = out.join("config.toml");
        if resume {
            let text = read_text(&saved)?;
            let old = Config::from_toml(&text, &saved.display().to_string())?;
            if old != config {
                return Err(Error::ConfigMismatch { path: out.to_path_buf() });
            }
        } else {
            if out.exists() {
                return Err(Error::RunExists { path: out.to_path_buf() });
            }
            create_dir(out)?;
            write_atomic(&saved, config.to_toml().as_bytes())?;
        }
        let subs: &[&str] = if !config.efficiency_on() {
            &["units", "models", "timings"]
        } else {
            &["units", "models", "timings", "efficiency"]
        };
        for &sub in subs {
            create_dir(&out.join(sub))?;
            if resume {
                remove_stale_temporaries(&out.join(sub))?;
            }
        }
        let shared = std::sync::Arc::new(RunCache::for_grid(&units(&config)));
        Ok(Experiment { config, out: out.to_path_buf(), shared })
    }

    fn unit_path(&self, u: &Unit) -> PathBuf {
        self.out.join("units").join(format!("{}.json", u.name()))
    }

    /// A finished unit's file, or why it cannot be used (unreadable, damaged, another unit).
    fn read_unit(&self, path: &Path, u: &Unit) -> std::result::Result<UnitResult, String> {
        let text = read_text(path).map_err(|e| e.to_string())?;
        let r: UnitResult = serde_json::from_str(&text).map_err(|e| format!("damaged unit file ({e})"))?;
        if r.unit != *u {
            return Err(format!("the file holds unit {}", r.unit.name()));
        }
        r.check(&self.config).map_err(|why| format!("does not match the run's config.toml: {why}"))?;
        Ok(r)
    }

    /// The run folder `out` of a finished run, opened to read (its config.toml), for
    /// re-rendering the report from its units without computing anything.
    pub fn open(out: &Path) -> Result<Experiment> {
        let saved = out.join("config.toml");
        let config = Config::from_toml(&read_text(&saved)?, &saved.display().to_string())?;
        Ok(Experiment { config, out: out.to_path_buf(), shared: Default::default() })
    }

    /// Every unit's result from its file, in order; a missing or damaged file is an error
    /// naming it.
    pub fn load_units(&self) -> Result<Vec<UnitResult>> {
        units(&self.config)
            .iter()
            .map(|u| {
                let path = self.unit_path(u);
                self.read_unit(&path, u).map_err(|why| Error::Data(format!("{}: {why}", path.display())))
            })
            .collect()
    }

    fn efficiency_path(&self, u: &Unit) -> PathBuf {
        self.out.join("efficiency").join(format!("{}.json", u.name()))
    }

    /// The data-efficiency curves on disk, one per seed (none when the config asks for none);
    /// a missing or damaged file is an error naming it.
    pub fn load_efficiency(&self) -> Result<Vec<EfficiencyResult>> {
        if !self.config.efficiency_on() {
            return Ok(Vec::new());
        }
        efficiency_units(&self.config)
            .iter()
            .map(|u| {
                let path = self.efficiency_path(u);
                let text = read_text(&path)?;
                let r: EfficiencyResult = serde_json::from_str(&text)
                    .map_err(|e| Error::Data(format!("{}: damaged efficiency file ({e})", path.display())))?;
                r.check(&self.config).map_err(|why| {
                    Error::Data(format!("{}: does not match the run's config.toml: {why}", path.display()))
                })?;
                Ok(r)
            })
            .collect()
    }

    /// Computes the data-efficiency curves (the config's `efficiency` shares) not yet on disk,
    /// on the config's threads, and writes each atomically.
    pub fn run_efficiency(&self) -> Result<()> {
        if !self.config.efficiency_on() {
            return Ok(());
        }
        let todo: Vec<Unit> = efficiency_units(&self.config)
            .into_iter()
            .filter(|u| {
                let path = self.efficiency_path(u);
                let ok =
                    read_text(&path).ok().and_then(|t| serde_json::from_str::<EfficiencyResult>(&t).ok());
                ok.is_none_or(|r| r.unit != *u)
            })
            .collect();
        par_map(self.config.threads, &todo, |u| {
            let r = run_efficiency(&self.config, u)
                .map_err(|e| Error::Unit { unit: u.name(), source: Box::new(e) })?;
            let json = serde_json::to_string(&r).expect("results serialise");
            write_atomic(&self.efficiency_path(u), json.as_bytes())
        })?;
        Ok(())
    }

    /// Whether unit number `index` (in [`units`] order) keeps its episodes for the MCAP log
    /// (the config's `mcap`: the first unit, all or none).
    pub fn records(config: &Config, index: usize) -> bool {
        match config.mcap {
            McapEpisodes::First => index == 0,
            McapEpisodes::All => true,
            McapEpisodes::None => false,
        }
    }

    /// The units still to compute and the finished ones read back from their files, each with
    /// its index in [`units`] order; a unit file that cannot be read back is listed with why,
    /// and its unit counted as still to compute.
    pub fn pending(&self) -> Pending {
        let mut p = Pending::default();
        for (i, u) in units(&self.config).into_iter().enumerate() {
            let path = self.unit_path(&u);
            match path.exists().then(|| self.read_unit(&path, &u)) {
                Some(Ok(r)) => p.finished.push((i, r)),
                Some(Err(why)) => {
                    p.damaged.push((i, format!("{}: {why}", path.display())));
                    p.todo.push((i, u));
                }
                None => p.todo.push((i, u)),
            }
        }
        p
    }

    /// Computes unit number `index` of the grid (its models into the run folder's `models/`),
    /// without writing its result.
    pub fn compute(&self, index: usize, unit: &Unit) -> Result<UnitResult> {
        let record = Self::records(&self.config, index);
        run_unit_with(&self.config, unit, record, Some(&self.out.join("models")), Some(&self.shared))
    }

    /// How many floors (per system, SNR and seed) this run has computed for its units to share.
    pub fn floors_computed(&self) -> usize {
        self.shared.floors_computed()
    }

    /// How many times this run has generated its systems' data sets and sent them over the
    /// link (once per SNR and seed when its units share them).
    pub fn data_sets_computed(&self) -> usize {
        self.shared.data_sets_computed()
    }

    /// Writes a unit's result atomically into `units/` (and, when it was measured, its
    /// wall-clock time into `timings/`); the result must pass [`UnitResult::check`] against
    /// the run's config.
    pub fn save(&self, r: &UnitResult) -> Result<()> {
        r.check(&self.config).map_err(|why| Error::Data(format!("unit result {}: {why}", r.unit.name())))?;
        let json = serde_json::to_string(r).expect("results serialise");
        let timing = serde_json::json!({ "seconds": r.seconds, "stages": r.stage_seconds });
        if r.seconds > 0.0 {
            let tpath = self.out.join("timings").join(format!("{}.json", r.unit.name()));
            write_atomic(&tpath, timing.to_string().as_bytes())?;
        }
        write_atomic(&self.unit_path(&r.unit), json.as_bytes())
    }

    /// Runs every unit not yet on disk, on the config's threads; returns all results in order.
    /// A unit file that cannot be read back is computed again, its progress saying why.
    pub fn run(&self, progress: &(dyn Fn(&Progress) + Sync)) -> Result<Vec<UnitResult>> {
        let total = units(&self.config).len();
        let mut results: Vec<Option<UnitResult>> = vec![None; total];
        let done = AtomicUsize::new(0);
        let Pending { mut todo, finished, damaged } = self.pending();
        // The units of one (SNR, seed) one after the other, so the data sets they share are
        // let go early (the grid's order has d outermost); results keep the grid's order.
        let place = |u: &Unit| {
            let at = |v: &[f64], x: f64| v.iter().position(|&y| y.to_bits() == x.to_bits());
            (at(&self.config.snr_db, u.snr_db), self.config.seeds.iter().position(|&s| s == u.seed))
        };
        todo.sort_by_key(|(_, u)| place(u));
        for (i, r) in finished {
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            progress(&Progress { done: n, total, unit: r.unit, resumed: true, redone: None });
            results[i] = Some(r);
        }
        let computed = par_map(self.config.threads, &todo, |&(i, u)| {
            let r = self
                .compute(i, &u)
                .and_then(|r| self.save(&r).map(|()| r))
                .map_err(|e| Error::Unit { unit: u.name(), source: Box::new(e) })?;
            let n = done.fetch_add(1, Ordering::SeqCst) + 1;
            let redone = damaged.iter().find(|d| d.0 == i).map(|d| d.1.clone());
            progress(&Progress { done: n, total, unit: u, resumed: false, redone });
            Ok((i, r))
        })?;
        for (i, r) in computed {
            results[i] = Some(r);
        }
        Ok(results.into_iter().map(|r| r.expect("every unit ran")).collect())
    }
}
