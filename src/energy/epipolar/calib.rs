//! A known fundamental matrix for mode `gtf`, from `--calib`:
//! - `rectified`: a rectified stereo pair, x'ᵀFx = y − y' (F = `[[0,0,0],[0,0,−1],[0,1,0]]`);
//! - JSON with `"F"`, or with `"K"`, `"R"`, `"t"` (and optionally `"K2"`): F = K₂⁻ᵀ\[t\]ₓRK⁻¹,
//!   where the second camera maps a first-camera point X to RX + t; matrices as nested rows,
//!   or flat 9-element arrays in nalgebra's column-major order;
//! - a data_synth `scene.json`: the static world's F (object 0);
//! - a KITTI calibration text file: F between the projection matrices `P2`/`P3` (or
//!   `P_rect_02`/`P_rect_03`, or `P0`/`P1`), F = [e']ₓ P' P⁺ with e' = P'C, PC = 0.
//!
//! F is in full-resolution pixel coordinates; [`to_level`] maps it to a pyramid level.

use crate::error::{Error, Result};
use nalgebra::{Matrix3, Matrix3x4, Vector3, Vector4};
use std::path::Path;

/// F of a rectified stereo pair (horizontal epipolar lines).
pub fn rectified() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
}

fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

fn unit(f: Matrix3<f64>) -> Matrix3<f64> {
    let n = f.norm();
    if n > 0.0 { f / n } else { f }
}

/// F from intrinsics and the relative pose X ↦ RX + t.
pub fn from_pose(k1: &Matrix3<f64>, k2: &Matrix3<f64>, r: &Matrix3<f64>, t: &Vector3<f64>) -> Result<Matrix3<f64>> {
    let k1i = k1.try_inverse().ok_or_else(|| Error::Invalid("K is not invertible".into()))?;
    let k2i = k2.try_inverse().ok_or_else(|| Error::Invalid("K2 is not invertible".into()))?;
    Ok(unit(k2i.transpose() * skew(t) * r * k1i))
}

/// F from two 3×4 projection matrices.
pub fn from_projections(p1: &Matrix3x4<f64>, p2: &Matrix3x4<f64>) -> Result<Matrix3<f64>> {
    let m = p1.fixed_view::<3, 3>(0, 0).into_owned();
    let mi = m.try_inverse().ok_or_else(|| Error::Invalid("projection matrix has a singular 3×3 part".into()))?;
    let c3 = -(mi * p1.column(3));
    let c = Vector4::new(c3.x, c3.y, c3.z, 1.0);
    let e2 = p2 * c;
    let pinv = p1.transpose() * (p1 * p1.transpose()).try_inverse().ok_or_else(|| Error::Invalid("P P^T is singular".into()))?;
    Ok(unit(skew(&e2) * p2 * pinv))
}

/// Maps F from full-resolution pixels to a level of relative size `scale`:
/// p_full = S p_level with S = [[1/s, 0, ½/s − ½], [0, 1/s, ½/s − ½], [0, 0, 1]], F_level = SᵀFS.
pub fn to_level(f: &Matrix3<f64>, scale: f64) -> Matrix3<f64> {
    let (a, b) = (1.0 / scale, 0.5 / scale - 0.5);
    let s = Matrix3::new(a, 0.0, b, 0.0, a, b, 0.0, 0.0, 1.0);
    unit(s.transpose() * f * s)
}

pub(crate) fn matrix3(v: &serde_json::Value, what: &str) -> std::result::Result<Matrix3<f64>, String> {
    let nums = |a: &Vec<serde_json::Value>| a.iter().map(|x| x.as_f64().ok_or(format!("{what}: not a number"))).collect::<std::result::Result<Vec<f64>, String>>();
    match v.as_array() {
        Some(rows) if rows.len() == 3 && rows.iter().all(|r| r.is_array()) => {
            let mut m = Matrix3::zeros();
            for (i, r) in rows.iter().enumerate() {
                let r = nums(r.as_array().expect("array"))?;
                if r.len() != 3 {
                    return Err(format!("{what}: rows must have 3 numbers"));
                }
                for j in 0..3 {
                    m[(i, j)] = r[j];
                }
            }
            Ok(m)
        }
        Some(flat) if flat.len() == 9 => Ok(Matrix3::from_column_slice(&nums(flat)?)),
        _ => Err(format!("{what}: expected 3 rows of 3 numbers or 9 numbers")),
    }
}

fn from_json(v: &serde_json::Value) -> std::result::Result<Matrix3<f64>, String> {
    if let Some(f) = v.get("F").or_else(|| v.get("f")) {
        return matrix3(f, "F");
    }
    if let Some(objs) = v.get("objects").and_then(|o| o.as_array()) {
        let world = objs.iter().find(|o| o.get("id").and_then(|i| i.as_u64()) == Some(0)).ok_or("scene.json: no object 0")?;
        return matrix3(world.get("f").ok_or("scene.json: object 0 has no f")?, "f");
    }
    let k = matrix3(v.get("K").ok_or("calibration JSON needs F, or K, R and t")?, "K")?;
    let k2 = match v.get("K2") {
        Some(x) => matrix3(x, "K2")?,
        None => k,
    };
    let r = matrix3(v.get("R").ok_or("calibration JSON needs R")?, "R")?;
    let t: Vec<f64> = v.get("t").and_then(|t| t.as_array()).ok_or("calibration JSON needs t (3 numbers)")?.iter().filter_map(|x| x.as_f64()).collect();
    if t.len() != 3 {
        return Err("t must have 3 numbers".into());
    }
    from_pose(&k, &k2, &r, &Vector3::new(t[0], t[1], t[2])).map_err(|e| e.to_string())
}

