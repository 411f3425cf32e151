//! What a run writes: files (atomically), the report in Markdown and JSON, the plots and the
//! MCAP log of the closed-loop episodes (features `plots` and `mcap`).

mod claims;
mod efficiency;
mod fleet;
mod goals;
mod io;
#[cfg(feature = "mcap")]
mod mcap_log;
#[cfg(feature = "plots")]
mod plots;
mod report;
mod run;

pub use claims::{Claim, Verdict, WORTH_MARGIN, WorthRow, claims, worth_using};
pub use efficiency::{EfficiencyCurve, EfficiencyRow, EfficiencySummary};
pub use fleet::{CapacityRow, FLEET_HOLD_BAR, FLEET_LOOSE_BAR, capacity, fleet_markdown, write_fleet};
pub use goals::{GoalRow, goal_rows, render_goals};
pub use io::{create_dir, create_run_dir, read_text, write_atomic};
#[cfg(feature = "mcap")]
pub use mcap_log::{SCHEMAS, write_episodes};
#[cfg(feature = "plots")]
pub use plots::{capacity_plot, write_plots};
pub use report::{
    Cell, ControlStat, Headline, INTERPRETATIONS, NrmseStat, ORACLE_NOTE, PhysicsStat, Report, SampleStat,
    Stat, SystemSummary, controller_label, controller_name, paper_nrmse,
};
pub use run::{finish_run, utc_timestamp};
