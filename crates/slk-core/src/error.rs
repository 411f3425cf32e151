//! The error type of slk-core; a hand-written `Display` so it works without std.

use core::fmt;

/// Everything that can go wrong loading a model or calling it, naming what and where.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// The bytes end before the header, or before the length the header states.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// More bytes than the header states.
    TrailingBytes {
        /// Bytes the header states.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The first four bytes are not `SLKM`.
    BadMagic {
        /// What was found instead.
        found: [u8; 4],
    },
    /// A format version this build cannot read.
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
        /// Version this build reads.
        supported: u16,
    },
    /// Flag bits this version does not define.
    UnknownFlags {
        /// The flags field.
        flags: u16,
    },
    /// The CRC-32 of the contents does not match the stored one.
    Corrupted {
        /// CRC stored in the file.
        stored: u32,
        /// CRC of the bytes read.
        computed: u32,
    },
    /// A dimension is zero or above this build's capacity.
    BadDimension {
        /// `p`, `q`, `d` or `h1`.
        field: &'static str,
        /// Its value.
        value: usize,
        /// The largest allowed.
        max: usize,
    },
    /// The header's dimensions imply another length than the header states.
    DimensionMismatch {
        /// Bytes the dimensions imply.
        implied: usize,
        /// Bytes the header states.
        stated: usize,
    },
    /// The model has more parameters than this build's fixed storage holds.
    Capacity {
        /// Parameters needed.
        needed: usize,
        /// Parameters this build holds.
        max: usize,
    },
    /// A weight or statistic is NaN or infinite.
    NonFinite {
        /// Section of the model, e.g. `encoder.w1`.
        section: &'static str,
        /// Index within the section.
        index: usize,
    },
    /// A normalisation scale is not strictly positive.
    BadScale {
        /// `x_std` or `u_scale`.
        section: &'static str,
        /// Index within the section.
        index: usize,
    },
    /// A caller's buffer or input has the wrong length.
    Length {
        /// The argument, e.g. `x` or `z_out`.
        what: &'static str,
        /// Length needed.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An input value is NaN or infinite.
    NonFiniteInput {
        /// The argument.
        what: &'static str,
        /// Index of the first bad value.
        index: usize,
    },
    /// Reading or writing a file failed (std only).
    #[cfg(feature = "std")]
    Io {
        /// The file.
        path: std::string::String,
        /// What the OS said.
        message: std::string::String,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ModelError::*;
        match self {
            Truncated { needed, got } => write!(f, "model file truncated: needs {needed} bytes, has {got}"),
            TrailingBytes { expected, got } => {
                write!(f, "model file has trailing bytes: header states {expected} bytes, file has {got}")
            }
            BadMagic { found } => write!(f, "not a .slk model: magic {found:?} instead of \"SLKM\""),
            UnsupportedVersion { found, supported } => {
                write!(f, "model format version {found} is not supported (this build reads {supported})")
            }
            UnknownFlags { flags } => write!(f, "model header has unknown flag bits {flags:#06x}"),
            Corrupted { stored, computed } => {
                write!(f, "model file corrupted: CRC-32 {computed:#010x}, file says {stored:#010x}")
            }
            BadDimension { field, value, max } => {
                write!(f, "model dimension {field} = {value} is out of range 1..={max}")
            }
            DimensionMismatch { implied, stated } => write!(
                f,
                "model dimensions imply {implied} bytes but the header states {stated}: inconsistent dimensions"
            ),
            Capacity { needed, max } => {
                write!(f, "model has {needed} parameters; this build holds at most {max}")
            }
            NonFinite { section, index } => write!(f, "model weight {section}[{index}] is not finite"),
            BadScale { section, index } => {
                write!(f, "normalisation {section}[{index}] must be finite and > 0")
            }
            Length { what, expected, got } => write!(f, "`{what}` has length {got}, expected {expected}"),
            NonFiniteInput { what, index } => write!(f, "`{what}[{index}]` is not finite"),
            #[cfg(feature = "std")]
            Io { path, message } => write!(f, "{path}: {message}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelError {}

/// Checks a slice's length.
#[inline]
pub(crate) fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), ModelError> {
    if got == expected { Ok(()) } else { Err(ModelError::Length { what, expected, got }) }
}
