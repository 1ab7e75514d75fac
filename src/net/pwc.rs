//! The PWC-style model (after Sun et al., PWC-Net, CVPR 2018, made small for the CPU).
//!
//! Features: a shared pyramid of stride-2 3×3 convolutions (levels 1/2 … 1/2^L), each level
//! followed by more 3×3 convolutions, all with leaky ReLU. Decoding, from the coarsest level
//! down to level `finest` (1/8 by default): the coarser flow is upsampled (×2, vectors ×2), the
//! second frame's features are warped by it, a cost volume of radius r correlates them with the
//! first frame's, its soft-argmax (expected displacement at a learned inverse temperature β)
//! gives a first residual, and a small convolutional decoder maps [cost volume, first features,
//! upsampled flow, soft-argmax] to a correction: flow = up + softargmax + decoder. The
//! soft-argmax makes the untrained model already follow the cost volume's peak; measured: with
//! the decoder alone, 150 steps did not learn random translations at all (EPE 4.80 -> 4.78). The finest decoded flow is upsampled
//! bilinearly to full resolution; the solver adds the detail.

use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::net::layers::activation::{leaky_relu, leaky_relu_backward};
use crate::net::layers::conv::{Conv, ConvCache};
use crate::net::layers::correlation::{correlation, correlation_backward};
use crate::net::layers::softargmax::{softargmax, softargmax_backward};
use crate::net::layers::upsample::{upsample_flow, upsample_flow_backward};
use crate::net::layers::warp::{warp, warp_backward, WarpCache};
use crate::net::tensor::{concat, data, split, Tensor};
use crate::plane::Plane;
use data_synth::rng::Rng;
use serde::{Deserialize, Serialize};

/// Architecture of the model (stored with its weights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PwcConfig {
    /// Feature channels of levels 1 … L (level i has resolution 1/2^i).
    pub channels: Vec<usize>,
    /// 3×3 convolutions per feature level after the stride-2 one.
    pub extra_convs: usize,
    /// Search radius of the cost volume, in level pixels.
    pub radius: usize,
    /// Hidden widths of each level's flow decoder (a final convolution maps to 2 channels).
    pub decoder: Vec<usize>,
    /// Finest decoded level (its flow is upsampled to full resolution).
    pub finest: usize,
    /// Negative slope of the leaky ReLUs.
    #[serde(default = "default_slope")]
    pub slope: f32,
}

fn default_slope() -> f32 {
    0.1
}

impl Default for PwcConfig {
    fn default() -> Self {
        PwcConfig { channels: vec![12, 16, 32, 48, 64], extra_convs: 1, radius: 4, decoder: vec![32, 32, 16], finest: 3, slope: 0.1 }
    }
}

impl PwcConfig {
    /// Checks that the architecture is buildable.
    pub fn validate(&self) -> Result<()> {
        const MAX_WIDTH: usize = 1024;
        let l = self.channels.len();
        // Upper bounds far above any useful network, so that a corrupt or hostile config cannot
        // declare more parameters than memory holds (or than a usize counts).
        let wide = |c: &usize| *c > MAX_WIDTH;
        if l == 0 || self.finest == 0 || self.finest > l || self.channels.contains(&0) || self.decoder.contains(&0) || self.radius == 0 || l > 8 || !(self.slope > 0.0 && self.slope <= 1.0) || self.channels.iter().any(wide) || self.decoder.iter().any(wide) || self.decoder.len() > 16 || self.radius > 16 || self.extra_convs > 8 {
            return Err(Error::Invalid(format!("invalid network architecture {self:?}")));
        }
        Ok(())
    }
}

/// The model's layers (the parameters are a separate flat vector).
#[derive(Clone, Debug)]
pub struct Pwc {
    /// Its architecture.
    pub cfg: PwcConfig,
    /// Convolutions of feature level i (index i − 1): stride 2 first.
    pub features: Vec<Vec<Conv>>,
    /// Decoder convolutions of level i (index i − 1; empty for levels finer than `finest`).
    pub decoders: Vec<Vec<Conv>>,
    /// Offset of level i's soft-argmax β in the parameters (index i − 1).
    pub betas: Vec<Option<usize>>,
    /// Number of parameters.
    pub len: usize,
}

