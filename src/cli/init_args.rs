//! Where the solver's initial flow comes from: `--init net|zero|FILE` and `--model`.

use anyhow::{Context, Result};
use clap::Args;
use epiflow::flow::Flow;
use epiflow::io;
use epiflow::net::default_model::default_model;
use epiflow::net::weights::{self, Model};
use epiflow::plane::Plane;
use std::path::PathBuf;
use std::time::Instant;

/// Initial-flow flags.
#[derive(Args, Debug, Clone)]
pub struct InitArgs {
    /// Where the solve starts: `net` (the network's prediction), `zero`, or a flow file (.flo,
    /// KITTI .png, .npy; its unknown vectors start from zero) [default: net].
    #[arg(long, value_name = "net|zero|FILE", help_heading = "Start")]
    pub init: Option<String>,
    /// Network weights for --init net [default: the built-in model].
    #[arg(long, value_name = "MODEL.safetensors", help_heading = "Start")]
    pub model: Option<PathBuf>,
}

/// A resolved initialiser: the library's [`epiflow::Start`].
pub use epiflow::Start as Init;

impl InitArgs {
    /// The initialiser asked for (`net` when none was).
    pub fn name(&self) -> &str {
        self.init.as_deref().unwrap_or("net")
    }

    /// The files the flags read (the model, a start flow), which no output may overwrite.
    pub fn inputs(&self) -> Vec<&std::path::Path> {
        let file = self.init.as_deref().filter(|i| !["net", "zero", "gt"].contains(i)).map(std::path::Path::new);
        self.model.as_deref().into_iter().chain(file).collect()
    }

    /// Whether the user gave either flag.
    pub fn given(&self) -> bool {
        self.init.is_some() || self.model.is_some()
    }

    /// Loads the model or the flow file once.
    pub fn resolve(&self) -> Result<Init> {
        if let (Some(m), false) = (&self.model, self.name() == "net") {
            anyhow::bail!("--model {} is used only with --init net, not with --init {}", m.display(), self.name());
        }
        match self.name() {
            "zero" => Ok(Init::Zero),
            "net" => Ok(Init::Network(Box::new(self.model()?))),
            "gt" => anyhow::bail!("--init gt starts each pair from its ground truth, which only `eval` has"),
            path => Ok(Init::Flow(io::read_flow(std::path::Path::new(path)).with_context(|| format!("reading --init {path}"))?.0)),
        }
    }

    /// The model of --model, or the built-in one.
    pub fn model(&self) -> Result<Model> {
        load_model(self.model.as_deref())
    }
}

/// The model file at `path`, or the built-in model.
pub fn load_model(path: Option<&std::path::Path>) -> Result<Model> {
    Ok(match path {
        Some(p) => weights::load(p)?,
        None => default_model()?,
    })
}

/// The start for a pair and the seconds it took (None: from zero).
pub fn timed(init: &Init, first: &Plane, second: &Plane) -> Result<(Option<Flow>, f64)> {
    let t0 = Instant::now();
    let f = init.flow(first, second)?;
    Ok((f, t0.elapsed().as_secs_f64()))
}
