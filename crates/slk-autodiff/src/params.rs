//! Trainable parameters: values, gradients and Adam moments, with seeded initialisation.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One parameter matrix (row-major rows × cols) with its gradient and optimiser state.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Name in reports, e.g. `encoder.w1`.
    pub name: &'static str,
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Current values.
    pub value: Vec<f32>,
    /// Gradient accumulated since the last step.
    pub grad: Vec<f32>,
    /// Adam first moment.
    pub m: Vec<f32>,
    /// Adam second moment.
    pub v: Vec<f32>,
    /// Whether weight decay applies (weight matrices yes, biases no).
    pub decay: bool,
    /// Whether the optimiser updates it.
    pub trainable: bool,
}

/// Index of a parameter in its store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamId(pub usize);

/// Every parameter of a model.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamStore {
    /// The parameters in creation order.
    pub params: Vec<Param>,
}

impl ParamStore {
    /// Adds a parameter with the given values.
    pub fn add(
        &mut self,
        name: &'static str,
        rows: usize,
        cols: usize,
        value: Vec<f32>,
        decay: bool,
    ) -> ParamId {
        assert_eq!(value.len(), rows * cols);
        let n = value.len();
        self.params.push(Param {
            name,
            rows,
            cols,
            value,
            grad: vec![0.0; n],
            m: vec![0.0; n],
            v: vec![0.0; n],
            decay,
            trainable: true,
        });
        ParamId(self.params.len() - 1)
    }

    /// A parameter.
    pub fn get(&self, id: ParamId) -> &Param {
        &self.params[id.0]
    }

    /// A parameter, mutably.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Param {
        &mut self.params[id.0]
    }

    /// Sets every gradient to zero.
    pub fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.grad.iter_mut().for_each(|g| *g = 0.0);
        }
    }

    /// All values, for keeping the best weights.
    pub fn snapshot(&self) -> Vec<Vec<f32>> {
        self.params.iter().map(|p| p.value.clone()).collect()
    }

    /// Restores values from a [`ParamStore::snapshot`].
    pub fn restore(&mut self, snap: &[Vec<f32>]) {
        for (p, s) in self.params.iter_mut().zip(snap) {
            p.value.copy_from_slice(s);
        }
    }

    /// Σ‖W‖² over decayed parameters.
    pub fn decay_norm(&self) -> f64 {
        self.params
            .iter()
            .filter(|p| p.decay)
            .flat_map(|p| &p.value)
            .map(|&v| f64::from(v) * f64::from(v))
            .sum()
    }
}

/// PyTorch's default for a linear layer: U(−1/√fan_in, 1/√fan_in) for weights and bias.
pub fn uniform_fan_in(rng: &mut ChaCha8Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let a = 1.0 / (fan_in as f32).sqrt();
    (0..n).map(|_| rng.random_range(-a..a)).collect()
}
