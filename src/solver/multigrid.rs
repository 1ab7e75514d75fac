//! A multigrid V-cycle as L-BFGS's H₀ ≈ Ã⁻¹, Ã being the red-black preconditioner's model of
//! the energy's Hessian (see `precondition`).
//!
//! Gauss–Seidel damps an error component in a few sweeps only where it varies from pixel to
//! pixel; a smooth one (a flat region's flow, a large object's motion) it moves by about a pixel
//! a sweep. The cycle leaves the smooth part to coarser grids, where it varies fast:
//!
//!   z₁ = S r,  z₂ = z₁ + P B_c Pᵀ (r − Ã z₁),  z = z₂ + S (r − Ã z₂),
//!
//! S being `smoothing` symmetric red-black iterations from zero, P the prolongation that copies a
//! coarse cell to its 2×2 children (Pᵀ sums them), and B_c the same cycle one grid coarser, down
//! to a grid of at most [`COARSEST_PIXELS`] pixels, where S runs [`COARSEST_ITERATIONS`]
//! iterations. The coarse matrix is PᵀÃP: each coarse cell's 2×2 block is the sum of its
//! children's data blocks, and a coarse edge the sum of the fine edges between the two cells,
//! times `coarse_edges` (1 = Galerkin). S is symmetric, and so is the cycle (its error operator
//! (I − SÃ)(I − P B_c PᵀÃ)(I − SÃ) is Ã-self-adjoint); with Galerkin edges each factor is an
//! Ã-norm contraction, so the cycle is also positive definite: a valid H₀.

use super::precondition::RedBlack;
use crate::energy::Curvature;

use rayon::prelude::*;

/// A grid of at most this many pixels is the coarsest: it is not coarsened further.
pub const COARSEST_PIXELS: usize = 1024;

/// Red-black iterations on the coarsest grid.
pub const COARSEST_ITERATIONS: usize = 32;

/// The coarse edges' factor. With piecewise-constant P the Galerkin coarse Laplacian (1) is
/// twice as stiff as the Laplacian of the coarse grid itself, so the correction falls short by
/// about half on smooth errors. On the tests' random model (strong edges, weak data), thirty
/// cycles with one smoothing iteration as a stationary iteration take the residual from
/// 8.2e-2 to 9.9e-6 at 0.5, and from 1.9e-1 to 1.9e-3 with Galerkin edges. The cycle stays
/// symmetric; the tests check that it stays positive.
pub const COARSE_EDGES: f32 = 0.5;

/// One grid of the cycle above the coarsest.
struct Grid {
    /// The smoother (and, through it, Ã on this grid).
    smoother: RedBlack,
    /// The smoothed iterate z, planar over this grid.
    z: Vec<f32>,
    /// The restricted residual, the next grid's right-hand side (and then its correction).
    coarse: Vec<f32>,
}

/// The V-cycle's grids, finest first; buffers are allocated once per level of the pyramid.
pub struct Multigrid {
    grids: Vec<Grid>,
    coarsest: RedBlack,
}

impl Multigrid {
    pub(super) fn new(c: &Curvature, smoothing: usize, coarse_edges: f32) -> Self {
        let mut grids = Vec::new();
        let mut coarser: Option<Curvature> = None;
        loop {
            let model = coarser.as_ref().unwrap_or(c);
            if model.width * model.height <= COARSEST_PIXELS || model.width < 2 || model.height < 2 {
                break;
            }
            let smoother = RedBlack::new(model, smoothing);
            let coarse = smoother.coarsened(coarse_edges);
            let (n, nc) = (model.width * model.height, coarse.width * coarse.height);
            grids.push(Grid { smoother, z: vec![0.0; 2 * n], coarse: vec![0.0; 2 * nc] });
            coarser = Some(coarse);
        }
        Multigrid { grids, coarsest: RedBlack::new(coarser.as_ref().unwrap_or(c), COARSEST_ITERATIONS) }
    }

    /// v ← H₀ v.
    pub(super) fn apply(&mut self, v: &mut [f32]) {
        cycle(&mut self.grids, &mut self.coarsest, v);
    }
}

