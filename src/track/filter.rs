//! One SIR particle filter: Brownian motion on (x, y, z), weighting by the caller's
//! likelihood, weighted-mean estimate, systematic resampling.

use glam::DVec3;
use rand::Rng;
use rand_distr::StandardNormal;

#[derive(Debug, Clone)]
pub struct ParticleFilter {
    pub particles: Vec<DVec3>,
    pub weights: Vec<f64>,
}

impl ParticleFilter {
    /// `count` particles at `position_m`, spread by `spread_m` per axis.
    pub fn new(position_m: DVec3, count: usize, spread_m: DVec3, rng: &mut impl Rng) -> Self {
        let particles = (0..count)
            .map(|_| position_m + gaussian3(rng) * spread_m)
            .collect();
        ParticleFilter {
            particles,
            weights: vec![1.0 / count.max(1) as f64; count],
        }
    }

    /// Brownian motion: adds independent Gaussian noise with `sigma_m` per axis.
    pub fn propagate(&mut self, sigma_m: DVec3, z_range_m: [f64; 2], rng: &mut impl Rng) {
        for p in &mut self.particles {
            *p += gaussian3(rng) * sigma_m;
            p.z = p.z.clamp(z_range_m[0], z_range_m[1]);
        }
    }

    /// Normalises the weights; returns false (and resets them to uniform) when they sum
    /// to zero or are not finite.
    pub fn normalise(&mut self) -> bool {
        let total: f64 = self.weights.iter().sum();
        let n = self.weights.len().max(1) as f64;
        if !(total.is_finite() && total > 0.0) {
            self.weights.fill(1.0 / n);
            return false;
        }
        for w in &mut self.weights {
            *w /= total;
        }
        true
    }

    /// Weighted mean of the particles (weights normalised).
    pub fn mean(&self) -> DVec3 {
        self.particles
            .iter()
            .zip(&self.weights)
            .fold(DVec3::ZERO, |acc, (p, w)| acc + *p * *w)
    }

    /// Systematic resampling to `count` particles: one uniform draw, `count` evenly spaced
    /// pointers into the cumulative weights. Weights become uniform.
    pub fn resample(&mut self, count: usize, rng: &mut impl Rng) {
        if count == 0 || self.particles.is_empty() {
            self.particles.clear();
            self.weights.clear();
            return;
        }
        let step = 1.0 / count as f64;
        let mut pointer = rng.random::<f64>() * step;
        let mut out = Vec::with_capacity(count);
        let mut cumulative = self.weights[0];
        let mut i = 0;
        for _ in 0..count {
            while pointer > cumulative && i + 1 < self.particles.len() {
                i += 1;
                cumulative += self.weights[i];
            }
            out.push(self.particles[i]);
            pointer += step;
        }
        self.particles = out;
        self.weights = vec![step; count];
    }
}

fn gaussian3(rng: &mut impl Rng) -> DVec3 {
    DVec3::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn systematic_resampling_keeps_proportions() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut f = ParticleFilter {
            particles: vec![DVec3::X, DVec3::Y, DVec3::Z, DVec3::ONE],
            weights: vec![0.5, 0.25, 0.25, 0.0],
        };
        f.resample(1000, &mut rng);
        let count = |p: DVec3| f.particles.iter().filter(|q| **q == p).count();
        // Systematic resampling is exact to within one copy.
        assert!((count(DVec3::X) as i64 - 500).abs() <= 1);
        assert!((count(DVec3::Y) as i64 - 250).abs() <= 1);
        assert_eq!(count(DVec3::ONE), 0);
    }

    #[test]
    fn mean_of_weighted_particles() {
        let mut f = ParticleFilter {
            particles: vec![DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0)],
            weights: vec![3.0, 1.0],
        };
        assert!(f.normalise());
        assert!((f.mean().x - 0.5).abs() < 1e-12);
    }
}
