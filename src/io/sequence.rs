//! Which files of a folder are the frames of one sequence, and in what order.
//!
//! The rule: a frame is an image file (`.png`, `.jpg`, `.jpeg`, `.ppm`, `.pgm`; hidden files are
//! not) whose name holds a number. Its name splits at its last run of digits into a prefix, the
//! number and a suffix (`frame_0007.png`: `frame_`, 7, `.png`). The frames of a sequence share
//! the prefix and the suffix; in a folder, the sequence is the largest such group. A tie goes to
//! the group whose suffix is the extension alone, then to the first pattern in name order. The
//! frames are ordered by their number. So Middlebury's `frame10.png`, `frame11.png` form a
//! sequence and `frame10_color.png` is not paired with `frame10.png`.

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Whether the file's extension is one of the frame formats.
pub fn is_frame_file(p: &Path) -> bool {
    let hidden = p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'));
    let ext = p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    !hidden && matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg" | "ppm" | "pgm"))
}

/// (prefix, number, suffix) of a file name at its last run of digits.
fn split(name: &str) -> Option<(String, u128, String)> {
    let bytes = name.as_bytes();
    let end = bytes.iter().rposition(|b| b.is_ascii_digit())? + 1;
    let start = bytes[..end].iter().rposition(|b| !b.is_ascii_digit()).map_or(0, |i| i + 1);
    let number = name[start..end].parse().ok()?;
    Some((name[..start].to_string(), number, name[end..].to_string()))
}

/// The frames among `files` by the module's rule, in order (the files may come from several
/// folders only if their names alone tell them apart).
pub fn frames_in(files: &[PathBuf]) -> Vec<PathBuf> {
    // (prefix, suffix) → the group's (number, name, path).
    type Groups = BTreeMap<(String, String), Vec<(u128, String, PathBuf)>>;
    let mut groups: Groups = BTreeMap::new();
    for p in files.iter().filter(|p| is_frame_file(p)) {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some((prefix, number, suffix)) = split(&name) {
            groups.entry((prefix, suffix)).or_default().push((number, name, p.clone()));
        }
    }
    let bare = |suffix: &str| suffix.starts_with('.') && !suffix[1..].contains(|c: char| !c.is_ascii_alphanumeric());
    let best = groups.into_iter().max_by(|(ka, a), (kb, b)| {
        a.len().cmp(&b.len()).then(bare(&ka.1).cmp(&bare(&kb.1))).then(kb.cmp(ka))
    });
    let mut frames = best.map(|(_, v)| v).unwrap_or_default();
    frames.sort();
    frames.into_iter().map(|(_, _, p)| p).collect()
}

/// The frames of the folder `dir` (see the module's rule).
pub fn frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let files = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect::<Vec<_>>();
    Ok(frames_in(&files))
}

/// `*`/`?` wildcard match of a whole name.
pub fn wildcard(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    let (mut pi, mut ti, mut star, mut mark) = (0, 0, None, 0);
    while ti < t.len() {
        if pi < p.len() && (p[pi] == '?' || p[pi] == t[ti]) {
            pi += 1;
            ti += 1;
        } else if pi < p.len() && p[pi] == '*' {
            star = Some(pi);
            mark = ti;
            pi += 1;
        } else if let Some(s) = star {
            pi = s + 1;
            mark += 1;
            ti = mark;
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == '*')
}

/// The frames a `--sequence` argument names: a folder's frames, or those among the files that a
/// pattern with `*`/`?` in its file name matches (by the same rule, so `img_*.png` leaves out
/// `img_0_occ.png`).
pub fn resolve(spec: &Path) -> Result<Vec<PathBuf>> {
    let name = spec.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let frames = if spec.is_dir() {
        frames(spec)?
    } else if name.contains(['*', '?']) {
        let dir = match spec.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let matched: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| Error::io(&dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && p.file_name().is_some_and(|n| wildcard(&name, &n.to_string_lossy())))
            .collect();
        frames_in(&matched)
    } else {
        return Err(Error::Invalid(format!("{}: neither a folder nor a pattern with * or ?", spec.display())));
    };
    if frames.len() < 2 {
        return Err(Error::Invalid(format!("{}: {} frame(s) found, a sequence needs at least 2 (frames are image files whose names hold a number)", spec.display(), frames.len())));
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[PathBuf]) -> Vec<String> {
        v.iter().map(|p| p.to_string_lossy().into_owned()).collect()
    }

    #[test]
    fn the_largest_group_in_number_order_and_colour_frames_apart() {
        let p = |s: &[&str]| s.iter().map(PathBuf::from).collect::<Vec<_>>();
        // Middlebury's folder: the colour frames and the flow are not paired with the frames.
        let mb = p(&["flow10.flo", "frame10.png", "frame10_color.png", "frame11.png", "frame11_color.png"]);
        assert_eq!(names(&frames_in(&mb)), ["frame10.png", "frame11.png"]);
        // Natural order, masks and notes left out.
        let seq = p(&["f9.png", "f10.png", "f100.png", "occ_10.png", "notes.txt", ".f11.png", "f11.png"]);
        assert_eq!(names(&frames_in(&seq)), ["f9.png", "f10.png", "f11.png", "f100.png"]);
        // A larger group wins whatever its suffix: KITTI's pair of one scene.
        let kitti = p(&["000000_10.png", "000000_11.png", "000001_10.png"]);
        assert_eq!(names(&frames_in(&kitti)), ["000000_10.png", "000000_11.png"]);
        assert!(frames_in(&p(&["a.png", "b.png"])).is_empty());
        assert!(wildcard("frame_*.png", "frame_0001.png") && !wildcard("frame_*.png", "frame_0001_color.jpg"));
    }
}