/// The record of one forward pass that the backward pass reads.
#[derive(Debug, Default)]
pub struct Tape {
    frames: [FeatureTape; 2],
    levels: Vec<DecoderTape>,
}

#[derive(Debug, Default)]
struct FeatureTape {
    /// Per level, per convolution: the cache and the (activated) output.
    convs: Vec<Vec<(ConvCache, Tensor)>>,
}

impl FeatureTape {
    /// The features of level i (the output of its last convolution).
    fn top(&self, i: usize) -> &Tensor {
        &self.convs[i - 1].last().expect("levels have convolutions").1
    }
}

#[derive(Debug, Default)]
struct DecoderTape {
    level: usize,
    up: Tensor,
    warp: WarpCache,
    warped: Tensor,
    corr_raw: Tensor,
    corr: Tensor,
    soft: Tensor,
    convs: Vec<(ConvCache, Tensor)>,
}

/// The flows of one forward pass.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// Flow of each decoded level (2 × h × w, in that level's pixels), coarsest first.
    pub levels: Vec<(usize, Tensor)>,
    /// The finest decoded flow at full resolution.
    pub flow: Flow,
}

/// Gradients arriving at the model's outputs.
#[derive(Clone, Debug, Default)]
pub struct OutputGrad {
    /// ∂L/∂(flow of level i), coarsest first, in the order of `Prediction::levels` (None: zero).
    pub levels: Vec<Option<Tensor>>,
    /// ∂L/∂(full-resolution flow).
    pub flow: Option<Flow>,
}

/// Zero-mean, unit-variance frame as a 1 × H × W tensor: gain and bias differences between
/// frames (and between datasets) do not reach the features.
fn standardise(p: &Plane) -> Tensor {
    let n = p.data.len() as f64;
    let mean = p.data.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = p.data.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    let inv = 1.0 / (var.sqrt() + 1e-3);
    Tensor::from_shape_vec((1, p.height, p.width), p.data.iter().map(|&x| ((x as f64 - mean) * inv) as f32).collect()).expect("plane size")
}

impl Pwc {
    /// The layers of `cfg`, with parameter offsets assigned in a fixed order.
    pub fn new(cfg: PwcConfig) -> Result<Self> {
        cfg.validate()?;
        let mut offset = 0;
        let mut take = |cin, cout, stride| {
            let c = Conv::new(cin, cout, 3, stride, offset);
            offset += c.len();
            c
        };
        let mut features = Vec::new();
        let mut cin = 1;
        for &c in &cfg.channels {
            let mut level = vec![take(cin, c, 2)];
            for _ in 0..cfg.extra_convs {
                level.push(take(c, c, 1));
            }
            features.push(level);
            cin = c;
        }
        let side = 2 * cfg.radius + 1;
        let mut decoders = vec![Vec::new(); cfg.channels.len()];
        let mut betas = vec![None; cfg.channels.len()];
        for i in cfg.finest..=cfg.channels.len() {
            let mut cin = side * side + cfg.channels[i - 1] + 4;
            for &h in &cfg.decoder {
                decoders[i - 1].push(take(cin, h, 1));
                cin = h;
            }
            decoders[i - 1].push(take(cin, 2, 1));
        }
        for b in betas.iter_mut().skip(cfg.finest - 1) {
            *b = Some(offset);
            offset += 1;
        }
        Ok(Pwc { cfg, features, decoders, betas, len: offset })
    }

    /// Number of levels L.
    pub fn depth(&self) -> usize {
        self.cfg.channels.len()
    }

    /// Smallest frame side the model accepts: the coarsest level, 1/2^L of the frame (sides
    /// ⌈n/2^L⌉), must be at least 2 pixels for the warp, so n ≥ 2^L + 1.
    pub fn min_side(&self) -> usize {
        (1 << self.depth()) + 1
    }

