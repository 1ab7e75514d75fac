//! Model files in the safetensors format: one f32 tensor per convolution weight
//! (`<name>.weight`, cout × cin × k × k) and bias (`<name>.bias`) and per soft-argmax β, the architecture as JSON in
//! the metadata (`config`), and free-form provenance (the training command, data, steps).
//! Written whole or not at all.

use crate::error::{Error, Result};
use crate::io::atomic;
use crate::net::pwc::{Pwc, PwcConfig};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;

/// A model and its parameters, as stored.
#[derive(Clone, Debug)]
pub struct Model {
    /// The layers.
    pub net: Pwc,
    /// The flat parameter vector.
    pub params: Vec<f32>,
    /// Provenance (metadata other than `config`).
    pub info: HashMap<String, String>,
}

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Serialises `model`, with `extra` named f32 vectors (an optimiser's state) beside the weights.
pub fn encode(model: &Model, extra: &[(&str, &[f32])]) -> Result<Vec<u8>> {
    let bad = |e: safetensors::SafeTensorError| Error::Invalid(format!("cannot encode the model: {e}"));
    let mut blobs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, range, shape) in model.net.named_params() {
        blobs.push((name, shape, bytes(&model.params[range])));
    }
    for (name, v) in extra {
        blobs.push((name.to_string(), vec![v.len()], bytes(v)));
    }
    let views = blobs.iter().map(|(n, s, b)| Ok((n.clone(), TensorView::new(Dtype::F32, s.clone(), b).map_err(bad)?))).collect::<Result<Vec<_>>>()?;
    let mut meta = model.info.clone();
    meta.insert("config".into(), serde_json::to_string(&model.net.cfg).map_err(|e| Error::Invalid(e.to_string()))?);
    meta.insert("format".into(), "epiflow-pwc".into());
    canonical(safetensors::serialize(views, Some(meta)).map_err(bad)?)
}

/// The same file with its JSON header's keys in sorted order. safetensors takes the metadata as a
/// HashMap, whose order changes from run to run, so the same weights and provenance were written
/// as different bytes. serde_json's map is ordered, so parsing and writing the header sorts it;
/// the tensors' offsets are relative to the data, which is kept as it is. The header is padded
/// with spaces to a multiple of 8 bytes, as safetensors pads it.
fn canonical(file: Vec<u8>) -> Result<Vec<u8>> {
    let bad = |e: String| Error::Invalid(format!("cannot encode the model: {e}"));
    let n = file.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize).ok_or_else(|| bad("no header".into()))?;
    let (header, data) = file[8..].split_at_checked(n).ok_or_else(|| bad("short header".into()))?;
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| bad(e.to_string()))?;
    let mut sorted = serde_json::to_vec(&value).map_err(|e| bad(e.to_string()))?;
    sorted.resize(sorted.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + sorted.len() + data.len());
    out.extend_from_slice(&(sorted.len() as u64).to_le_bytes());
    out.extend_from_slice(&sorted);
    out.extend_from_slice(data);
    Ok(out)
}

/// Writes `model` to `path` (temporary file + rename).
pub fn save(path: &Path, model: &Model, extra: &[(&str, &[f32])]) -> Result<()> {
    atomic::write_bytes(path, &encode(model, extra)?)
}

