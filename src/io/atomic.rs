//! Whole-or-nothing file output: write to a temporary file in the target's folder, flush and sync,
//! then rename over the target. A crash or an error leaves the old file (or none), never half a file.
//!
//! Temporaries are named `.NAME.epiflow-tmp<PID>` beside their target `NAME`, so that a later run
//! writing the same target recognises one left by a run that was killed (its process is gone)
//! and removes it ([`sweep`]).

use crate::error::{Error, Result};
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// What a temporary's name holds between the target's name and the process id.
const TAG: &str = ".epiflow-tmp";
/// The same for a target moved aside while its replacement is renamed in.
const OLD_TAG: &str = ".epiflow-old";

/// `path`'s sibling under which this process moves it aside.
pub fn aside_path(path: &Path) -> PathBuf {
    with_tag(path, &format!("{OLD_TAG}{}", std::process::id()))
}

/// Writes the bytes produced by `fill` to `path` atomically.
pub fn write_with(path: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    sweep(path);
    let tmp = temp_path(path);
    let result = fill_file(&tmp, fill).and_then(|()| fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Creates (or truncates) `tmp`, fills it, flushes and syncs it.
pub(crate) fn fill_file(tmp: &Path, fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> std::io::Result<()> {
    let file = File::create(tmp)?;
    let mut w = BufWriter::new(file);
    fill(&mut w)?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// This process's temporary for `path`: `.NAME.epiflow-tmp<PID>` in the same folder (a rename
/// within one folder is atomic; across file systems it is not).
pub fn temp_path(path: &Path) -> PathBuf {
    with_tag(path, &format!("{TAG}{}", std::process::id()))
}

/// `path`'s sibling `.NAME<suffix>`.
fn with_tag(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = format!(".{name}{suffix}");
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(tmp),
        _ => PathBuf::from(tmp),
    }
}

/// A folder written whole: its files go unsynced into a hidden temporary sibling of the target
/// ([`temp_path`]), and [`TempFolder::commit`] syncs them all, then renames the folder into place.
/// Filling and committing are separate so that a producer can hand the syncs to another thread
/// and go on computing while the disk catches up. Dropped uncommitted, the temporary is removed.
pub struct TempFolder {
    tmp: PathBuf,
    target: PathBuf,
    files: Vec<PathBuf>,
    committed: bool,
}

impl TempFolder {
    /// An empty temporary folder for `target` (a stale one of this process is replaced).
    pub fn new(target: &Path) -> Result<Self> {
        let tmp = temp_path(target);
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        }
        fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        Ok(TempFolder { tmp, target: target.to_path_buf(), files: Vec::new(), committed: false })
    }

    /// Writes `bytes` as the file `name` (a relative path; its folders are made) of the folder.
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<()> {
        let path = self.tmp.join(name);
        if let Some(parent) = path.parent() {
            fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        fs::write(&path, bytes).map_err(|e| Error::io(self.target.join(name), e))?;
        self.files.push(path);
        Ok(())
    }

    /// Syncs every file and folder written, then renames the folder to its target. A folder
    /// already there is moved aside first and removed after, so the target is at every moment
    /// either the old folder or the new one.
    pub fn commit(mut self) -> Result<()> {
        let mut folders = std::collections::BTreeSet::new();
        for f in &self.files {
            File::open(f).and_then(|h| h.sync_all()).map_err(|e| Error::io(f, e))?;
            folders.extend(f.parent().map(Path::to_path_buf));
        }
        for d in &folders {
            // A folder's entries are durable once the folder itself is synced (POSIX); where a
            // folder cannot be opened for it (not on Linux), the rename still orders the writes.
            if let Ok(h) = File::open(d) {
                let _ = h.sync_all();
            }
        }
        let target = &self.target;
        if target.exists() {
            let old = aside_path(target);
            fs::rename(target, &old).map_err(|e| Error::io(target, e))?;
            if let Err(e) = fs::rename(&self.tmp, target) {
                // The old folder goes back: the target is never left absent by a failed commit.
                let _ = fs::rename(&old, target);
                return Err(Error::io(target, e));
            }
            let _ = fs::remove_dir_all(&old);
        } else {
            fs::rename(&self.tmp, target).map_err(|e| Error::io(target, e))?;
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempFolder {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

/// The process id in a temporary's name `.NAME<tag><PID>` (either tag), if it is one.
fn temporary_pid(name: &str) -> Option<u32> {
    let n = name.strip_prefix('.')?;
    let (k, tag) = [TAG, OLD_TAG].iter().filter_map(|t| n.find(t).map(|k| (k, t))).min()?;
    n[k + tag.len()..].parse().ok()
}

/// Removes the temporaries in the folder `root` itself that runs which no longer exist left
/// behind (see [`sweep`]), reading the folder once; with `deep`, in every folder under it too.
fn sweep_entries(root: &Path, deep: bool) {
    let Ok(entries) = fs::read_dir(root) else { return };
    for e in entries.flatten() {
        let p = e.path();
        match temporary_pid(&e.file_name().to_string_lossy()) {
            Some(pid) if pid != std::process::id() && process_gone(pid) => {
                let _ = if p.is_dir() { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
            }
            Some(_) => {}
            None if deep && e.file_type().is_ok_and(|t| t.is_dir()) => sweep_entries(&p, true),
            None => {}
        }
    }
}

/// Removes the temporaries in the folder `root` itself (not below it) that runs which no longer
/// exist left behind, reading the folder once.
pub fn sweep_folder(root: &Path) {
    sweep_entries(root, false);
}

/// Removes, in `root` and in every folder under it, the temporaries that runs which no longer
/// exist left behind (see [`sweep`]): what a distributed run tidies when its workers were killed.
pub fn sweep_tree(root: &Path) {
    sweep_entries(root, true);
}

/// Removes the temporaries of `path` (files or folders, new ones and old ones moved aside) that
/// runs which no longer exist left behind. One of a process that still runs is left alone, and so is every one where it cannot
/// be told whether its process runs (no `/proc`).
pub fn sweep(path: &Path) {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else { return };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let prefixes = [format!(".{name}{TAG}"), format!(".{name}{OLD_TAG}")];
    let Ok(entries) = fs::read_dir(&dir) else { return };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = prefixes.iter().find_map(|x| file.strip_prefix(x.as_str())).and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && process_gone(pid) {
            let p = e.path();
            let _ = if p.is_dir() { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
        }
    }
}

#[cfg(target_os = "linux")]
fn process_gone(pid: u32) -> bool {
    Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{pid}")).exists()
}

#[cfg(not(target_os = "linux"))]
fn process_gone(_pid: u32) -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder appears whole or not at all: dropped uncommitted it leaves nothing, committed it
    /// replaces the old folder with exactly the new files.
    #[test]
    fn temp_folder_is_whole_or_absent() {
        let dir = std::env::temp_dir().join(format!("epiflow-folder-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("pair");
        {
            let mut f = TempFolder::new(&target).unwrap();
            f.write("a.bin", b"first").unwrap();
        }
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0, "an uncommitted folder was left");
        let mut f = TempFolder::new(&target).unwrap();
        f.write("a.bin", b"old").unwrap();
        f.write("sub/b.bin", b"old b").unwrap();
        f.commit().unwrap();
        let mut f = TempFolder::new(&target).unwrap();
        f.write("a.bin", b"new").unwrap();
        assert_eq!(fs::read(target.join("a.bin")).unwrap(), b"old", "the old folder changed before the commit");
        f.commit().unwrap();
        assert_eq!(fs::read(target.join("a.bin")).unwrap(), b"new");
        assert!(!target.join("sub").exists(), "the old folder's files survived the replacement");
        let names: Vec<_> = fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("pair")], "temporaries left beside the folder");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn failed_write_leaves_no_file() {
        let dir = std::env::temp_dir().join(format!("epiflow-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.bin");
        let r = write_with(&target, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("boom"))
        });
        assert!(r.is_err());
        assert!(!target.exists());
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0, "temporary file left behind");
        write_bytes(&target, b"whole").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"whole");
        fs::remove_dir_all(&dir).unwrap();
    }

    /// A temporary of a process that is gone is removed by the next write of its target; one of
    /// a live process (this one's parent) and other files are kept.
    #[test]
    fn stale_temporaries_are_swept() {
        let dir = std::env::temp_dir().join(format!("epiflow-sweep-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("flow.flo");
        // pid_max is at most 2^22 on Linux: this process id cannot exist.
        let dead = with_tag(&target, &format!("{TAG}{}", 1u32 << 30));
        let live = with_tag(&target, &format!("{TAG}{}", std::os::unix::process::parent_id()));
        let other = dir.join(".other.flo.epiflow-tmp99999999");
        for p in [&dead, &live, &other] {
            fs::write(p, b"x").unwrap();
        }
        write_bytes(&target, b"whole").unwrap();
        assert!(!dead.exists(), "a dead run's temporary was kept");
        assert!(live.exists() && other.exists());
        fs::remove_dir_all(&dir).unwrap();
    }

    /// Every folder of a tree is swept: the dead runs' temporaries go, a live one's and the
    /// outputs stay.
    #[test]
    fn a_tree_is_swept_to_its_leaves() {
        let root = std::env::temp_dir().join(format!("epiflow-sweep-tree-{}", std::process::id()));
        let deep = root.join("a/b");
        fs::create_dir_all(&deep).unwrap();
        let dead = |dir: &Path, name: &str| with_tag(&dir.join(name), &format!("{TAG}{}", 1u32 << 30));
        let (d1, d2) = (dead(&root, "x.flo"), dead(&deep, "occ.png"));
        let gone_dir = with_tag(&root.join("000001"), &format!("{TAG}{}", 1u32 << 30));
        let live = with_tag(&deep.join("y.flo"), &format!("{TAG}{}", std::os::unix::process::parent_id()));
        fs::create_dir_all(&gone_dir).unwrap();
        for p in [&d1, &d2, &live, &deep.join("kept.flo")] {
            fs::write(p, b"x").unwrap();
        }
        sweep_tree(&root);
        assert!(!d1.exists() && !d2.exists() && !gone_dir.exists(), "a dead run's temporary was kept");
        assert!(live.exists() && deep.join("kept.flo").exists());
        fs::remove_dir_all(&root).unwrap();
    }
}