    /// Every convolution with a name (for the weights file), in parameter order.
    pub fn named_convs(&self) -> Vec<(String, &Conv)> {
        let mut out = Vec::new();
        for (i, level) in self.features.iter().enumerate() {
            for (j, c) in level.iter().enumerate() {
                out.push((format!("features.{}.{j}", i + 1), c));
            }
        }
        for (i, level) in self.decoders.iter().enumerate() {
            for (j, c) in level.iter().enumerate() {
                out.push((format!("decoder.{}.{j}", i + 1), c));
            }
        }
        out
    }

    /// Every parameter block with its name and stored shape, in parameter order: the
    /// convolutions' weights (cout × cin × k × k) and biases, then the soft-argmax βs.
    pub fn named_params(&self) -> Vec<(String, std::ops::Range<usize>, Vec<usize>)> {
        let mut out = Vec::new();
        for (name, c) in self.named_convs() {
            out.push((format!("{name}.weight"), c.weights(), vec![c.cout, c.cin, c.k, c.k]));
            out.push((format!("{name}.bias"), c.biases(), vec![c.cout]));
        }
        for (i, b) in self.betas.iter().enumerate() {
            if let Some(o) = b {
                out.push((format!("decoder.{}.beta", i + 1), *o..*o + 1, vec![1]));
            }
        }
        out
    }

    /// Initial inverse temperature of the soft-argmax.
    pub const BETA0: f32 = 10.0;

    /// He-initialised parameters (deterministic in `seed`); each decoder's last layer starts
    /// near zero so that an untrained model predicts the upsampled coarser flow.
    pub fn init(&self, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        let mut p = vec![0.0f32; self.len];
        let lasts: Vec<usize> = self.decoders.iter().filter_map(|d| d.last().map(|c| c.offset)).collect();
        for (_, c) in self.named_convs() {
            let fan_in = (c.cin * c.k * c.k) as f64;
            let gain = if lasts.contains(&c.offset) { 0.1 } else { (2.0f64 / 1.01).sqrt() };
            let std = gain / fan_in.sqrt();
            for w in &mut p[c.weights()] {
                *w = (rng.normal() * std) as f32;
            }
        }
        for o in self.betas.iter().flatten() {
            p[*o] = Self::BETA0;
        }
        p
    }

    fn check_frames(&self, params: &[f32], a: &Plane, b: &Plane) -> Result<()> {
        if params.len() != self.len {
            return Err(Error::Invalid(format!("the model has {} parameters, the weights {}", self.len, params.len())));
        }
        if (a.width, a.height) != (b.width, b.height) {
            return Err(Error::Invalid(format!("frames differ in size: {}x{} and {}x{}", a.width, a.height, b.width, b.height)));
        }
        if a.width < self.min_side() || a.height < self.min_side() {
            return Err(Error::Invalid(format!("frames of {}x{} are too small for the network: both sides must be at least {}", a.width, a.height, self.min_side())));
        }
        Ok(())
    }

    /// One convolution (and activation). When `record` is off the patch matrix goes back into
    /// `scratch` for the next layer instead of into the tape: inference then allocates no patch
    /// matrices after the first (measured: page faults on fresh 30 MB buffers were 12 % of the
    /// forward pass).
    fn conv(&self, c: &Conv, params: &[f32], x: &Tensor, activate: bool, record: bool, scratch: &mut ConvCache) -> (ConvCache, Tensor) {
        let mut y = if record { c.forward(params, x, scratch) } else { c.infer(params, x, &mut scratch.cols) };
        if activate {
            leaky_relu(&mut y, self.cfg.slope);
        }
        let cache = if record { std::mem::take(scratch) } else { ConvCache::default() };
        (cache, y)
    }

    fn features(&self, params: &[f32], img: &Plane, tape: &mut FeatureTape, record: bool) {
        let input = standardise(img);
        let mut scratch = ConvCache::default();
        tape.convs.clear();
        for (l, level) in self.features.iter().enumerate() {
            let mut recs: Vec<(ConvCache, Tensor)> = Vec::with_capacity(level.len());
            for c in level {
                // Input: this level's previous output, else the finer level's features (the frame at level 1).
                let x = match recs.last() {
                    Some((_, y)) => y,
                    None if l == 0 => &input,
                    None => tape.top(l),
                };
                let rec = self.conv(c, params, x, true, record, &mut scratch);
                recs.push(rec);
            }
            tape.convs.push(recs);
        }
    }

