//! Adam (Kingma & Ba, 2015) over the flat parameter vector:
//!   m ← β₁m + (1−β₁)g,  v ← β₂v + (1−β₂)g²,  θ ← θ − η · m̂ / (√v̂ + ε),
//! with the bias corrections m̂ = m/(1−β₁ᵗ), v̂ = v/(1−β₂ᵗ).

/// Adam's state.
#[derive(Clone, Debug)]
pub struct Adam {
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
}

impl Adam {
    /// Fresh state for `n` parameters.
    pub fn new(n: usize) -> Self {
        Adam { m: vec![0.0; n], v: vec![0.0; n], t: 0, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }

    /// One update of `params` with gradient `g` and learning rate `lr`.
    pub fn step(&mut self, params: &mut [f32], g: &[f32], lr: f64) {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let step = (lr / c1) as f32;
        let (c2s, eps) = (c2.sqrt() as f32, self.eps as f32);
        for ((p, &g), (m, v)) in params.iter_mut().zip(g).zip(self.m.iter_mut().zip(self.v.iter_mut())) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step * *m / (v.sqrt() / c2s + eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_quadratic() {
        // f(θ) = Σ (θ_i − i)²: Adam must reach the minimum from 0.
        let mut p = vec![0.0f32; 5];
        let mut adam = Adam::new(5);
        for _ in 0..3000 {
            let g: Vec<f32> = p.iter().enumerate().map(|(i, &x)| 2.0 * (x - i as f32)).collect();
            adam.step(&mut p, &g, 0.05);
        }
        for (i, x) in p.iter().enumerate() {
            assert!((x - i as f32).abs() < 1e-2, "{p:?}");
        }
    }
}
