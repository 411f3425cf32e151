//! The one error type of slk-stl.

/// Everything that can go wrong parsing or evaluating a formula, naming what and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The text is not a formula: the byte offset, what was expected there and what was found.
    #[error("parse error at byte {offset}: expected {expected}, found {found}")]
    Parse {
        /// Byte offset into the text.
        offset: usize,
        /// What the grammar allows there.
        expected: &'static str,
        /// What the text has there.
        found: String,
    },
    /// The formula nests deeper than the parser accepts.
    #[error("formula too deep at byte {offset}: more than {max} levels of nesting and chained operators")]
    TooDeep {
        /// Byte offset where the limit was passed.
        offset: usize,
        /// The limit.
        max: usize,
    },
    /// Temporal bounds with a > b.
    #[error("bad bounds [{a},{b}] at byte {offset}: need a <= b")]
    Bounds {
        /// Byte offset of the `[`.
        offset: usize,
        /// Lower bound.
        a: u64,
        /// Upper bound.
        b: u64,
    },
    /// A name is neither a trace signal nor a bound parameter.
    #[error("unknown signal `{0}` (not a trace column and not a bound parameter)")]
    UnknownSignal(String),
    /// A name used as a coefficient is not a bound parameter.
    #[error("unbound parameter `{0}`")]
    UnboundParam(String),
    /// A name is both a trace column and a parameter.
    #[error("`{0}` is both a trace signal and a parameter")]
    Ambiguous(String),
    /// A parameter value is NaN or infinite.
    #[error("parameter `{name}` = {value} is not finite")]
    NonFiniteParam {
        /// The parameter.
        name: String,
        /// Its value.
        value: f64,
    },
    /// A trace column has another length than the first.
    #[error("trace column `{column}` has {len} samples, expected {expected}")]
    TraceLength {
        /// The column.
        column: String,
        /// Its length.
        len: usize,
        /// The trace's length.
        expected: usize,
    },
    /// A trace value is NaN or infinite.
    #[error("trace column `{column}` is not finite at sample {index}")]
    TraceNonFinite {
        /// The column.
        column: String,
        /// The sample.
        index: usize,
    },
    /// Two trace columns share a name.
    #[error("trace column `{0}` given twice")]
    DuplicateColumn(String),
    /// A time index past the end of the trace.
    #[error("time index {index} is outside a trace of {len} samples")]
    TimeIndex {
        /// The index asked for.
        index: usize,
        /// The trace length.
        len: usize,
    },
    /// A smoothing temperature outside [`crate::TEMPERATURES`].
    #[error("temperature {0} must be in [1e-300, 1e300] (beyond, the soft min and max overflow)")]
    Temperature(f64),
    /// A monitor sample with the wrong number of values.
    #[error("sample has {got} values, the monitor's signals are {expected}")]
    SampleWidth {
        /// Values given.
        got: usize,
        /// Signals expected.
        expected: usize,
    },
    /// A compiled gradient given another number of columns than it was bound to.
    #[error("{got} columns given, the formula was bound to {expected}")]
    ColumnCount {
        /// Columns given.
        got: usize,
        /// Columns bound.
        expected: usize,
    },
    /// A monitor sample value is NaN or infinite.
    #[error("sample value for `{0}` is not finite")]
    SampleNonFinite(String),
    /// A predicate's value overflows: finite inputs give a NaN or infinite `lhs − rhs` (for
    /// instance `2 * p > p` at p = 1e308), which the evaluators would otherwise order
    /// differently.
    #[error("predicate `{predicate}` is not finite at sample {index} (its terms overflow)")]
    Overflow {
        /// The predicate, as text.
        predicate: String,
        /// The sample.
        index: usize,
    },
}

/// Result alias of slk-stl.
pub type Result<T> = core::result::Result<T, Error>;
