//! A multi-signal trace: named f64 columns of equal length, checked on construction.

use crate::error::{Error, Result};

/// Named, equal-length, finite signal columns sampled at the same instants.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    len: usize,
}

impl Trace {
    /// A trace of the given columns; errors name the column and sample at fault.
    pub fn new<S: Into<String>>(columns: impl IntoIterator<Item = (S, Vec<f64>)>) -> Result<Trace> {
        let mut t = Trace::default();
        for (i, (name, col)) in columns.into_iter().enumerate() {
            let name = name.into();
            if i == 0 {
                t.len = col.len();
            }
            t.push_column(name, col)?;
        }
        Ok(t)
    }

    fn push_column(&mut self, name: String, col: Vec<f64>) -> Result<()> {
        if self.names.contains(&name) {
            return Err(Error::DuplicateColumn(name));
        }
        if col.len() != self.len {
            return Err(Error::TraceLength { column: name, len: col.len(), expected: self.len });
        }
        if let Some(index) = col.iter().position(|v| !v.is_finite()) {
            return Err(Error::TraceNonFinite { column: name, index });
        }
        self.names.push(name);
        self.columns.push(col);
        Ok(())
    }

    /// Adds a column (builder style).
    pub fn with(mut self, name: impl Into<String>, col: Vec<f64>) -> Result<Trace> {
        if self.columns.is_empty() {
            self.len = col.len();
        }
        self.push_column(name.into(), col)?;
        Ok(self)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the trace has no samples.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Column names in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Column `i`.
    pub fn column_at(&self, i: usize) -> Option<&[f64]> {
        self.columns.get(i).map(Vec::as_slice)
    }

    /// Column by name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.position(name).map(|i| self.columns[i].as_slice())
    }

    /// Index of a column name.
    pub fn position(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

/// Values of the parameters of a parametric formula (e.g. `beta`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Params {
    values: Vec<(String, f64)>,
}

impl Params {
    /// No parameters.
    pub fn new() -> Self {
        Params::default()
    }

    /// Binds `name` to `value` (replacing an earlier binding).
    pub fn with(mut self, name: impl Into<String>, value: f64) -> Self {
        let name = name.into();
        self.values.retain(|(n, _)| *n != name);
        self.values.push((name, value));
        self
    }

    /// The value bound to `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation() {
        let t = Trace::new([("p", vec![1.0, 2.0]), ("v", vec![0.0, 0.5])]).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.column("v"), Some(&[0.0, 0.5][..]));
        assert_eq!(
            Trace::new([("p", vec![1.0, 2.0]), ("v", vec![0.0])]),
            Err(Error::TraceLength { column: "v".into(), len: 1, expected: 2 })
        );
        assert_eq!(
            Trace::new([("p", vec![1.0, f64::NAN])]),
            Err(Error::TraceNonFinite { column: "p".into(), index: 1 })
        );
        assert_eq!(Trace::new([("p", vec![1.0]), ("p", vec![2.0])]), Err(Error::DuplicateColumn("p".into())));
        let t = Trace::default().with("a", vec![1.0]).unwrap().with("b", vec![2.0]).unwrap();
        assert_eq!(t.names(), &["a".to_string(), "b".to_string()]);
        assert_eq!(Params::new().with("b", 1.0).with("b", 2.0).get("b"), Some(2.0));
    }
}
