//! The default model, compiled into the binary so that `refine --init net` works anywhere. How
//! it was trained (command, data, time) is in `models/MODEL_CARD.md` and in the file's metadata.

use crate::error::{Error, Result};
use crate::net::weights::{decode, Model};

/// The bytes of `models/pwc-default.safetensors`.
pub static DEFAULT_MODEL: &[u8] = include_bytes!("../../models/pwc-default.safetensors");

/// The default model.
pub fn default_model() -> Result<Model> {
    decode(DEFAULT_MODEL, &[]).map(|(m, _)| m).map_err(|e| Error::Invalid(format!("built-in model: {e}")))
}