    /// The forward pass, keeping what the backward pass needs.
    pub fn forward(&self, params: &[f32], first: &Plane, second: &Plane) -> Result<(Prediction, Tape)> {
        self.run(params, first, second, true)
    }

    fn run(&self, params: &[f32], first: &Plane, second: &Plane, record: bool) -> Result<(Prediction, Tape)> {
        self.check_frames(params, first, second)?;
        let mut scratch = ConvCache::default();
        let mut tape = Tape::default();
        let [t1, t2] = &mut tape.frames;
        rayon::join(|| self.features(params, first, t1, record), || self.features(params, second, t2, record));
        let mut levels: Vec<(usize, Tensor)> = Vec::new();
        let mut decoded = Vec::new();
        for i in (self.cfg.finest..=self.depth()).rev() {
            let (f1, f2) = (tape.frames[0].top(i), tape.frames[1].top(i));
            let (_, h, w) = f1.dim();
            let up = match levels.last() {
                Some((_, f)) => upsample_flow(f, h, w),
                None => Tensor::zeros((2, h, w)),
            };
            let mut rec = DecoderTape { level: i, up, ..Default::default() };
            rec.warped = warp(f2, &rec.up, &mut rec.warp);
            rec.corr_raw = correlation(f1, &rec.warped, self.cfg.radius);
            rec.soft = softargmax(&rec.corr_raw, self.cfg.radius, params[self.betas[i - 1].expect("decoded level")]);
            rec.corr = rec.corr_raw.clone();
            leaky_relu(&mut rec.corr, self.cfg.slope);
            let input = concat(&[&rec.corr, f1, &rec.up, &rec.soft]);
            let convs = &self.decoders[i - 1];
            for (j, c) in convs.iter().enumerate() {
                let x = rec.convs.last().map(|r| &r.1).unwrap_or(&input);
                let r = self.conv(c, params, x, j + 1 < convs.len(), record, &mut scratch);
                rec.convs.push(r);
            }
            let out = &(&rec.up + &rec.soft) + &rec.convs.last().expect("decoders have convolutions").1;
            levels.push((i, out));
            decoded.push(rec);
        }
        tape.levels = decoded;
        let finest = &levels.last().expect("at least one decoded level").1;
        let full = upsample_flow(finest, first.height, first.width);
        let flow = Flow::from_vec(first.width, first.height, data(&full).to_vec());
        Ok((Prediction { levels, flow }, tape))
    }

    /// Full-resolution flow from `first` to `second`.
    pub fn infer(&self, params: &[f32], first: &Plane, second: &Plane) -> Result<Flow> {
        Ok(self.run(params, first, second, false)?.0.flow)
    }

