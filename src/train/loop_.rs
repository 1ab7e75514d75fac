//! The training loop: minibatches drawn deterministically from a source (pair index and
//! augmentation are functions of (seed, step, slot), so a resumed run repeats an uninterrupted
//! one), per-pair gradients computed in parallel and summed in a fixed order, global-norm
//! clipping, Adam with a cosine learning-rate schedule, and periodic checkpoints.

use super::adam::Adam;
use super::augment::Augment;
use super::objective::Objective;
use super::source::Source;
use crate::error::{Error, Result};
use crate::net::Pwc;
use data_synth::rng::Rng;
use progress::Bar;

/// The training's progress bar on stderr: indicatif's with the `cli` feature, nothing without.
mod progress {
    #[cfg(feature = "cli")]
    pub struct Bar(indicatif::ProgressBar);
    #[cfg(not(feature = "cli"))]
    pub struct Bar;

    impl Bar {
        #[cfg(feature = "cli")]
        pub fn new(shown: bool, len: u64, at: u64) -> Bar {
            let bar = if shown { indicatif::ProgressBar::new(len) } else { indicatif::ProgressBar::hidden() };
            if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} (eta {eta}) {msg}") {
                bar.set_style(style);
            }
            bar.set_position(at);
            Bar(bar)
        }
        #[cfg(not(feature = "cli"))]
        pub fn new(_shown: bool, _len: u64, _at: u64) -> Bar {
            Bar
        }
        pub fn step(&self, _message: String) {
            #[cfg(feature = "cli")]
            {
                self.0.inc(1);
                self.0.set_message(_message);
            }
        }
        pub fn println(&self, line: String) {
            #[cfg(feature = "cli")]
            self.0.suspend(|| eprintln!("{line}"));
            #[cfg(not(feature = "cli"))]
            eprintln!("{line}");
        }
        pub fn finish(&self) {
            #[cfg(feature = "cli")]
            self.0.finish_and_clear();
        }
    }
}
use rayon::prelude::*;
use std::time::Instant;

/// Settings of one training run.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Total steps (a resumed run continues up to it).
    pub steps: u64,
    /// Pairs per step.
    pub batch: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// Final learning rate (cosine decay from `lr`).
    pub lr_final: f64,
    /// Largest gradient norm (larger ones are scaled down).
    pub clip: f64,
    /// Seed of the pair order and of the augmentation.
    pub seed: u64,
    /// Augmentation.
    pub augment: Augment,
    /// Checkpoint every this many steps (0: never).
    pub checkpoint_every: u64,
    /// Draw a progress bar.
    pub progress: bool,
    /// Print a log line every this many steps (0: never).
    pub log_every: u64,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct TrainOutcome {
    /// Mean loss of each step taken.
    pub losses: Vec<f64>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Learning rate at `step`.
pub fn learning_rate(cfg: &TrainConfig, step: u64) -> f64 {
    let t = step as f64 / cfg.steps.max(1) as f64;
    cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1.0 + (std::f64::consts::PI * t).cos())
}

/// Largest batch: each slot holds a crop's activations and gradients (tens of MB at the default
/// crop), and past this a step takes minutes.
pub const MAX_BATCH: usize = 64;

/// Trains `params` from step `adam.t` up to `cfg.steps`; `checkpoint` is called every
/// `checkpoint_every` steps and at the end.
pub fn run(net: &Pwc, params: &mut [f32], adam: &mut Adam, source: &dyn Source, objective: &dyn Objective, cfg: &TrainConfig, checkpoint: &mut dyn FnMut(&[f32], &Adam) -> Result<()>) -> Result<TrainOutcome> {
    if cfg.batch == 0 || cfg.batch > MAX_BATCH {
        return Err(Error::Invalid(format!("the batch must be within 1..={MAX_BATCH}, got {}", cfg.batch)));
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return Err(Error::Invalid(format!("the learning rate must be a finite number > 0, got {}", cfg.lr)));
    }
    if !(cfg.lr_final.is_finite() && cfg.lr_final >= 0.0 && cfg.clip.is_finite() && cfg.clip > 0.0) {
        return Err(Error::Invalid(format!("the final learning rate must be finite and ≥ 0 and the clip finite and > 0, got {} and {}", cfg.lr_final, cfg.clip)));
    }
    if adam.t > cfg.steps {
        return Err(Error::Invalid(format!("the run is at step {}, past the {} steps asked", adam.t, cfg.steps)));
    }
    let t0 = Instant::now();
    let bar = Bar::new(cfg.progress, cfg.steps, adam.t);
    let mut out = TrainOutcome::default();
    let mut window = Vec::new();
    while adam.t < cfg.steps {
        let step = adam.t;
        let results = (0..cfg.batch as u64)
            .into_par_iter()
            .map(|slot| -> Result<(f64, Vec<f32>)> {
                let index = step * cfg.batch as u64 + slot;
                let pair = source.get(index)?;
                let mut rng = Rng::for_item(cfg.seed ^ 0xA06_3E47, index);
                let pair = cfg.augment.apply(&pair, &mut rng);
                let mut g = vec![0.0f32; net.len];
                let l = objective.loss(net, params, &pair, &mut g)?;
                Ok((l, g))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut grad = vec![0.0f64; net.len];
        let mut loss = 0.0;
        for (l, g) in &results {
            loss += l;
            grad.iter_mut().zip(g).for_each(|(a, &b)| *a += b as f64);
        }
        let inv = 1.0 / cfg.batch as f64;
        loss *= inv;
        if !loss.is_finite() {
            return Err(Error::Solver(format!("training diverged at step {step}: loss {loss}")));
        }
        let norm = grad.iter().map(|g| (g * inv).powi(2)).sum::<f64>().sqrt();
        let k = inv * if norm > cfg.clip { cfg.clip / norm } else { 1.0 };
        let g: Vec<f32> = grad.iter().map(|&x| (x * k) as f32).collect();
        adam.step(params, &g, learning_rate(cfg, step));
        out.losses.push(loss);
        window.push(loss);
        bar.step(format!("loss {loss:.4}"));
        if cfg.log_every > 0 && adam.t.is_multiple_of(cfg.log_every) {
            let mean = window.iter().sum::<f64>() / window.len() as f64;
            bar.println(format!("step {:>6}/{}  loss {mean:.4}  |g| {norm:.3}  lr {:.2e}  {:.0} s", adam.t, cfg.steps, learning_rate(cfg, step), t0.elapsed().as_secs_f64()));
            window.clear();
        }
        if cfg.checkpoint_every > 0 && adam.t.is_multiple_of(cfg.checkpoint_every) && adam.t < cfg.steps {
            checkpoint(params, adam)?;
        }
    }
    checkpoint(params, adam)?;
    bar.finish();
    out.seconds = t0.elapsed().as_secs_f64();
    Ok(out)
}
