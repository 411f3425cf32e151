//! Fading processes: the power gain |H|² of each draw, i.i.d. or Gauss–Markov correlated.

use rand::Rng;
use rand_distr::{Exp1, StandardNormal};

/// A stream of power gains |H|² with |H|² ~ Exp(1) marginally (H ~ CN(0, 1)).
#[derive(Debug, Clone, PartialEq)]
pub struct FadingProcess {
    rho: f64,
    innovation: f64,
    h: Option<(f64, f64)>,
}

impl FadingProcess {
    /// A process whose consecutive H values have correlation `rho` (0 gives i.i.d. draws).
    pub fn new(rho: f64) -> Self {
        FadingProcess { rho, innovation: (1.0 - rho * rho).max(0.0).sqrt(), h: None }
    }

    /// Correlation between consecutive draws.
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// The next power gain.
    #[inline]
    pub fn next_gain<R: Rng + ?Sized>(&mut self, rng: &mut R) -> f64 {
        if self.rho == 0.0 {
            return rng.sample(Exp1);
        }
        // CN(0, 1): real and imaginary parts N(0, 1/2).
        let mut cn = || -> (f64, f64) {
            let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
            (a * core::f64::consts::FRAC_1_SQRT_2, b * core::f64::consts::FRAC_1_SQRT_2)
        };
        let (re, im) = match self.h {
            None => cn(),
            Some((re, im)) => {
                let (wr, wi) = cn();
                (self.rho * re + self.innovation * wr, self.rho * im + self.innovation * wi)
            }
        };
        self.h = Some((re, im));
        re * re + im * im
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn moments(rho: f64) -> (f64, f64, f64) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut p = FadingProcess::new(rho);
        let n = 200_000;
        let g: Vec<f64> = (0..n).map(|_| p.next_gain(&mut rng)).collect();
        let mean = g.iter().sum::<f64>() / n as f64;
        let var = g.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        let lag1 = g.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / ((n - 1) as f64 * var);
        (mean, var, lag1)
    }

    #[test]
    fn exponential_marginal_and_power_correlation() {
        // |H|² ~ Exp(1): mean 1, variance 1; the power correlation of a Gauss–Markov H is ρ².
        let (m, v, c) = moments(0.0);
        assert!((m - 1.0).abs() < 0.01 && (v - 1.0).abs() < 0.03 && c.abs() < 0.01, "{m} {v} {c}");
        let (m, v, c) = moments(0.9);
        assert!((m - 1.0).abs() < 0.05 && (v - 1.0).abs() < 0.1, "{m} {v}");
        assert!((c - 0.81).abs() < 0.02, "lag-1 power correlation {c}");
    }
}
