//! `epiflow distill-data --pairs DIR --out DIR [--shard i/n] [--resume]`: the solver as a
//! teacher over a folder of unlabeled pairs or sequences (see `epiflow::train::teacher`).
//!
//! Each shard appends to its own manifest, `manifest-<i>-of-<n>.jsonl`, one line per finished
//! pair, flushed and synced after the pair's files were renamed into place: a killed shard
//! leaves at worst a torn last line, which readers skip and `--resume` redoes. Shards share
//! nothing, so N array-job tasks can run at once.

use super::init_args::InitArgs;
use super::solver_args::SolverArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use epiflow::io::atomic;
use epiflow::train::teacher::{discover, finished, label, manifest_line, manifest_name, shard};
use std::collections::HashSet;
use std::io::Write;
use std::path::PathBuf;

/// Parses "i/n".
fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or_else(|| format!("expected INDEX/COUNT, got {s:?}"))?;
    let i: usize = i.trim().parse().map_err(|_| format!("bad shard index in {s:?}"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("bad shard count in {s:?}"))?;
    if n == 0 || i >= n {
        return Err(format!("shard {s:?}: need 0 <= INDEX < COUNT"));
    }
    Ok((i, n))
}

/// Arguments of `distill-data`.
#[derive(Args, Debug)]
pub struct DistillDataArgs {
    /// Folder of unlabeled pairs or frame sequences (searched recursively).
    #[arg(long)]
    pub pairs: PathBuf,
    /// Output folder (flows, masks, confidence, manifests).
    #[arg(short, long, value_name = "DIR")]
    pub out: PathBuf,
    /// This process's shard, INDEX/COUNT (0-based), e.g. $SLURM_ARRAY_TASK_ID/16.
    #[arg(long, default_value = "0/1", value_parser = parse_shard)]
    pub shard: (usize, usize),
    /// Skip the pairs this shard's manifest already lists (after a kill or a partial run).
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    pub init: InitArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
}

pub fn run(a: &DistillDataArgs) -> Result<()> {
    let cfg = a.solver.config()?;
    let init = a.init.resolve()?;
    let initialiser = |f: &epiflow::plane::Plane, s: &epiflow::plane::Plane| init.flow(f, s);
    let (index, count) = a.shard;
    let all = discover(&a.pairs)?;
    if all.is_empty() {
        bail!("{}: no image pairs found", a.pairs.display());
    }
    let mine = shard(all, index, count);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let manifest = a.out.join(manifest_name(index, count));
    let kept = if a.resume { finished(&manifest, &a.out)? } else { Vec::new() };
    // Rewrite the manifest whole with the entries that stand, then append to it.
    let mut text = String::new();
    for e in &kept {
        text.push_str(&manifest_line(e));
        text.push('\n');
    }
    atomic::write_bytes(&manifest, text.as_bytes())?;
    let done: HashSet<String> = kept.iter().map(|e| e.id.clone()).collect();
    let order: Vec<String> = mine.iter().map(|p| p.id.clone()).collect();
    let todo: Vec<_> = mine.into_iter().filter(|p| !done.contains(&p.id)).collect();
    say!("shard {index}/{count}: {} pairs to label, {} already done", todo.len(), done.len());
    let mut file = std::fs::OpenOptions::new().append(true).open(&manifest).with_context(|| format!("opening {}", manifest.display()))?;
    let bar = super::verbosity::bar(todo.len() as u64, "{bar:40} {pos}/{len} pairs, {elapsed} (eta {eta}) {msg}");
    let mut failed: Vec<(String, String)> = Vec::new();
    for p in &todo {
        bar.set_message(p.id.clone());
        match label(p, &cfg, &initialiser, &a.out) {
            Ok(entry) => {
                writeln!(file, "{}", manifest_line(&entry))?;
                file.flush()?;
                file.sync_data()?;
            }
            Err(e) => {
                bar.suspend(|| eprintln!("error: {}: {e}", p.id));
                failed.push((p.id.clone(), e.to_string()));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    drop(file);
    if !kept.is_empty() {
        // A resumed run appended after the pairs it kept: the manifest is put back in the pairs'
        // order, as one run from the start writes it (the same bytes however often it stopped).
        let mut entries = finished(&manifest, &a.out)?;
        let position: std::collections::HashMap<&str, usize> = order.iter().enumerate().map(|(k, id)| (id.as_str(), k)).collect();
        entries.sort_by_key(|e| position.get(e.id.as_str()).copied().unwrap_or(usize::MAX));
        let text: String = entries.iter().map(|e| manifest_line(e) + "\n").collect();
        atomic::write_bytes(&manifest, text.as_bytes())?;
    }
    say!("shard {index}/{count}: labelled {} pairs, {} failed; manifest {}", todo.len() - failed.len(), failed.len(), manifest.display());
    if !failed.is_empty() {
        bail!("{} pairs failed (they are retried by --resume): first {}: {}", failed.len(), failed[0].0, failed[0].1);
    }
    Ok(())
}

