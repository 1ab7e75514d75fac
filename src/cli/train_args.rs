//! Flags shared by the training commands (`distill`, `train`, `adapt`), and the model file
//! handling they share: initial weights, checkpoints, `--resume`, provenance.

use anyhow::{bail, Context, Result};
use clap::Args;
use epiflow::net::weights::{self, Model};
use epiflow::net::{Pwc, PwcConfig};
use epiflow::train::adam::Adam;
use epiflow::train::augment::Augment;
use epiflow::train::TrainConfig;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Parses "WxH".
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("expected WIDTHxHEIGHT, got {s:?}"))?;
    let w: usize = w.parse().map_err(|_| format!("bad width in {s:?}"))?;
    let h: usize = h.parse().map_err(|_| format!("bad height in {s:?}"))?;
    if !(32..=4096).contains(&w) || !(32..=4096).contains(&h) {
        return Err(format!("{s:?}: sides must be within 32..=4096"));
    }
    Ok((w, h))
}

/// Optimiser and augmentation flags.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Output model (safetensors). Its checkpoint is kept beside it as <OUT>.ckpt.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Start from these weights instead of a fresh initialisation.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Continue from <OUT>.ckpt (weights, Adam state and step) if it exists.
    #[arg(long)]
    pub resume: bool,
    /// Total optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: u64,
    /// Pairs per step.
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Initial learning rate (cosine decay to --lr-final).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Final learning rate.
    #[arg(long, default_value_t = 1e-5)]
    pub lr_final: f64,
    /// Gradient-norm clipping threshold.
    #[arg(long, default_value_t = 10.0)]
    pub clip: f64,
    /// Training crop, WIDTHxHEIGHT.
    #[arg(long, default_value = "384x256", value_parser = parse_size)]
    pub crop: (usize, usize),
    /// Turn off flips and photometric jitter.
    #[arg(long)]
    pub no_augment: bool,
    /// Seed of the initial weights, the pair order and the augmentation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: u64,
    /// Steps between log lines on stderr (0: none).
    #[arg(long, default_value_t = 50)]
    pub log_every: u64,
}

impl TrainArgs {
    /// The loop's settings.
    pub fn config(&self) -> Result<TrainConfig> {
        if self.steps == 0 {
            bail!("--steps must be at least 1");
        }
        if !(1..=epiflow::train::loop_::MAX_BATCH).contains(&self.batch) {
            bail!("--batch must be within 1..={}, got {}", epiflow::train::loop_::MAX_BATCH, self.batch);
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!("--lr must be a finite number > 0, got {}", self.lr);
        }
        if !(self.lr_final.is_finite() && self.lr_final >= 0.0) {
            bail!("--lr-final must be a finite number ≥ 0, got {}", self.lr_final);
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            bail!("--clip must be a finite number > 0, got {}", self.clip);
        }
        let aug = !self.no_augment;
        Ok(TrainConfig {
            steps: self.steps,
            batch: self.batch,
            lr: self.lr,
            lr_final: self.lr_final,
            clip: self.clip,
            seed: self.seed,
            augment: Augment { crop: self.crop, hflip: aug, vflip: aug, photometric: aug },
            checkpoint_every: self.checkpoint_every,
            progress: true,
            log_every: self.log_every,
        })
    }

    /// Path of the checkpoint.
    pub fn checkpoint_path(&self) -> PathBuf {
        let mut s = self.out.as_os_str().to_owned();
        s.push(".ckpt");
        PathBuf::from(s)
    }

    /// The starting model and optimiser: from the checkpoint (--resume), from --init, or fresh.
    /// `objective` is this run's ([`epiflow::train::objective::Objective::describe`]): a
    /// checkpoint written under another (a `distill` checkpoint resumed by `train`) is refused.
    pub fn start(&self, objective: &str) -> Result<(Model, Adam)> {
        let ckpt = self.checkpoint_path();
        if self.resume && ckpt.exists() {
            let (model, extra) = weights::load_with(&ckpt, &["adam.m", "adam.v"]).with_context(|| "reading the checkpoint for --resume")?;
            let step: u64 = model.info.get("step").and_then(|s| s.parse().ok()).context("checkpoint has no step")?;
            match model.info.get("objective") {
                Some(o) if o == objective => {}
                Some(o) => bail!("{}: the checkpoint was trained with {o}, this run trains with {objective}; --resume continues only the same kind of run", ckpt.display()),
                None => bail!("{}: the checkpoint does not say what it was trained with; cannot resume it", ckpt.display()),
            }
            if step > self.steps {
                bail!("{}: the checkpoint is at step {step}, past --steps {}; give --steps {step} or more to continue it", ckpt.display(), self.steps);
            }
            let mut adam = Adam::new(model.net.len);
            match (&extra[0], &extra[1]) {
                (Some(m), Some(v)) if m.len() == model.net.len && v.len() == model.net.len => {
                    adam.m = m.clone();
                    adam.v = v.clone();
                }
                _ => bail!("{}: checkpoint has no Adam state", ckpt.display()),
            }
            adam.t = step;
            say!("resuming from {} at step {step}", ckpt.display());
            return Ok((model, adam));
        }
        let model = match &self.init {
            Some(p) => weights::load(p).with_context(|| format!("reading --init {}", p.display()))?,
            None => {
                let net = Pwc::new(PwcConfig::default())?;
                let params = net.init(self.seed);
                Model { net, params, info: HashMap::new() }
            }
        };
        let adam = Adam::new(model.net.len);
        Ok((model, adam))
    }
}

/// The command line that is running, for the model's provenance.
pub fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Saves a checkpoint (weights, Adam state, step) to `path`.
pub fn save_checkpoint(path: &Path, model: &Model, params: &[f32], adam: &Adam) -> Result<()> {
    let mut m = Model { net: model.net.clone(), params: params.to_vec(), info: model.info.clone() };
    m.info.insert("step".into(), adam.t.to_string());
    weights::save(path, &m, &[("adam.m", &adam.m), ("adam.v", &adam.v)])?;
    Ok(())
}