    /// Backpropagates `grad` through the pass recorded in `tape`, adding ∂L/∂θ into `grads`.
    pub fn backward(&self, params: &[f32], tape: &Tape, grad: &OutputGrad, grads: &mut [f32]) {
        assert_eq!(grads.len(), self.len);
        let depth = self.depth();
        let zeros = |t: &FeatureTape| -> Vec<Tensor> { (1..=depth).map(|i| Tensor::zeros(t.top(i).dim())).collect() };
        let mut g_feat = [zeros(&tape.frames[0]), zeros(&tape.frames[1])];
        // Gradient arriving at each decoded level's output flow, coarsest first.
        let mut g_flow: Vec<Tensor> = tape.levels.iter().map(|r| Tensor::zeros(r.up.dim())).collect();
        for (g, given) in g_flow.iter_mut().zip(&grad.levels) {
            if let Some(t) = given {
                *g += t;
            }
        }
        if let Some(f) = &grad.flow {
            let last = g_flow.len() - 1;
            let (_, h, w) = g_flow[last].dim();
            let t = Tensor::from_shape_vec((2, f.height, f.width), f.data.clone()).expect("flow size");
            g_flow[last] += &upsample_flow_backward(&t, h, w);
        }
        let side = 2 * self.cfg.radius + 1;
        for k in (0..tape.levels.len()).rev() {
            let rec = &tape.levels[k];
            let i = rec.level;
            let (f1, f2) = (tape.frames[0].top(i), tape.frames[1].top(i));
            let mut g_up = g_flow[k].clone();
            let mut g = g_flow[k].clone();
            let convs = &self.decoders[i - 1];
            for j in (0..convs.len()).rev() {
                if j + 1 < convs.len() {
                    leaky_relu_backward(&rec.convs[j].1, &mut g, self.cfg.slope);
                }
                g = convs[j].backward(params, &rec.convs[j].0, &g, grads);
            }
            let parts = split(&g, &[side * side, f1.dim().0, 2, 2]);
            let [mut g_corr, g_f1, g_up_direct, g_soft_direct]: [Tensor; 4] = parts.try_into().expect("four parts");
            g_feat[0][i - 1] += &g_f1;
            g_up += &g_up_direct;
            let g_soft = &g_flow[k] + &g_soft_direct;
            let beta = self.betas[i - 1].expect("decoded level");
            let (g_corr_soft, g_beta) = softargmax_backward(&rec.corr_raw, self.cfg.radius, params[beta], &g_soft);
            grads[beta] += g_beta as f32;
            leaky_relu_backward(&rec.corr, &mut g_corr, self.cfg.slope);
            g_corr += &g_corr_soft;
            let (g_f1c, g_warped) = correlation_backward(f1, &rec.warped, self.cfg.radius, &g_corr);
            g_feat[0][i - 1] += &g_f1c;
            let (g_f2, g_up_warp) = warp_backward(f2, &rec.warp, &g_warped);
            g_feat[1][i - 1] += &g_f2;
            g_up += &g_up_warp;
            if i < depth {
                let (_, h, w) = g_flow[k - 1].dim();
                g_flow[k - 1] += &upsample_flow_backward(&g_up, h, w);
            }
        }
        // The two frames share the feature weights: their gradients add up.
        let [g1, g2] = g_feat;
        let mut acc1 = vec![0.0f32; self.len];
        let mut acc2 = vec![0.0f32; self.len];
        rayon::join(|| self.features_backward(params, &tape.frames[0], g1, &mut acc1), || self.features_backward(params, &tape.frames[1], g2, &mut acc2));
        for ((g, a), b) in grads.iter_mut().zip(&acc1).zip(&acc2) {
            *g += a + b;
        }
    }

