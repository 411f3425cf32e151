//! Signal temporal logic for slk (docs/stl.md): a parser with byte-offset errors and a printer that
//! round-trips, exact robustness at every time index in O(n) per operator whatever the window
//! (monotonic-deque sliding min/max, a two-stack queue for bounded until), smooth robustness
//! with a temperature, gradients of both with respect to every trace sample, and an online
//! monitor whose values equal the offline ones.
//!
//! ```
//! use slk_stl::{Params, Trace, parse, robustness};
//! let rule = parse("always[151,251]((p >= 1.8) && (p <= 2.2))")?;
//! let p: Vec<f64> = (0..252).map(|k| if k > 150 { 2.05 } else { 0.0 }).collect();
//! let rho = robustness(&rule, &Trace::new([("p", p)])?, &Params::new())?;
//! assert!((rho[0] - 0.15).abs() < 1e-12);
//! # Ok::<(), slk_stl::Error>(())
//! ```

pub mod ast;
mod compile;
pub mod error;
mod eval;
mod grad;
pub mod monitor;
pub mod parser;
mod smooth;
pub mod trace;
mod window;

pub use ast::{Atom, Cmp, Coef, Expr, Formula, Term};
pub use error::{Error, Result};
pub use eval::robustness;
pub use grad::{CompiledGradient, Ties, robustness_gradient};
pub use monitor::Monitor;
pub use parser::parse;
pub use smooth::{TEMPERATURES, smooth_gradient, smooth_robustness};
pub use trace::{Params, Trace};

impl core::str::FromStr for Formula {
    type Err = Error;
    fn from_str(s: &str) -> Result<Formula> {
        parse(s)
    }
}
