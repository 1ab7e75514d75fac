//! `epiflow eval`: refine every pair of the benchmark layouts under a data root and score it
//! (EPE, EPE-noc, Fl-all, AE, seconds), as a table and as JSON; `--out-dir` keeps the `.flo`
//! outputs (`<stem>.flo` and `times.json`) so `peers.py --flo-dir` can score the same files.

use super::init_args::{Init, InitArgs};
use super::solver_args::SolverArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use epiflow::eval::datasets::{self, Pair};
use epiflow::eval::metrics::{frame_split, median, score, sparsification, Scores, Sparsification};
use epiflow::io::outputs::{Kind, Outputs};
use epiflow::io::{atomic, flo};
use epiflow::solver;
use epiflow::train::adapt::{adapt, AdaptConfig};
use epiflow::train::teacher::confidence;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Data root holding the benchmark folders (Middlebury, Sintel, KITTI, Chairs, data_synth
    /// layouts), or the EPIFLOW_DATA environment variable.
    #[arg(long, env = "EPIFLOW_DATA", value_name = "DIR")]
    pub data: PathBuf,
    /// Only the pairs whose id matches this pattern (`*` and `?` wildcards; several separated
    /// by commas), e.g. 'middlebury/*'.
    #[arg(long = "only", alias = "pairs", value_name = "PATTERN")]
    pub pairs: Option<String>,
    /// Keep the flows here as `<stem>.flo`, with `times.json`.
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// With --out-dir: also each flow's colour-wheel picture with its key (`<stem>_viz.png`) and
    /// its end-point error against the truth (`<stem>_err.png`: black 0, red, yellow, white at
    /// --max-error px and beyond; blue-gray where the truth is unknown).
    #[arg(long, requires = "out_dir")]
    pub viz: bool,
    /// The error at which `<stem>_err.png` saturates, in pixels.
    #[arg(long, default_value_t = 5.0, value_name = "PX")]
    pub max_error: f32,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Only list the pairs found (id and the two frames, one pair a line, on stdout).
    #[arg(long, conflicts_with_all = ["json", "out_dir"])]
    pub list: bool,
    #[command(flatten)]
    pub init: InitArgs,
    /// Start each pair from `DIR/<stem>.flo` (for example another method's flows, as
    /// `peers.py --save-flo` writes them): the solver as a refiner of other flows. `--init gt`
    /// instead starts each pair from its own ground truth (invalid pixels from zero), which
    /// bounds what any initialiser can give this energy.
    #[arg(long, conflicts_with = "adapt_steps")]
    pub init_dir: Option<PathBuf>,
    /// Score the initial flow itself (the network alone with --init net), without the solver.
    #[arg(long)]
    pub no_refine: bool,
    /// Test-time adaptation: fine-tune a copy of the network on each pair for this many steps
    /// before predicting (with --init net).
    #[arg(long, default_value_t = 0)]
    pub adapt_steps: u64,
    /// Learning rate of the adaptation.
    #[arg(long, default_value_t = 1e-3)]
    pub adapt_lr: f64,
    /// Also score the teacher's confidence map (`distill-data`'s confidence.png) by its
    /// sparsification curve: AUSE, and the EPE of the most confident half against the oracle's.
    /// Solves the backward flow at the finest level too, so the times include it.
    #[arg(long)]
    pub confidence: bool,
    #[command(flatten)]
    pub solver: SolverArgs,
}

/// Result of one pair.
#[derive(Serialize)]
struct Row {
    id: String,
    group: String,
    width: usize,
    height: usize,
    all: Option<Scores>,
    noc: Option<Scores>,
    /// The valid pixels whose true target leaves the frame, and those whose target stays in it.
    out_of_frame: Option<Scores>,
    in_frame: Option<Scores>,
    seconds: f64,
    /// Scores of the solver's starting flow (the network's, after adaptation if any).
    init: Option<Scores>,
    /// Seconds spent on the starting flow (network and adaptation).
    init_seconds: f64,
    /// What `--rematch` did.
    #[serde(skip_serializing_if = "Option::is_none")]
    rematch: Option<solver::RematchReport>,
    /// How the teacher's confidence ranks the errors (with `--confidence`).
    #[serde(skip_serializing_if = "Option::is_none")]
    confidence: Option<Sparsification>,
}

