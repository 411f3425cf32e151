//! The end of a run: the report (Markdown and JSON), the plots and the MCAP log of the
//! closed-loop episodes, each written atomically into the run folder.

use crate::error::Result;
use crate::experiment::{Experiment, UnitResult};
use crate::output::Report;
use crate::output::write_atomic;

/// Writes report.md, report-details.md, report.json, plots/ (feature `plots`) and episodes.mcap (feature `mcap`)
/// for `results`; returns the report.
pub fn finish_run(exp: &Experiment, results: &[UnitResult]) -> Result<Report> {
    let mut report = Report::build(&exp.config, results);
    report.efficiency = crate::output::EfficiencySummary::of_cells(&exp.load_efficiency()?);
    let json = serde_json::to_string_pretty(&report).expect("the report serialises");
    write_atomic(&exp.out.join("report.json"), json.as_bytes())?;
    write_atomic(&exp.out.join("report.md"), report.markdown().as_bytes())?;
    write_atomic(&exp.out.join("report-details.md"), report.details_markdown().as_bytes())?;
    #[cfg(feature = "plots")]
    crate::output::write_plots(&exp.out.join("plots"), &report, results.first())?;
    #[cfg(feature = "mcap")]
    {
        use crate::config::McapEpisodes;
        let period = exp.config.link.sampling_period_s;
        if exp.config.mcap != McapEpisodes::None
            && let Some(first) = results.first()
        {
            crate::output::write_episodes(&exp.out.join("episodes.mcap"), first, period)?;
        }
        if exp.config.mcap == McapEpisodes::All {
            let dir = exp.out.join("mcap");
            crate::output::create_dir(&dir)?;
            for r in results {
                crate::output::write_episodes(&dir.join(format!("{}.mcap", r.unit.name())), r, period)?;
            }
        }
    }
    Ok(report)
}

/// The current UTC time as `YYYYMMDD-HHMMSS`, for run folder names.
pub fn utc_timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    civil(secs)
}

fn civil(secs: u64) -> String {
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Howard Hinnant's days-to-civil algorithm.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    #[test]
    fn civil_dates() {
        assert_eq!(super::civil(0), "19700101-000000");
        assert_eq!(super::civil(951_782_400), "20000229-000000");
        assert_eq!(super::civil(1_797_075_905), "20261212-114505");
    }
}
