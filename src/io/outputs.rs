//! One command's output files as one transaction.
//!
//! [`Outputs::plan`] checks every output path before any work starts: its extension is one its
//! kind knows, its folder exists and takes a new file, it is not one of the inputs (through any
//! spelling or link), and no two outputs name the same file. It then creates each output's
//! temporary beside its target, which proves the folder writable. The command writes each output
//! into its temporary ([`Outputs::write`]); [`Outputs::commit`] renames them all into place
//! once every one is written. Until then no existing file is touched: an error, a kill or a full
//! disk leaves the old files (or none), and the temporaries are removed (by `Drop`, or by the
//! next run that writes the same target, see [`atomic::sweep`]).
//!
//! The renames themselves are not one atomic step across several files: a target that already
//! exists is first moved aside, and if a later rename fails the moved files are put back.

use super::atomic;
use crate::error::{Error, Result};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What an output holds, which fixes the extensions it may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A flow field: `.flo`, KITTI `.png` or `.npy`.
    Flow,
    /// An 8-bit picture or mask: `.png`.
    Png,
    /// A JSON document: `.json`.
    Json,
    /// Network weights: `.safetensors`.
    Model,
}

impl Kind {
    fn extensions(self) -> &'static [&'static str] {
        match self {
            Kind::Flow => &["flo", "png", "npy"],
            Kind::Png => &["png"],
            Kind::Json => &["json"],
            Kind::Model => &["safetensors"],
        }
    }
}

/// Checks that `path`'s extension fits `kind` (`flag` names the option in the message).
pub fn check_extension(flag: &str, path: &Path, kind: Kind) -> Result<()> {
    let known = kind.extensions();
    let list = known.iter().map(|e| format!(".{e}")).collect::<Vec<_>>().join(", ");
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()) {
        Some(e) if known.contains(&e.as_str()) => Ok(()),
        Some(e) => Err(Error::Invalid(format!("{flag} {}: unknown extension '.{e}' (use {list})", path.display()))),
        None => Err(Error::Invalid(format!("{flag} {}: the name has no extension (use {list})", path.display()))),
    }
}

/// The file a path names, for comparing: the canonical path of an existing file, else the
/// canonical folder joined with the name (the folder must exist).
fn identity(flag: &str, path: &Path) -> Result<PathBuf> {
    if let Ok(p) = fs::canonicalize(path) {
        return Ok(p);
    }
    let name = path.file_name().ok_or_else(|| Error::Invalid(format!("{flag} {}: not a file name", path.display())))?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = fs::canonicalize(parent).map_err(|_| Error::Invalid(format!("{flag} {}: the folder {} does not exist", path.display(), parent.display())))?;
    if !dir.is_dir() {
        return Err(Error::Invalid(format!("{flag} {}: {} is not a folder", path.display(), parent.display())));
    }
    Ok(dir.join(name))
}

/// The outputs of one command, planned and then written together.
#[derive(Debug)]
pub struct Outputs {
    /// (flag, target as given, its temporary, written yet).
    files: Vec<(String, PathBuf, PathBuf, bool)>,
}

impl Outputs {
    /// Checks every output (`(flag, path, kind)`) against the inputs and against each other, and
    /// reserves a temporary beside each. Nothing existing is modified.
    pub fn plan(inputs: &[&Path], outputs: &[(&str, &Path, Kind)]) -> Result<Outputs> {
        let mut seen: Vec<(PathBuf, &str)> = Vec::new();
        for p in inputs {
            if let Ok(c) = fs::canonicalize(p) {
                seen.push((c, "input"));
            }
        }
        let mut planned = Outputs { files: Vec::new() };
        for &(flag, path, kind) in outputs {
            check_extension(flag, path, kind)?;
            let id = identity(flag, path)?;
            if let Some((_, other)) = seen.iter().find(|(s, _)| *s == id) {
                return Err(Error::Invalid(if *other == "input" {
                    format!("{flag} {}: that file is an input; refusing to overwrite it", path.display())
                } else {
                    format!("{flag} {}: the same file as {other}; give each output its own name", path.display())
                }));
            }
            if id.is_dir() {
                return Err(Error::Invalid(format!("{flag} {}: is a folder", path.display())));
            }
            seen.push((id, flag));
            atomic::sweep(path);
            let tmp = atomic::temp_path(path);
            fs::File::create(&tmp).map_err(|e| Error::Invalid(format!("{flag} {}: cannot write in its folder: {e}", path.display())))?;
            planned.files.push((flag.to_string(), path.to_path_buf(), tmp, false));
        }
        Ok(planned)
    }

    fn slot(&mut self, path: &Path) -> Result<&mut (String, PathBuf, PathBuf, bool)> {
        self.files
            .iter_mut()
            .find(|f| f.1 == path)
            .ok_or_else(|| Error::Invalid(format!("{}: not a planned output", path.display())))
    }