pub use epiflow::io::sequence::wildcard;

fn selected(pairs: Vec<Pair>, pattern: &Option<String>) -> Vec<Pair> {
    match pattern {
        None => pairs,
        Some(p) => pairs.into_iter().filter(|x| p.split(',').any(|q| wildcard(q.trim(), &x.id))).collect(),
    }
}

fn fmt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into())
}

/// `--calib auto`: the rectified F for stereo pairs, the `scene.json` beside data_synth frames.
fn auto_calib(p: &Pair) -> Result<String> {
    if matches!(p.gt, datasets::GroundTruth::Disparity(_)) {
        return Ok("rectified".into());
    }
    let scene = p.frame1.with_file_name("scene.json");
    if scene.is_file() {
        return Ok(scene.to_string_lossy().into_owned());
    }
    bail!("{}: --calib auto knows no calibration for this pair", p.id)
}

/// Where each pair's starting flow comes from.
enum Start {
    /// One initialiser for every pair (`--init net|zero|FILE`), the network adapted to each pair
    /// first with `--adapt-steps`.
    Shared(Init),
    /// `--init gt`: the pair's ground truth.
    GroundTruth,
    /// `--init-dir DIR`: `DIR/<stem>.flo`.
    Dir(PathBuf),
}

impl Start {
    fn resolve(a: &EvalArgs) -> Result<Start> {
        if let (Some(m), true) = (&a.init.model, a.init_dir.is_some() || a.init.name() == "gt") {
            bail!("--model {} is used only with --init net", m.display());
        }
        match (&a.init_dir, a.init.name()) {
            (Some(_), i) if i != "net" => bail!("--init-dir gives each pair's start; drop --init {i}"),
            (Some(d), _) if !d.is_dir() => bail!("--init-dir {}: not a folder", d.display()),
            (Some(d), _) => Ok(Start::Dir(d.clone())),
            (None, "gt") if a.adapt_steps > 0 => bail!("--adapt-steps adapts the network; it does not apply to --init gt"),
            (None, "gt") => Ok(Start::GroundTruth),
            (None, _) => Ok(Start::Shared(a.init.resolve()?)),
        }
    }

    /// The start of pair `p` (None: from zero).
    fn flow(&self, a: &EvalArgs, p: &Pair, l: &datasets::Loaded, cfg: &epiflow::solver::RefineConfig) -> Result<Option<epiflow::flow::Flow>> {
        Ok(match self {
            Start::Shared(Init::Network(m)) if a.adapt_steps > 0 => {
                let ac = AdaptConfig { steps: a.adapt_steps, lr: a.adapt_lr, energy: cfg.energy.clone() };
                let (adapted, _) = adapt(m, &l.first, &l.second, &ac)?;
                Init::Network(Box::new(adapted)).flow(&l.first, &l.second)?
            }
            Start::Shared(init) => init.flow(&l.first, &l.second)?,
            Start::GroundTruth => {
                // Zero where the truth is not known (KITTI's sparse pixels, Middlebury's unknowns).
                let mut f = l.gt.clone();
                let (u, v) = f.planes_mut();
                for ((u, v), &ok) in u.iter_mut().zip(v.iter_mut()).zip(&l.valid) {
                    if !ok || !u.is_finite() || !v.is_finite() {
                        (*u, *v) = (0.0, 0.0);
                    }
                }
                Some(f)
            }
            Start::Dir(d) => {
                let f = d.join(format!("{}.flo", p.stem()));
                Some(flo::read(&f).with_context(|| format!("{}: reading its start {}", p.id, f.display()))?)
            }
        })
    }
}