fn floats(view: &TensorView, name: &str) -> std::result::Result<Vec<f32>, String> {
    if view.dtype() != Dtype::F32 {
        return Err(format!("tensor {name} is {:?}, expected F32", view.dtype()));
    }
    Ok(view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

/// Optimiser tensors found beside the weights, in the order asked for (None: absent).
pub type Extras = Vec<Option<Vec<f32>>>;

/// Parses a model file's bytes; `extra` names optimiser tensors to return too (missing ones are None).
pub fn decode(buf: &[u8], extra: &[&str]) -> std::result::Result<(Model, Extras), String> {
    let (_, meta) = SafeTensors::read_metadata(buf).map_err(|e| format!("not a safetensors file: {e}"))?;
    let mut info = meta.metadata().clone().unwrap_or_default().into_iter().collect::<HashMap<String, String>>();
    let config = info.remove("config").ok_or("the file has no `config` metadata: not an epiflow model")?;
    let cfg: PwcConfig = serde_json::from_str(&config).map_err(|e| format!("bad `config` metadata: {e}"))?;
    let net = Pwc::new(cfg).map_err(|e| e.to_string())?;
    // Checked before the parameters are allocated: every one of them is 4 bytes of the file.
    if net.len.saturating_mul(4) > buf.len() {
        return Err(format!("the architecture has {} parameters, more than the file's {} bytes hold", net.len, buf.len()));
    }
    let st = SafeTensors::deserialize(buf).map_err(|e| format!("not a safetensors file: {e}"))?;
    let mut params = vec![0.0f32; net.len];
    for (key, range, shape) in net.named_params() {
        let view = st.tensor(&key).map_err(|_| format!("tensor {key} is missing"))?;
        if view.shape() != shape.as_slice() {
            return Err(format!("tensor {key} has shape {:?}, the architecture needs {shape:?}", view.shape()));
        }
        params[range].copy_from_slice(&floats(&view, &key)?);
    }
    if params.iter().any(|x| !x.is_finite()) {
        return Err("the weights contain non-finite values".into());
    }
    let extras = extra.iter().map(|n| st.tensor(n).ok().map(|v| floats(&v, n)).transpose()).collect::<std::result::Result<Vec<_>, _>>()?;
    info.remove("format");
    Ok((Model { net, params, info }, extras))
}

/// Reads a model file.
pub fn load(path: &Path) -> Result<Model> {
    Ok(load_with(path, &[])?.0)
}

/// Reads a model file and the named optimiser tensors.
pub fn load_with(path: &Path, extra: &[&str]) -> Result<(Model, Extras)> {
    let buf = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(&buf, extra).map_err(|m| Error::format(path, m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_bit_exactly_and_rejects_corruption() {
        let net = Pwc::new(PwcConfig::default()).unwrap();
        let params = net.init(5);
        let mut info = HashMap::new();
        info.insert("command".to_string(), "epiflow distill --synth".to_string());
        let model = Model { net, params, info };
        let m = vec![1.5f32, -2.0];
        let buf = encode(&model, &[("adam.m", &m)]).unwrap();
        let (back, extras) = decode(&buf, &["adam.m", "adam.v"]).unwrap();
        assert_eq!(back.net.cfg, model.net.cfg);
        assert_eq!(back.params.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), model.params.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
        assert_eq!(back.info.get("command").map(String::as_str), Some("epiflow distill --synth"));
        assert_eq!(extras[0].as_deref(), Some(&m[..]));
        assert!(extras[1].is_none());
        assert!(decode(&buf[..buf.len() / 2], &[]).is_err(), "truncated");
        assert!(decode(b"not a model", &[]).is_err());
        let bytes = (model.net.len * 4) as f64 / 1e6;
        assert!(bytes < 5.0, "weights are {bytes} MB");
    }

    /// The same weights and provenance give the same bytes, whatever order the provenance map
    /// iterates in (each map below hashes with its own random keys).
    #[test]
    fn the_same_model_encodes_to_the_same_bytes() {
        let net = Pwc::new(PwcConfig::default()).unwrap();
        let params = net.init(7);
        let encode_once = || {
            let info: HashMap<String, String> = (0..12).map(|k| (format!("key{k}"), format!("value {k}"))).collect();
            encode(&Model { net: net.clone(), params: params.clone(), info }, &[("adam.m", &[0.5f32, 1.0])]).unwrap()
        };
        let first = encode_once();
        for _ in 0..20 {
            assert!(encode_once() == first, "two encodings of one model differ");
        }
        let (back, _) = decode(&first, &[]).unwrap();
        assert_eq!(back.info.len(), 12);
        assert_eq!(back.info.get("key3").map(String::as_str), Some("value 3"));
        assert_eq!(u64::from_le_bytes(first[..8].try_into().unwrap()) % 8, 0, "header padded to 8 bytes");
    }
}
