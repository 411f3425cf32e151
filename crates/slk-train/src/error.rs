//! The one error type of slk-train.

/// Everything that can go wrong in training and evaluation, naming the field, file or stage.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The worker pool could not start its threads.
    #[error("could not start the worker threads: {0}")]
    Threads(#[source] rayon::ThreadPoolBuildError),
    /// A config field is out of range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
    },
    /// A field of a user-defined plant of the config is out of range.
    #[error("invalid config `plants[{index}].{field}`: {reason}")]
    InvalidPlant {
        /// The plant's position in `plants`.
        index: usize,
        /// The field.
        field: &'static str,
        /// What it must satisfy.
        reason: String,
    },
    /// A config file does not parse (unknown field, wrong type, bad TOML).
    #[error("config {path}: {message}")]
    ConfigFile {
        /// The file (or where the text came from).
        path: String,
        /// The parser's message, with the field and position.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A new run's folder exists already (finish it by resuming, or choose another folder).
    #[error("{} exists; resume it to finish that run, or choose another folder", path.display())]
    RunExists {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// A folder that must be new exists already and is not empty.
    #[error("{} exists and is not empty; choose another folder", path.display())]
    FolderExists {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// `--resume` on a folder that holds a run of another config.
    #[error("{} holds a run of another config; resume it with that config (or start a new folder)", path.display())]
    ConfigMismatch {
        /// The folder.
        path: std::path::PathBuf,
    },
    /// One unit of the grid failed.
    #[error("unit {unit}: {source}")]
    Unit {
        /// The unit's name.
        unit: String,
        /// What went wrong in it.
        source: Box<Error>,
    },
    /// The optimisers' settings were refused.
    #[error(transparent)]
    Autodiff(#[from] slk_autodiff::Error),
    /// Training a model failed.
    #[error(transparent)]
    Learn(#[from] slk_model::Error),
    /// A closed loop or an evaluation failed.
    #[error(transparent)]
    Loop(#[from] slk_loop::Error),
    /// The data cannot be used (empty split, too short trajectories, …).
    #[error("data: {0}")]
    Data(String),
    /// The loss became NaN or infinite.
    #[error("training diverged at epoch {epoch}: loss {loss}")]
    Diverged {
        /// Epoch (0-based).
        epoch: usize,
        /// The loss value.
        loss: f64,
    },
    /// The trained weights do not make a valid model.
    #[error("model: {0}")]
    Model(#[from] slk_core::ModelError),
    /// The simulator refused something.
    #[error("simulation: {0}")]
    Sim(#[from] slk_sim::Error),
    /// The link refused its parameters or a payload.
    #[error("link: {0}")]
    Link(#[from] slk_channel::Error),
    /// A temporal-logic formula or trace was refused.
    #[error("temporal logic: {0}")]
    Stl(#[from] slk_stl::Error),
    /// An MPC could not be set up or stepped.
    #[error("MPC: {0}")]
    Mpc(#[from] slk_core::mpc::MpcError),
    /// A controller was asked for without the model it needs.
    #[error("controller {controller}: {reason}")]
    Controller {
        /// The controller.
        controller: &'static str,
        /// What is missing.
        reason: String,
    },
    /// A plot could not be drawn.
    #[error("plot {}: {message}", path.display())]
    Plot {
        /// The file.
        path: std::path::PathBuf,
        /// The plotting library's message.
        message: String,
    },
    /// The MCAP log could not be written.
    #[cfg(feature = "mcap")]
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// Result alias of slk-train.
pub type Result<T> = core::result::Result<T, Error>;

/// Characters a line of an error message keeps; the rest is cut and counted.
const MAX_LINE: usize = 1000;
/// Lines an error message keeps.
const MAX_LINES: usize = 40;
/// Digits past which a decimal number is written in exponent form.
const MAX_DIGITS: usize = 24;

/// An error message as the command line and the Python package show it: a decimal number of
/// more than 24 digits (serde writes 1e-320 with 320 of them) in its shortest exponent form,
/// every line cut to 1,000 characters and the message to 40 lines, each cut saying how much it
/// left out. A value the user gave is therefore shown, recognisably, but never at length.
pub fn readable(message: &str) -> String {
    let mut out = String::with_capacity(message.len().min(MAX_LINE * MAX_LINES));
    let lines = message.split('\n').count();
    for (i, line) in message.split('\n').take(MAX_LINES).enumerate() {
        if i > 0 {
            out.push('\n');
        }
        let line = short_numbers(line);
        let n = line.chars().count();
        if n > MAX_LINE {
            let keep = MAX_LINE - 40;
            out.extend(line.chars().take(keep));
            out.push_str(&format!("… ({} more characters)", n - keep));
        } else {
            out.push_str(&line);
        }
    }
    if lines > MAX_LINES {
        out.push_str(&format!("\n… ({} more lines)", lines - MAX_LINES));
    }
    out
}

/// `line` with every run of digits and points of more than [`MAX_DIGITS`] digits that reads
/// as a number written as `{:e}`.
fn short_numbers(line: &str) -> std::borrow::Cow<'_, str> {
    let is_num = |c: char| c.is_ascii_digit() || c == '.';
    let long = |run: &str| run.chars().filter(char::is_ascii_digit).count() > MAX_DIGITS;
    if !line.split(|c: char| !is_num(c)).any(long) {
        return line.into();
    }
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(start) = rest.find(is_num) {
        out.push_str(&rest[..start]);
        let run_len = rest[start..].find(|c: char| !is_num(c)).unwrap_or(rest.len() - start);
        let run = &rest[start..start + run_len];
        match run.parse::<f64>() {
            Ok(v) if long(run) => out.push_str(&format!("{v:e}")),
            _ => out.push_str(run),
        }
        rest = &rest[start + run_len..];
    }
    out.push_str(rest);
    out.into()
}

#[cfg(test)]
mod tests {
    use super::readable;

    #[test]
    fn long_numbers_and_lines_are_cut_and_counted() {
        let tiny = format!("invalid type: floating point `{}`, expected u8", 1e-320);
        assert!(tiny.len() > 320);
        assert_eq!(readable(&tiny), "invalid type: floating point `1e-320`, expected u8");
        let huge = format!("got {} for `x`", 1.5e300);
        assert_eq!(readable(&huge), "got 1.5e300 for `x`");
        assert_eq!(readable("M = 10 at 15.0 dB, 1234567.25"), "M = 10 at 15.0 dB, 1234567.25");
        let line = format!("`name` = \"{}\": too long", "a".repeat(10_000_000));
        let r = readable(&line);
        assert!(r.len() < 1100 && r.contains("`name`") && r.ends_with("(9999061 more characters)"), "{r}");
        let many = vec!["x"; 100].join("\n");
        assert!(readable(&many).ends_with("… (60 more lines)"));
    }
}