    /// Writes one planned output's bytes into its temporary (the target is not touched yet).
    pub fn write_with(&mut self, path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
        let slot = self.slot(path)?;
        atomic::fill_file(&slot.2, fill).map_err(|e| Error::io(path, e))?;
        slot.3 = true;
        Ok(())
    }

    /// Writes one planned output's bytes into its temporary.
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.write_with(path, |w| w.write_all(bytes))
    }

    /// Renames every output into place. Every planned output must have been written.
    pub fn commit(mut self) -> Result<()> {
        if let Some((flag, path, ..)) = self.files.iter().find(|f| !f.3) {
            return Err(Error::Invalid(format!("{flag} {}: planned but never written", path.display())));
        }
        // Existing targets are moved aside first, so that a failed rename can put them back.
        let mut aside: Vec<(PathBuf, PathBuf)> = Vec::new();
        let mut placed: Vec<PathBuf> = Vec::new();
        let result = (|| -> std::io::Result<()> {
            for (_, target, ..) in &self.files {
                if target.exists() {
                    let old = atomic::aside_path(target);
                    fs::rename(target, &old)?;
                    aside.push((old, target.clone()));
                }
            }
            for (_, target, tmp, _) in &self.files {
                fs::rename(tmp, target)?;
                placed.push(target.clone());
            }
            Ok(())
        })();
        match result {
            Ok(()) => {
                for (old, _) in &aside {
                    let _ = fs::remove_file(old);
                }
                self.files.clear();
                Ok(())
            }
            Err(e) => {
                for p in &placed {
                    let _ = fs::remove_file(p);
                }
                for (old, target) in &aside {
                    let _ = fs::rename(old, target);
                }
                let which = self.files.first().map(|f| f.1.clone()).unwrap_or_default();
                Err(Error::io(which, e))
            }
        }
    }
}

impl Drop for Outputs {
    fn drop(&mut self) {
        for (_, _, tmp, _) in &self.files {
            let _ = fs::remove_file(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("epiflow-outputs-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn refuses_inputs_duplicates_missing_folders_and_unknown_extensions() {
        let d = dir("refuse");
        let input = d.join("a.png");
        fs::write(&input, b"frame").unwrap();
        let flo = d.join("o.flo");
        let err = |r: Result<Outputs>| r.unwrap_err().to_string();
        assert!(err(Outputs::plan(&[&input], &[("-o", &input, Kind::Flow)])).contains("is an input"));
        // Another spelling of the same input.
        let other = d.join(".").join("a.png");
        assert!(err(Outputs::plan(&[&input], &[("--viz", &other, Kind::Png)])).contains("is an input"));
        assert!(err(Outputs::plan(&[], &[("-o", &flo, Kind::Flow), ("--backward", &flo, Kind::Flow)])).contains("same file as -o"));
        assert!(err(Outputs::plan(&[], &[("-o", &d.join("missing/o.flo"), Kind::Flow)])).contains("does not exist"));
        assert!(err(Outputs::plan(&[], &[("-o", &d.join("o.txt"), Kind::Flow)])).contains("unknown extension '.txt'"));
        assert!(err(Outputs::plan(&[], &[("-o", &d.join("o"), Kind::Flow)])).contains("no extension"));
        assert!(err(Outputs::plan(&[], &[("--viz", &d.join("v.jpg"), Kind::Png)])).contains("use .png"));
        // Nothing was left behind by the refusals, and the input is intact.
        let names: Vec<_> = fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.png")]);
        assert_eq!(fs::read(&input).unwrap(), b"frame");
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn outputs_appear_together_or_not_at_all() {
        let d = dir("commit");
        let (a, b) = (d.join("a.flo"), d.join("b.json"));
        fs::write(&a, b"old").unwrap();
        // Dropped before the commit: the old file stands, no temporary is left.
        {
            let mut o = Outputs::plan(&[], &[("-o", &a, Kind::Flow), ("--report", &b, Kind::Json)]).unwrap();
            o.write(&a, b"new").unwrap();
        }
        assert_eq!(fs::read(&a).unwrap(), b"old");
        assert!(!b.exists());
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        // A commit with an output never written fails and replaces nothing.
        let mut o = Outputs::plan(&[], &[("-o", &a, Kind::Flow), ("--report", &b, Kind::Json)]).unwrap();
        o.write(&a, b"new").unwrap();
        assert!(o.commit().unwrap_err().to_string().contains("never written"));
        assert_eq!(fs::read(&a).unwrap(), b"old");
        assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
        // Both written: both in place.
        let mut o = Outputs::plan(&[], &[("-o", &a, Kind::Flow), ("--report", &b, Kind::Json)]).unwrap();
        o.write(&a, b"new").unwrap();
        o.write(&b, b"{}").unwrap();
        o.commit().unwrap();
        assert_eq!((fs::read(&a).unwrap(), fs::read(&b).unwrap()), (b"new".to_vec(), b"{}".to_vec()));
        assert_eq!(fs::read_dir(&d).unwrap().count(), 2);
        fs::remove_dir_all(&d).unwrap();
    }
}
