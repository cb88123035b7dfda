//! The emulator's encoder readings, drawn so that a session reproduces the in-process run of
//! the same seed.
//!
//! The in-process [`SimulatedPlant`](crate::SimulatedPlant) samples its encoders once at
//! construction and once at the end of every control period, each sample drawing one
//! standard normal per active roller (R1 first) from a ChaCha8 stream seeded with
//! [`SimulatedPlantConfig::seed`]:
//!
//! reading_i = q · round((θ_i + σ n_i)/q)      (θ: motor displacement, m; no rounding if q = 0).
//!
//! The emulator advances its plant many times per period (every tick, setpoint and poll), so
//! the plant's own sampling would consume that stream in another order. Instead the emulator's
//! plant runs noise-free and [`EncoderSampler`] applies the noise: draw k of the same stream
//! is in force from the k-th poll of the session (the PC polls once after the handshake, the
//! reading its estimator starts from, then once at the end of every period) until the next,
//! and every telemetry frame in between reads θ through it. Sample k on the wire thus carries
//! the noise of the in-process plant's sample k, and the two runs differ only by what the wire
//! adds: setpoints rounded to int16, counts rounded to integers, and the wall clock's timing.

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::control::plant::SimulatedPlantConfig;

/// Encoder noise and quantisation of an emulated robot, one draw per poll.
#[derive(Debug, Clone)]
pub struct EncoderSampler {
    rng: ChaCha8Rng,
    sigma: f64,
    step: f64,
    noise: DVector<f64>,
    polls: u64,
}

impl EncoderSampler {
    /// The sampler of a plant configured as `config` with `rollers` active rollers; the first
    /// draw (the in-process plant's construction-time sample) is taken here.
    pub fn new(config: &SimulatedPlantConfig, rollers: usize) -> Self {
        let mut s = Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            sigma: config.encoder_noise,
            step: config.encoder_step,
            noise: DVector::zeros(rollers),
            polls: 0,
        };
        s.draw();
        s
    }

    /// Draw the next noise vector (nothing is drawn when σ = 0, as in the plant).
    fn draw(&mut self) {
        if self.sigma > 0.0 {
            for n in self.noise.iter_mut() {
                *n = StandardNormal.sample(&mut self.rng);
            }
        }
    }

    /// A poll arrived: from the second poll on, a new draw is in force.
    pub fn poll(&mut self) {
        if self.polls > 0 {
            self.draw();
        }
        self.polls += 1;
    }

    /// The reading of roller `i` at motor displacement `motor` (m), with the draw in force.
    pub fn reading(&self, i: usize, motor: f64) -> f64 {
        // The same operations, in the same order, as the plant's own sampling.
        let mut reading = motor;
        if self.sigma > 0.0 {
            reading += self.sigma * self.noise[i];
        }
        if self.step > 0.0 {
            reading = (reading / self.step).round() * self.step;
        }
        reading
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::control::plant::{Plant, SimulatedPlant, SpeedFactor};

    /// The in-process plant is the reference: its k-th encoder sample equals the sampler's
    /// reading of the same motor displacements after k + 1 polls, bit for bit.
    #[test]
    fn the_sampler_reproduces_the_plants_encoder_samples() {
        let truss = truss_model::testbed_2d();
        for (sigma, step) in [(1e-4, 1e-4), (3e-4, 0.0), (0.0, 1e-4)] {
            let config = SimulatedPlantConfig {
                encoder_noise: sigma,
                encoder_step: step,
                motor_time_constant: 0.1,
                speed_factors: vec![SpeedFactor {
                    roller: 5,
                    factor: 0.66,
                }],
                seed: 17,
                ..SimulatedPlantConfig::default()
            };
            let mut plant = SimulatedPlant::new(&truss, config.clone()).unwrap();
            let m = truss.num_rollers();
            let mut sampler = EncoderSampler::new(&config, m);
            let mut differing = 0;
            for k in 0..12 {
                sampler.poll();
                for i in 0..m {
                    let want = plant.encoders()[i];
                    let got = sampler.reading(i, plant.motor_displacements()[i]);
                    assert_eq!(got, want, "σ {sigma}, q {step}, sample {k}, R{}", i + 1);
                    if sigma > 0.0 && got != plant.motor_displacements()[i] {
                        differing += 1;
                    }
                }
                let u = DVector::from_fn(m, |i, _| 0.01 * ((i + k) as f64).sin());
                plant.apply(&u, 0.5).unwrap();
            }
            // The noise is really there (a test of zeros against zeros would prove nothing).
            assert!(sigma == 0.0 || differing > 0);
        }
    }
}