/// v ← B v on the first of `grids` (the coarsest's smoother if there are none).
fn cycle(grids: &mut [Grid], coarsest: &mut RedBlack, v: &mut [f32]) {
    let Some((g, rest)) = grids.split_first_mut() else {
        coarsest.apply(v);
        return;
    };
    // z₁ = S r; v becomes the residual r − Ã z₁, restricted to the next grid's right-hand side.
    // The smoother's last half-sweep is of colour 0 (R, (B, R) × k): its pixels' residual is 0.
    g.z.copy_from_slice(v);
    g.smoother.apply(&mut g.z);
    g.smoother.residual_restricted(v, &g.z, Some(0), &mut g.coarse);
    // The coarse correction e = B_c Pᵀ(residual); z₂ = z₁ + P e, and the residual loses Ã P e.
    cycle(rest, coarsest, &mut g.coarse);
    g.smoother.residual_prolonged(v, &g.coarse, &mut g.z);
    // z = z₂ + S(residual).
    g.smoother.apply(v);
    v.par_iter_mut().zip(g.z.par_iter()).with_min_len(8192).for_each(|(a, &b)| *a += b);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::precondition::tests::{asymmetry, dot, random_field, random_model_with};
    use crate::solver::precondition::Preconditioner;

    /// A random SPD model where Gauss–Seidel is slow: strong edges, weak data (the channels
    /// share their edges, as the red-black model's mean does, and no diagonal is floored).
    fn random_model(w: usize, h: usize, seed: u64) -> Curvature {
        random_model_with(w, h, seed, 0.02, 0.5, false)
    }

    /// min over α of ‖α ÃHx − x‖ / ‖x‖: how far H is from a multiple of Ã⁻¹ along x (L-BFGS
    /// rescales H₀ itself, so the scale does not count).
    fn residual(c: &Curvature, p: &mut Preconditioner, x: &[f32]) -> f64 {
        let mut px = x.to_vec();
        p.apply(&mut px);
        let mut apx = vec![0.0; x.len()];
        c.apply(&px, &mut apx);
        let alpha = dot(&apx, x) / dot(&apx, &apx);
        apx.iter().zip(x).map(|(&a, &b)| (alpha * a as f64 - b as f64).powi(2)).sum::<f64>().sqrt() / dot(x, x).sqrt()
    }

    /// With Galerkin edges the coarse model is PᵀÃP, entry by entry: Ã and the coarse model
    /// applied to unit vectors (P e_j and e_j), on an odd grid whose last coarse column and row
    /// have one child.
    #[test]
    fn galerkin_coarse_model_is_p_transpose_a_p() {
        let (w, h) = (7, 5);
        let c = random_model(w, h, 3);
        let coarse = RedBlack::new(&c, 1).coarsened(1.0);
        let (wc, hc) = (coarse.width, coarse.height);
        assert_eq!((wc, hc), (4, 3));
        let (n, nc) = (w * h, wc * hc);
        let mut worst = 0.0f64;
        for j in 0..2 * nc {
            let (ch, cell) = (j / nc, j % nc);
            let pe: Vec<f32> = (0..2 * n).map(|i| if i / n == ch && (i % n / w / 2) * wc + (i % n % w) / 2 == cell { 1.0 } else { 0.0 }).collect();
            let mut ape = vec![0.0; 2 * n];
            c.apply(&pe, &mut ape);
            let mut want = vec![0.0f64; 2 * nc];
            for (i, &v) in ape.iter().enumerate() {
                want[(i / n) * nc + (i % n / w / 2) * wc + (i % n % w) / 2] += v as f64;
            }
            let e: Vec<f32> = (0..2 * nc).map(|i| if i == j { 1.0 } else { 0.0 }).collect();
            let mut got = vec![0.0; 2 * nc];
            coarse.apply(&e, &mut got);
            for (g, w) in got.iter().zip(&want) {
                worst = worst.max((*g as f64 - w).abs() / (1.0 + w.abs()));
            }
        }
        println!("coarse model against PᵀÃP: worst relative error {worst:.1e}");
        assert!(worst < 1e-5, "{worst}");
    }

    /// The V-cycle is symmetric and positive definite, for Galerkin and the softer coarse edges:
    /// the stationary iteration x ← x + H(b − Ãx) converges, so HÃ's eigenvalues lie in (0, 2)
    /// (and H, symmetric, is positive). And it is a better inverse than 16 red-black iterations.
    #[test]
    fn v_cycle_is_symmetric_positive_and_beats_red_black() {
        let (w, h) = (75, 53);
        let c = random_model(w, h, 7);
        let (x, y) = (random_field(2 * w * h, 1), random_field(2 * w * h, 2));
        for edges in [1.0, COARSE_EDGES] {
            let mut mg = Preconditioner::Multigrid(Box::new(Multigrid::new(&c, 1, edges)));
            let (asym, _, _) = asymmetry(&mut mg, &x, &y);
            println!("coarse edges {edges}: |yᵀHx − xᵀHy| / |yᵀHx| = {asym:.1e}");
            assert!(asym < 1e-4, "not symmetric: {asym}");
            let (mut z, mut r) = (vec![0.0f32; x.len()], x.clone());
            let mut norms = Vec::new();
            for _ in 0..30 {
                let mut hr = r.clone();
                mg.apply(&mut hr);
                z.iter_mut().zip(&hr).for_each(|(z, d)| *z += d);
                let mut az = vec![0.0; x.len()];
                c.apply(&z, &mut az);
                r = x.iter().zip(&az).map(|(b, a)| b - a).collect();
                norms.push(dot(&r, &r).sqrt() / dot(&x, &x).sqrt());
            }
            println!("coarse edges {edges}: ‖b − Ãx‖/‖b‖ after 1, 10, 30 cycles: {:.1e} {:.1e} {:.1e}", norms[0], norms[9], norms[29]);
            let falls = norms.windows(2).all(|p| p[1] < p[0]);
            assert!(falls && norms[29] < 0.02 * norms[0], "the cycle's iteration does not converge: {norms:?}");
        }
        let mut mg = Preconditioner::multigrid(&c, 1);
        let (r_mg, r_rb) = (residual(&c, &mut mg, &x), residual(&c, &mut Preconditioner::red_black(&c, 16), &x));
        println!("min_α ‖αÃHx − x‖/‖x‖: V-cycle {r_mg:.3e}, 16 red-black iterations {r_rb:.3e}");
        assert!(r_mg < 0.9 * r_rb, "{r_mg} against {r_rb}");
    }
}
