//! The spectral half of the segmentation (paper Sec. 3.3): the self-expression C* of the
//! sampled epipolar vectors in closed form, the normalised Laplacian of its affinity, the
//! eigengap, and k-means on the spectral embedding.

use crate::error::{Error, Result};
use data_synth::rng::Rng;
use nalgebra::{DMatrix, DVector};

/// C* = V diag(λσ²/(1 + λσ²)) Vᵀ, equal to (I + λHᵀH)⁻¹λHᵀH, from the 9×9 eigenproblem of HHᵀ.
pub fn self_expression(hm: &DMatrix<f64>, lambda: f64) -> DMatrix<f64> {
    let m = hm * hm.transpose();
    let eig = m.symmetric_eigen();
    let n = hm.ncols();
    let mut c = DMatrix::zeros(n, n);
    for k in 0..eig.eigenvalues.len() {
        let s2 = eig.eigenvalues[k];
        if s2 <= 1e-12 * eig.eigenvalues.max().max(1e-300) {
            continue;
        }
        // Right singular vector v = Hᵀu / σ.
        let v: DVector<f64> = hm.transpose() * eig.eigenvectors.column(k) / s2.sqrt();
        c += (&v * v.transpose()) * (lambda * s2 / (1.0 + lambda * s2));
    }
    c
}

/// Eigenvalues (ascending) and eigenvectors of I − D^{−½}AD^{−½}: the one large dense problem
/// (N × N for N samples), solved by faer's self-adjoint eigendecomposition.
pub fn laplacian_spectrum(a: &DMatrix<f64>) -> Result<(Vec<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    let d: Vec<f64> = (0..n).map(|i| a.row(i).sum().max(1e-12).powf(-0.5)).collect();
    let l = faer::Mat::<f64>::from_fn(n, n, |i, j| (if i == j { 1.0 } else { 0.0 }) - d[i] * a[(i, j)] * d[j]);
    let eig = l.self_adjoint_eigen(faer::Side::Lower).map_err(|e| Error::Solver(format!("Laplacian eigendecomposition: {e:?}")))?;
    let (vals, vecs) = (eig.S().column_vector(), eig.U());
    // faer returns the eigenvalues in nondecreasing order.
    Ok(((0..n).map(|i| vals[i]).collect(), DMatrix::from_fn(n, n, |r, c| vecs[(r, c)])))
}

/// The k ≤ max maximising the gap λ_{k+1} − λ_k of the ascending Laplacian spectrum.
pub fn eigengap(spectrum: &[f64], max: usize) -> usize {
    (1..=max.min(spectrum.len() - 1)).max_by(|&a, &b| (spectrum[a] - spectrum[a - 1]).total_cmp(&(spectrum[b] - spectrum[b - 1]))).unwrap_or(1)
}

/// k-means on the rows of `x` (row-normalised), k-means++ seeding, 100 Lloyd rounds at most.
pub fn kmeans_rows(x: &DMatrix<f64>, k: usize, rng: &mut Rng) -> Vec<usize> {
    let n = x.nrows();
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let r: Vec<f64> = x.row(i).iter().copied().collect();
            let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            r.iter().map(|v| v / norm).collect()
        })
        .collect();
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>();
    let mut centres = vec![rows[rng.below(n as u64) as usize].clone()];
    while centres.len() < k {
        let dist: Vec<f64> = rows.iter().map(|r| centres.iter().map(|c| d2(r, c)).fold(f64::MAX, f64::min)).collect();
        let total: f64 = dist.iter().sum();
        let mut t = rng.uniform() * total;
        let mut pick = n - 1;
        for (i, &d) in dist.iter().enumerate() {
            if t < d {
                pick = i;
                break;
            }
            t -= d;
        }
        centres.push(rows[pick].clone());
    }
    let mut labels = vec![0usize; n];
    for _ in 0..100 {
        let new: Vec<usize> = rows.iter().map(|r| (0..k).min_by(|&a, &b| d2(r, &centres[a]).total_cmp(&d2(r, &centres[b]))).expect("k ≥ 1")).collect();
        let changed = new != labels;
        labels = new;
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<&Vec<f64>> = rows.iter().zip(&labels).filter(|(_, &l)| l == c).map(|(r, _)| r).collect();
            if !members.is_empty() {
                for (j, v) in centre.iter_mut().enumerate() {
                    *v = members.iter().map(|m| m[j]).sum::<f64>() / members.len() as f64;
                }
            }
        }
        if !changed {
            break;
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_self_expression_equals_the_inverse_formula() {
        let mut rng = Rng::new(2);
        let n = 120;
        let hm = DMatrix::from_fn(9, n, |_, _| rng.normal());
        let lambda = 3.0;
        let g = hm.transpose() * &hm;
        let explicit = (DMatrix::<f64>::identity(n, n) + &g * lambda).lu().solve(&(&g * lambda)).unwrap();
        let closed = self_expression(&hm, lambda);
        let rel = (&explicit - &closed).norm() / explicit.norm();
        println!("C*: relative difference {rel:.1e}");
        assert!(rel < 1e-9);
    }

    #[test]
    fn eigengap_picks_the_largest_gap() {
        assert_eq!(eigengap(&[0.0, 0.01, 0.02, 0.9, 0.95], 4), 3);
        assert_eq!(eigengap(&[0.0, 0.8, 0.85], 2), 1);
    }
}
