//! `epiflow distill --data DIR --out model.safetensors` (the solver's pseudo-labels) or
//! `--synth` (data_synth's exact flow, supervised pre-training): trains the network on target
//! flows, masked by the teacher's confidence.

use epiflow::io::outputs::{Kind, Outputs};
use super::train_args::{command_line, parse_size, save_checkpoint, TrainArgs};
use anyhow::{bail, Result};
use clap::Args;
use epiflow::net::weights;
use epiflow::train::{self, Objective, Source, Supervised, SynthSource, TeacherSource};
use std::path::PathBuf;

/// Arguments of `distill`.
#[derive(Args, Debug)]
pub struct DistillArgs {
    /// Folders written by `epiflow distill-data` (all their shards' manifests are read).
    #[arg(long)]
    pub data: Vec<PathBuf>,
    #[command(flatten)]
    pub synth: SynthArgs,
    #[command(flatten)]
    pub train: TrainArgs,
}

/// On-the-fly data_synth scenes.
#[derive(Args, Debug, Clone)]
pub struct SynthArgs {
    /// Train on data_synth scenes generated on the fly (distill: with their exact flow).
    #[arg(long)]
    pub synth: bool,
    /// Size of the generated scenes.
    #[arg(long, default_value = "448x320", value_parser = parse_size)]
    pub synth_size: (usize, usize),
    /// Range of the per-scene motion scale of the generated scenes.
    #[arg(long, default_value_t = 0.3)]
    pub motion_min: f64,
    /// Range of the per-scene motion scale of the generated scenes.
    #[arg(long, default_value_t = 2.5)]
    pub motion_max: f64,
    /// Dead-leaves tiles (sharp-edged occluding discs) to texture about half of the generated
    /// scenes' surfaces with; 0: the procedural textures only.
    #[arg(long, default_value_t = 0)]
    pub synth_leaves: usize,
}

/// The data_synth source of `a`.
pub fn synth_source(a: &SynthArgs, seed: u64) -> Result<SynthSource> {
    if !(a.motion_min >= 0.0 && a.motion_max >= a.motion_min && a.motion_max.is_finite()) {
        bail!("--motion-min/--motion-max must be a non-negative, ordered range");
    }
    let mut config = data_synth::Config::default();
    config.scene.width = a.synth_size.0;
    config.scene.height = a.synth_size.1;
    let photos = super::synth::leaves_bank("--synth-leaves", a.synth_leaves, seed)?;
    Ok(SynthSource { config, seed, motion: (a.motion_min, a.motion_max), nuisances: 0.3, photos })
}

/// Trains with `objective` on `source`, writing checkpoints and the final model.
pub fn train_model(t: &TrainArgs, source: &dyn Source, objective: &dyn Objective) -> Result<()> {
    let cfg = t.config()?;
    // The model's path is checked before the first step, and the model written whole at the end.
    let inputs: Vec<&std::path::Path> = t.init.iter().map(|p| p.as_path()).collect();
    let mut outs = Outputs::plan(&inputs, &[("-o", t.out.as_path(), Kind::Model)])?;
    let (mut model, mut adam) = t.start(&objective.describe())?;
    model.info.insert("command".into(), command_line());
    model.info.insert("data".into(), source.describe());
    model.info.insert("objective".into(), objective.describe());
    model.info.insert("steps".into(), t.steps.to_string());
    model.info.insert("batch".into(), t.batch.to_string());
    model.info.insert("crop".into(), format!("{}x{}", t.crop.0, t.crop.1));
    model.info.remove("step");
    let mut params = model.params.clone();
    let ckpt = t.checkpoint_path();
    let snapshot = model.clone();
    let out = train::run(&model.net, &mut params, &mut adam, source, objective, &cfg, &mut |p, a| save_checkpoint(&ckpt, &snapshot, p, a).map_err(|e| epiflow::error::Error::Invalid(format!("{e:#}"))))?;
    model.params = params;
    let last = out.losses.iter().rev().take(50).copied().collect::<Vec<_>>();
    if !last.is_empty() {
        model.info.insert("final_loss".into(), format!("{:.5}", last.iter().sum::<f64>() / last.len() as f64));
    }
    outs.write(&t.out, &weights::encode(&model, &[])?)?;
    outs.commit()?;
    say!("{} steps in {:.0} s, wrote {}", out.losses.len(), out.seconds, t.out.display());
    Ok(())
}

pub fn run(a: &DistillArgs) -> Result<()> {
    let objective = Supervised::default();
    match (a.synth.synth, a.data.is_empty()) {
        (true, true) => train_model(&a.train, &synth_source(&a.synth, a.train.seed)?, &objective),
        (false, false) => {
            let source = TeacherSource::open(&a.data)?;
            train_model(&a.train, &source, &objective)
        }
        _ => bail!("give either --synth or one or more --data folders"),
    }
}



