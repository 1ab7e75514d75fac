//! Test-time adaptation: a copy of the network fine-tuned on the one pair at hand with the
//! unsupervised energy (the same terms the solver minimises), for a fixed number of Adam steps.

use super::adam::Adam;
use super::augment::Augment;
use super::loop_::{run, TrainConfig};
use super::objective::Unsupervised;
use super::source::{Pair, Source};
use crate::energy::EnergyParams;
use crate::error::Result;
use crate::net::weights::Model;
use crate::plane::Plane;

/// Settings of one adaptation.
#[derive(Clone, Debug)]
pub struct AdaptConfig {
    /// Adam steps.
    pub steps: u64,
    /// Learning rate (constant: the schedule is too short to decay). 1e-3 by measurement: on 9
    /// Chairs pairs, 50 steps from an early checkpoint took the network from 8.31 to 3.83 px
    /// mean EPE at 1e-3 and to 4.95 px at 1e-4.
    pub lr: f64,
    /// The energy.
    pub energy: EnergyParams,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        AdaptConfig { steps: 50, lr: 1e-3, energy: EnergyParams::default() }
    }
}

struct One(Pair);

impl Source for One {
    fn get(&self, _: u64) -> Result<Pair> {
        Ok(self.0.clone())
    }
    fn describe(&self) -> String {
        "the test pair".into()
    }
}

/// The adapted copy of `model` and the energy after each step.
pub fn adapt(model: &Model, first: &Plane, second: &Plane, cfg: &AdaptConfig) -> Result<(Model, Vec<f64>)> {
    crate::solver::check_inputs(first, second, None)?;
    let mut out = model.clone();
    if cfg.steps == 0 {
        return Ok((out, Vec::new()));
    }
    let source = One(Pair { first: first.clone(), second: second.clone(), target: None, weight: None });
    let objective = Unsupervised { energy: cfg.energy.clone() };
    let tc = TrainConfig {
        steps: cfg.steps,
        batch: 1,
        lr: cfg.lr,
        lr_final: cfg.lr,
        clip: 10.0,
        seed: 0,
        augment: Augment { crop: (first.width, first.height), hflip: false, vflip: false, photometric: false },
        checkpoint_every: 0,
        progress: false,
        log_every: 0,
    };
    let mut adam = Adam::new(out.net.len);
    let o = run(&out.net, &mut out.params, &mut adam, &source, &objective, &tc, &mut |_, _| Ok(()))?;
    Ok((out, o.losses))
}