    fn features_backward(&self, params: &[f32], tape: &FeatureTape, mut g_feat: Vec<Tensor>, grads: &mut [f32]) {
        for i in (0..self.depth()).rev() {
            let mut g = std::mem::take(&mut g_feat[i]);
            for j in (0..self.features[i].len()).rev() {
                let (cache, out) = &tape.convs[i][j];
                leaky_relu_backward(out, &mut g, self.cfg.slope);
                g = self.features[i][j].backward(params, cache, &g, grads);
            }
            if i > 0 {
                g_feat[i - 1] += &g;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny model so that every parameter can be perturbed. Its activations are linear
    /// (slope 1): a leaky ReLU's kink is crossed by almost every parameter perturbation of a
    /// whole network (measured: relative error 5e-3 to 3e-2 growing with h at slope 0.1), while
    /// each layer alone, the ReLU included, is checked at about 1e-5. What this test checks is
    /// the wiring: that every path (decoder, cost volume, warp, upsampling, shared features)
    /// is backpropagated.
    fn tiny() -> Pwc {
        Pwc::new(PwcConfig { channels: vec![3, 4, 4], extra_convs: 1, radius: 1, decoder: vec![4], finest: 2, slope: 1.0 }).unwrap()
    }

    fn frames(rng: &mut Rng, w: usize, h: usize) -> (Plane, Plane) {
        let f = |rng: &mut Rng| Plane::from_vec(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect());
        (f(rng), f(rng))
    }

    #[test]
    fn whole_model_gradient_matches_finite_differences() {
        // L = Σ r·flow_full + Σ r_l·flow_l over the full-resolution output and every decoded
        // level; every parameter is perturbed (central differences, Richardson, f64 sums).
        let net = tiny();
        let mut rng = Rng::new(21);
        let (a, b) = frames(&mut rng, 19, 17);
        let mut p = net.init(3);
        // Perturbed away from init, so that the biases and the flows (and the warps) are not zero.
        for w in p.iter_mut() {
            *w += (rng.uniform_in(-0.05, 0.05)) as f32;
        }
        let (pred, tape) = net.forward(&p, &a, &b).unwrap();
        let r_full: Vec<f32> = (0..pred.flow.data.len()).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
        let r_lv: Vec<Tensor> = pred.levels.iter().map(|(_, t)| Tensor::from_shape_fn(t.dim(), |_| rng.uniform_in(-1.0, 1.0) as f32)).collect();
        let loss = |p: &[f32]| -> f64 {
            let (pr, _) = net.forward(p, &a, &b).unwrap();
            let mut s: f64 = pr.flow.data.iter().zip(&r_full).map(|(&x, &y)| x as f64 * y as f64).sum();
            for ((_, t), r) in pr.levels.iter().zip(&r_lv) {
                s += data(t).iter().zip(data(r)).map(|(&x, &y)| x as f64 * y as f64).sum::<f64>();
            }
            s
        };
        let mut grads = vec![0.0f32; net.len];
        let og = OutputGrad { levels: r_lv.iter().cloned().map(Some).collect(), flow: Some(Flow::from_vec(19, 17, r_full.clone())) };
        net.backward(&p, &tape, &og, &mut grads);
        // Bilinear sampling has kinks at the grid lines; a component whose difference quotients
        // at h and h/2 disagree moved a sample across one, and is left out (at most 5 % may be).
        let h = 3e-3f32;
        let scale = (grads.iter().map(|&g| (g as f64).powi(2)).sum::<f64>() / net.len as f64).sqrt();
        let (mut num, mut den, mut skipped) = (0.0f64, 0.0f64, 0usize);
        let mut probe = p.clone();
        for j in 0..net.len {
            let mut d = |step: f32| {
                let x0 = probe[j];
                probe[j] = x0 + step;
                let lp = loss(&probe);
                probe[j] = x0 - step;
                let lm = loss(&probe);
                probe[j] = x0;
                (lp - lm) / ((x0 + step) as f64 - (x0 - step) as f64)
            };
            let (d1, d2) = (d(h), d(0.5 * h));
            if (d1 - d2).abs() > 1e-2 * (d2.abs() + scale) {
                skipped += 1;
                continue;
            }
            let fd = (4.0 * d2 - d1) / 3.0;
            num += (grads[j] as f64 - fd).powi(2);
            den += fd * fd;
        }
        let err = (num / den).sqrt();
        println!("whole model ({} parameters, {skipped} across a kink left out): relative gradient error {err:.2e}", net.len);
        assert!(den > 0.0);
        assert!(skipped * 20 <= net.len, "{skipped} of {} components crossed a kink", net.len);
        assert!(err < 1e-3, "{err:.2e}");
    }

    #[test]
    fn output_has_the_frame_size_and_bad_input_is_an_error() {
        let net = Pwc::new(PwcConfig::default()).unwrap();
        let p = net.init(1);
        let mut rng = Rng::new(2);
        let (a, b) = frames(&mut rng, 70, 45);
        let f = net.infer(&p, &a, &b).unwrap();
        assert_eq!((f.width, f.height), (70, 45));
        assert!(f.is_finite());
        let (c, d) = frames(&mut rng, 16, 16);
        assert!(net.infer(&p, &c, &d).is_err(), "too small");
        // The smallest frames accepted run (a 24×20 pair panicked in the warp when the bound was
        // a level short), and one pixel less is refused.
        let m = net.min_side();
        let (e, g) = frames(&mut rng, m, m);
        assert!(net.infer(&p, &e, &g).unwrap().is_finite(), "{m}x{m}");
        let (e, g) = frames(&mut rng, m, m - 1);
        assert!(net.infer(&p, &e, &g).is_err(), "{m}x{}", m - 1);
        assert!(net.infer(&p, &a, &c).is_err(), "sizes differ");
        assert!(net.infer(&p[1..], &a, &b).is_err(), "wrong weights");
    }
}