/// The configuration for one pair (differs from the shared one only with `--calib auto`).
fn pair_config(a: &EvalArgs, p: &Pair) -> Result<epiflow::solver::RefineConfig> {
    if a.solver.calib.as_deref() == Some("auto") {
        let mut s = a.solver.clone();
        s.calib = Some(auto_calib(p)?);
        return Ok(s.config()?);
    }
    Ok(a.solver.config()?)
}

pub fn run(a: &EvalArgs) -> Result<()> {
    let mut probe = a.solver.clone();
    if probe.calib.as_deref() == Some("auto") {
        probe.calib = Some("rectified".into());
    }
    let cfg = probe.config()?;
    cfg.validate()?;
    if a.confidence && a.no_refine {
        bail!("--confidence scores the solver's confidence map; it needs the solver (drop --no-refine)");
    }
    if !(a.max_error.is_finite() && a.max_error > 0.0) {
        bail!("--max-error must be a positive number of pixels, got {}", a.max_error);
    }
    // The JSON output is checked before any pair is solved, and written whole at the end.
    let mut outs = match &a.json {
        Some(j) => Some(Outputs::plan(&[], &[("--json", j.as_path(), Kind::Json)])?),
        None => None,
    };
    if let Some(d) = a.out_dir.as_ref().filter(|d| d.exists() && !d.is_dir()) {
        bail!("--out-dir {}: not a folder", d.display());
    }
    let pairs = selected(datasets::discover(&a.data)?, &a.pairs);
    if pairs.is_empty() {
        match &a.pairs {
            Some(p) => bail!("no pairs under {} match --only {p}", a.data.display()),
            None => bail!("no pairs found under {}", a.data.display()),
        }
    }
    if a.list {
        for p in &pairs {
            println!("{}\t{}\t{}", p.id, p.frame1.display(), p.frame2.display());
        }
        return Ok(());
    }
    if let Some(d) = &a.out_dir {
        std::fs::create_dir_all(d)?;
    }
    let start_from = Start::resolve(a)?;
    let bar = super::verbosity::bar(pairs.len() as u64, "{bar:30} {pos}/{len} {msg} [{elapsed} < {eta}]");
    let mut rows = Vec::new();
    let mut times = BTreeMap::new();
    for p in &pairs {
        bar.set_message(p.id.clone());
        let l = datasets::load(p)?;
        let t = Instant::now();
        let mut cfg = pair_config(a, p)?;
        cfg.backward |= a.confidence;
        let start = start_from.flow(a, p, &l, &cfg)?;
        let init_seconds = t.elapsed().as_secs_f64();
        if let Some(f) = start.as_ref().filter(|f| (f.width, f.height) != (l.first.width, l.first.height)) {
            bail!("{}: the start is {}x{}, the frames are {}x{}", p.id, f.width, f.height, l.first.width, l.first.height);
        }
        let init_scores = start.as_ref().and_then(|f| score(f, &l.gt, &l.valid, l.noc.as_deref()).0);
        let (flow, backward, rematch) = match (a.no_refine, start) {
            (true, Some(f)) => (f, None, None),
            (true, None) => (epiflow::flow::Flow::zeros(l.first.width, l.first.height), None, None),
            (false, s) => {
                let r = solver::refine_owned(&l.first, &l.second, &cfg, s).with_context(|| p.id.clone())?;
                (r.forward, Some(r.backward), r.report.rematch)
            }
        };
        let seconds = t.elapsed().as_secs_f64();
        let confidence = match (a.confidence, &backward) {
            (true, Some(b)) => sparsification(&flow, &l.gt, &l.valid, &confidence(&l.first, &l.second, &flow, b)),
            _ => None,
        };
        let (all, noc) = score(&flow, &l.gt, &l.valid, l.noc.as_deref());
        let (out, inside) = frame_split(&l.gt, &l.valid);
        let (out_of_frame, in_frame) = (score(&flow, &l.gt, &out, None).0, score(&flow, &l.gt, &inside, None).0);
        if let Some(d) = &a.out_dir {
            flo::write(&d.join(format!("{}.flo", p.stem())), &flow)?;
            if a.viz {
                let scale = epiflow::viz::max_magnitude(&l.gt);
                atomic::write_bytes(&d.join(format!("{}_viz.png", p.stem())), &super::pair_args::picture(&flow, Some(scale), true)?)?;
                let err = epiflow::viz::error_map(&flow, &l.gt, &l.valid, a.max_error);
                atomic::write_bytes(&d.join(format!("{}_err.png", p.stem())), &epiflow::io::image::encode_png(&err)?)?;
            }
        }
        times.insert(p.stem(), seconds);
        rows.push(Row { id: p.id.clone(), group: p.group(), width: l.first.width, height: l.first.height, all, noc, out_of_frame, in_frame, seconds, init: init_scores, init_seconds, rematch, confidence });
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("| pair | size | EPE | EPE-noc | Fl-all % | AE ° | s | start EPE | start s |\n|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {}x{} | {} | {} | {} | {} | {:.3} | {} | {:.3} |",
            r.id,
            r.width,
            r.height,
            fmt(r.all.map(|s| s.epe)),
            fmt(r.noc.map(|s| s.epe)),
            fmt(r.all.map(|s| s.fl)),
            fmt(r.all.map(|s| s.ae)),
            r.seconds,
            fmt(r.init.map(|s| s.epe)),
            r.init_seconds
        );
    }
    // A root that holds only pair folders (a data_synth output) is one group, not one per pair.
    if rows.iter().all(|r| !r.id.contains('/')) && rows.len() > 1 {
        rows.iter_mut().for_each(|r| r.group = "(root)".into());
    }
    let mut groups: BTreeMap<String, Vec<&Row>> = BTreeMap::new();
    rows.iter().for_each(|r| groups.entry(r.group.clone()).or_default().push(r));
    println!("\n| group | pairs | mean EPE | mean EPE-noc | mean Fl-all % | median s | start: mean EPE | start: median s |\n|---|---|---|---|---|---|---|---|");
    let mut summary = BTreeMap::new();
    let mut frame_rows = Vec::new();
    for (g, rs) in &groups {
        let mean = |f: &dyn Fn(&Row) -> Option<f64>| -> Option<f64> {
            let v: Vec<f64> = rs.iter().filter_map(|r| f(r)).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let epe = mean(&|r| r.all.map(|s| s.epe));
        let noc = mean(&|r| r.noc.map(|s| s.epe));
        let fl = mean(&|r| r.all.map(|s| s.fl));
        let med = median(&rs.iter().map(|r| r.seconds).collect::<Vec<_>>()).unwrap_or(f64::NAN);
        let init_epe = mean(&|r| r.init.map(|s| s.epe));
        let imed = median(&rs.iter().map(|r| r.init_seconds).collect::<Vec<_>>()).unwrap_or(f64::NAN);
        // Pooled over the group's pixels (a pair with a few out-of-frame pixels weighs little).
        let pooled = |f: fn(&Row) -> Option<Scores>| {
            let (sum, n) = rs.iter().filter_map(|r| f(r)).fold((0.0, 0), |(s, n), x| (s + x.epe * x.count as f64, n + x.count));
            (n > 0).then(|| sum / n as f64)
        };
        let (epe_out, epe_in) = (pooled(|r| r.out_of_frame), pooled(|r| r.in_frame));
        let out_share = {
            let (o, v) = rs.iter().fold((0, 0), |(o, v), r| (o + r.out_of_frame.map_or(0, |s| s.count), v + r.all.map_or(0, |s| s.count)));
            (v > 0).then(|| 100.0 * o as f64 / v as f64)
        };
        println!("| {g} | {} | {} | {} | {} | {med:.3} | {} | {imed:.3} |", rs.len(), fmt(epe), fmt(noc), fmt(fl), fmt(init_epe));
        summary.insert(g.clone(), serde_json::json!({"pairs": rs.len(), "epe": epe, "epe_noc": noc, "fl": fl, "median_seconds": med, "start_epe": init_epe, "start_median_seconds": imed, "epe_out_of_frame": epe_out, "epe_in_frame": epe_in, "out_of_frame_percent": out_share}));
        frame_rows.push(format!("| {g} | {} | {} | {} |", fmt(out_share), fmt(epe_out), fmt(epe_in)));
    }
    println!("\n| group | % of valid pixels whose target leaves the frame | their EPE (pooled) | EPE of the rest (pooled) |\n|---|---|---|---|\n{}", frame_rows.join("\n"));
    // What the re-match did over the run: its cost is the second solves, its gain the kept ones.
    let reports: Vec<&solver::RematchReport> = rows.iter().filter_map(|r| r.rematch.as_ref()).collect();
    if !reports.is_empty() {
        let again = reports.iter().filter(|m| m.solved_again).count();
        let kept: Vec<&str> = rows.iter().filter(|r| r.rematch.as_ref().is_some_and(|m| m.taken)).map(|r| r.id.as_str()).collect();
        let fused = reports.iter().filter(|m| m.fusion.is_some()).count();
        let at_join = reports.iter().filter(|m| m.taken_at_join).count();
        let fused_at_join = reports.iter().filter(|m| m.fused_at_join).count();
        println!("\nre-match: second solve on {again} of {} pairs, kept whole on {} ({at_join} at the join level){}, fused with the first on {fused} ({fused_at_join} at the join level)", reports.len(), kept.len(), if kept.is_empty() { String::new() } else { format!(": {}", kept.join(", ")) });
    }
    if a.confidence {
        println!("\n| group | pairs | AUSE | EPE of the most confident half | oracle's half | EPE |\n|---|---|---|---|---|---|");
        for (g, rs) in &groups {
            let c: Vec<Sparsification> = rs.iter().filter_map(|r| r.confidence).collect();
            let mean = |f: fn(&Sparsification) -> f64| (!c.is_empty()).then(|| c.iter().map(f).sum::<f64>() / c.len() as f64);
            println!("| {g} | {} | {} | {} | {} | {} |", c.len(), fmt(mean(|s| s.ause)), fmt(mean(|s| s.epe_half)), fmt(mean(|s| s.oracle_half)), fmt(mean(|s| s.epe)));
            if let Some(e) = summary.get_mut(g) {
                e["confidence"] = serde_json::json!({"ause": mean(|s| s.ause), "epe_half": mean(|s| s.epe_half), "oracle_half": mean(|s| s.oracle_half)});
            }
        }
    }
    if let Some(d) = &a.out_dir {
        atomic::write_bytes(&d.join("times.json"), serde_json::to_string_pretty(&times)?.as_bytes())?;
    }
    if let (Some(j), Some(mut outs)) = (&a.json, outs.take()) {
        let doc = serde_json::json!({"config": cfg, "init": a.init.name(), "init_dir": a.init_dir, "no_refine": a.no_refine, "confidence": a.confidence, "adapt_steps": a.adapt_steps, "threads": rayon::current_num_threads(), "pairs": rows, "groups": summary});
        outs.write(j, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        outs.commit()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::wildcard;

    #[test]
    fn wildcards() {
        assert!(wildcard("middlebury/*", "middlebury/Grove2"));
        assert!(wildcard("*Grove?", "middlebury/Grove3"));
        assert!(!wildcard("sintel/*", "middlebury/Grove2"));
        assert!(wildcard("*", ""));
    }
}