fn from_kitti(text: &str) -> std::result::Result<Matrix3<f64>, String> {
    let get = |key: &str| -> Option<Matrix3x4<f64>> {
        let line = text.lines().find(|l| l.trim_start().starts_with(&format!("{key}:")))?;
        let nums: Vec<f64> = line.split(':').nth(1)?.split_whitespace().filter_map(|x| x.parse().ok()).collect();
        (nums.len() == 12).then(|| Matrix3x4::from_row_slice(&nums))
    };
    for (a, b) in [("P2", "P3"), ("P_rect_02", "P_rect_03"), ("P0", "P1"), ("P_rect_00", "P_rect_01")] {
        if let (Some(p1), Some(p2)) = (get(a), get(b)) {
            return from_projections(&p1, &p2).map_err(|e| e.to_string());
        }
    }
    Err("no pair of 3×4 projection matrices (P2/P3, P_rect_02/P_rect_03, P0/P1) found".into())
}

/// Reads `--calib`: the word `rectified`, a JSON file or a KITTI calibration file.
pub fn load(spec: &str) -> Result<Matrix3<f64>> {
    if spec == "rectified" {
        return Ok(unit(rectified()));
    }
    let path = Path::new(spec);
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse(path, &bytes)
}

/// A calibration file's content (JSON or KITTI text) as its unit-norm F (`path` names it in the
/// messages).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Matrix3<f64>> {
    let text = std::str::from_utf8(bytes).map_err(|_| Error::format(path, "not UTF-8 text"))?;
    let f = if text.trim_start().starts_with('{') {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::format(path, format!("not valid JSON: {e}")))?;
        from_json(&v)
    } else {
        from_kitti(text)
    }
    .map_err(|r| Error::format(path, r))?;
    if !f.iter().all(|x| x.is_finite()) || f.norm() == 0.0 {
        return Err(Error::format(path, "the fundamental matrix is zero or not finite"));
    }
    Ok(unit(f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_and_projection_forms_agree() {
        let k = Matrix3::new(700.0, 0.0, 600.0, 0.0, 700.0, 180.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::new(Vector3::new(0.01, 0.02, -0.01)).into_inner();
        let t = Vector3::new(-0.5, 0.02, 0.1);
        let f1 = from_pose(&k, &k, &r, &t).unwrap();
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt.set_column(3, &t);
        let p1 = k * Matrix3x4::identity();
        let p2 = k * rt;
        let f2 = from_projections(&p1, &p2).unwrap();
        assert!((f1 - f2).norm().min((f1 + f2).norm()) < 1e-9);
        // A correspondence satisfies it.
        let x = Vector3::new(2.0, -1.0, 8.0);
        let (a, b) = (k * x, k * (r * x + t));
        let (a, b) = (a / a.z, b / b.z);
        assert!((b.transpose() * f1 * a)[0].abs() < 1e-9);
    }

    #[test]
    fn level_mapping_keeps_correspondences() {
        let f = unit(rectified() + Matrix3::new(0.0, 1e-4, -0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
        let s = 0.25;
        let fl = to_level(&f, s);
        // Full-res correspondence (x, y) → (x', y') with x'ᵀFx = 0.
        let (x, y) = (100.0, 40.0);
        let xp = 70.0;
        // Solve for y' on the line: F row structure gives a linear equation in y'.
        let p = Vector3::new(x, y, 1.0);
        let l = f * p; // line in image 2: l·(x', y', 1) = 0
        let yp = -(l[0] * xp + l[2]) / l[1];
        let to_l = |v: f64| (v + 0.5) * s - 0.5;
        let (a, b) = (Vector3::new(to_l(x), to_l(y), 1.0), Vector3::new(to_l(xp), to_l(yp), 1.0));
        assert!((b.transpose() * fl * a)[0].abs() < 1e-9);
    }

    #[test]
    fn kitti_and_json_files() {
        let dir = std::env::temp_dir().join(format!("epiflow-calib-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let kitti = dir.join("calib.txt");
        let (p2, p3) = ("721.5377 0 609.5593 44.85728 0 721.5377 172.854 0.2163791 0 0 1 0.002745884", "721.5377 0 609.5593 -339.5242 0 721.5377 172.854 2.199936 0 0 1 0.002729905");
        std::fs::write(&kitti, format!("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP2: {p2}\nP3: {p3}\n")).unwrap();
        let f = load(kitti.to_str().unwrap()).unwrap();
        // A 3-D point projected by P2 and P3 satisfies x3ᵀ F x2 = 0.
        let parse = |s: &str| Matrix3x4::from_row_slice(&s.split_whitespace().map(|x| x.parse::<f64>().unwrap()).collect::<Vec<_>>());
        for x in [Vector4::new(2.0, 1.0, 15.0, 1.0), Vector4::new(-5.0, -0.5, 40.0, 1.0)] {
            let (a, b) = (parse(p2) * x, parse(p3) * x);
            let (a, b) = (a / a.z, b / b.z);
            let r = (b.transpose() * f * a)[0];
            assert!(r.abs() < 1e-9, "{r}");
        }
        let json = dir.join("c.json");
        std::fs::write(&json, r#"{"F": [[0,0,0],[0,0,-1],[0,1,0]]}"#).unwrap();
        assert!((load(json.to_str().unwrap()).unwrap() - unit(rectified())).norm() < 1e-12);
        std::fs::write(&json, r#"{"K": [[1,0,0],[0,1,0]]}"#).unwrap();
        assert!(load(json.to_str().unwrap()).unwrap_err().to_string().contains("K"));
        assert!(load("/nonexistent/calib.json").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
