//! Bilinear sampling and its exact derivative — the only warp in the project — and, for the
//! pointwise data terms, the bicubic kernel on the same stencil.
//!
//! For p = (x, y) with x0 = ⌊x⌋, fx = x − x0 (likewise y):
//!   I(p) = (1−fy)[(1−fx) I00 + fx I10] + fy[(1−fx) I01 + fx I11]
//!   ∂I/∂x = (1−fy)(I10 − I00) + fy(I11 − I01),   ∂I/∂y = (1−fx)(I01 − I00) + fx(I11 − I10).
//! Bilinear ∂I/∂x jumps where x crosses a pixel column, so a data term's gradient is
//! discontinuous there; Keys' cubic convolution (a = −½, Catmull–Rom) over the 4×4 neighbours,
//!   I(p) = Σ_j Σ_i k_j(fy) k_i(fx) I[y0−1+j, x0−1+i],  ∂I/∂x = Σ_j Σ_i k_j(fy) k_i'(fx) I[…],
//! is C¹, as Sun, Roth & Black ("Secrets of optical flow", 2010) warp (README, "Interpolation").
//! Coordinates are clamped to [0, W−1] × [0, H−1]; along a clamped axis the derivative is 0, which
//! is the exact derivative of the clamped sampler, so energies and gradients stay consistent for
//! pixels that leave the frame (the photometric terms mask those pixels anyway).

use crate::flow::Flow;
use crate::plane::Plane;
use rayon::prelude::*;
use wide::f32x8;
use serde::{Deserialize, Serialize};

/// How a data term interpolates the second frame at x + V(x).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Kernel {
    /// 2×2 neighbours, piecewise-linear (C⁰).
    Bilinear,
    /// 4×4 neighbours, Keys' cubic convolution (C¹); taps beyond the border repeat the edge.
    Bicubic,
}

/// One bilinear sample: value, ∂/∂x, ∂/∂y, and whether (x, y) was inside the frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sample {
    /// Interpolated value.
    pub value: f32,
    /// Derivative with respect to x.
    pub dx: f32,
    /// Derivative with respect to y.
    pub dy: f32,
    /// (x, y) lies in [0, W−1] × [0, H−1].
    pub inside: bool,
}

/// Samples `img` at (x, y) (the plane must be at least 2×2).
#[inline]
pub fn sample(img: &Plane, x: f32, y: f32) -> Sample {
    let (w, h) = (img.width, img.height);
    let xmax = (w - 1) as f32;
    let ymax = (h - 1) as f32;
    let inside_x = (0.0..=xmax).contains(&x);
    let inside_y = (0.0..=ymax).contains(&y);
    let ((x0, fx), (y0, fy)) = (cell(x, w), cell(y, h));
    let r0 = y0 * w + x0;
    let r1 = r0 + w;
    let (value, dx, dy) = bilinear([img.data[r0], img.data[r0 + 1], img.data[r1], img.data[r1 + 1]], fx, fy);
    // Outside the frame along an axis the clamped sample does not move with the point.
    let (dx, dy) = (if inside_x { dx } else { 0.0 }, if inside_y { dy } else { 0.0 });
    Sample { value, dx, dy, inside: inside_x && inside_y }
}

/// The cell of coordinate `p` on an axis of `size` ≥ 2 samples: the integer part of `p`
/// clamped into [0, size − 1] (at most size − 2), and the offset in that cell. NaN lands on 0.
#[inline(always)]
fn cell(p: f32, size: usize) -> (usize, f32) {
    let c = if p.is_nan() { 0.0 } else { p.clamp(0.0, (size - 1) as f32) };
    // Through i32: c is clamped into the frame, and f32 → i32 takes fewer instructions than the
    // saturating f32 → usize (2 % of an energy evaluation's instructions).
    let i0 = (c as i32 as usize).min(size - 2);
    (i0, c - i0 as f32)
}

/// (value, ∂/∂x, ∂/∂y) of the bilinear cell with corners (I00, I10, I01, I11) at offsets (fx, fy).
#[inline(always)]
fn bilinear([i00, i10, i01, i11]: [f32; 4], fx: f32, fy: f32) -> (f32, f32, f32) {
    let top = i00 + fx * (i10 - i00);
    let bot = i01 + fx * (i11 - i01);
    (top + fy * (bot - top), (1.0 - fy) * (i10 - i00) + fy * (i11 - i01), bot - top)
}

/// The bilinear stencil of an in-frame point, shared by every plane of the same size: the
/// photometric terms locate x + V(x) once and sample several channels with it.
#[derive(Clone, Copy, Debug)]
pub struct Stencil {
    /// Index of the top-left sample.
    pub index: usize,
    /// Row stride.
    pub stride: usize,
    /// Fractional offsets.
    pub fx: f32,
    /// Fractional offsets.
    pub fy: f32,
    /// Column of the top-left sample.
    pub x0: u32,
    /// Row of the top-left sample.
    pub y0: u32,
}

/// Keys' cubic convolution weights (a = −½) of the taps −1, 0, 1, 2 at t ∈ [0, 1], and their
/// derivatives with respect to t.
#[inline(always)]
fn keys(t: f32) -> ([f32; 4], [f32; 4]) {
    let (t2, t3) = (t * t, t * t * t);
    (
        [0.5 * (-t3 + 2.0 * t2 - t), 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0), 0.5 * (-3.0 * t3 + 4.0 * t2 + t), 0.5 * (t3 - t2)],
        [0.5 * (-3.0 * t2 + 4.0 * t - 1.0), 0.5 * (9.0 * t2 - 10.0 * t), 0.5 * (-9.0 * t2 + 8.0 * t + 1.0), 0.5 * (3.0 * t2 - 2.0 * t)],
    )
}

/// A frame's side as i32 (every side a plane can have in memory fits; saturating beyond).
#[inline(always)]
fn side_i32(n: usize) -> i32 {
    n.min(i32::MAX as usize) as i32
}

impl Stencil {
    /// The stencil of (x, y) in a `w × h` plane, or None when the point is outside
    /// [0, w−1] × [0, h−1] (NaN included).
    #[inline]
    pub fn locate(w: usize, h: usize, x: f32, y: f32) -> Option<Stencil> {
        let (inside, st) = Self::locate_clamped(w, h, x, y);
        inside.then_some(st)
    }

    /// The branch-free form of [`Stencil::locate`] for loops that should vectorise: whether
    /// (x, y) is inside, and the stencil of the point clamped into the frame (NaN goes to 0), which
    /// for an inside point is exactly the one `locate` returns. The caller masks outside points.
    #[inline]
    pub fn locate_clamped(w: usize, h: usize, x: f32, y: f32) -> (bool, Stencil) {
        let (xmax, ymax) = ((w - 1) as f32, (h - 1) as f32);
        let inside = x >= 0.0 && y >= 0.0 && x <= xmax && y <= ymax;
        // `max` returns the non-NaN operand, so a NaN coordinate lands on 0.
        let (xc, yc) = (x.max(0.0).min(xmax), y.max(0.0).min(ymax));
        // In 32-bit lanes: the integer cell and its conversion back to f32 then vectorise (AVX2
        // has no 64-bit integer ↔ float conversion, and usize went through one scalar
        // conversion a point). The values are those of `sample`'s usize arithmetic: both sides
        // are below 2³¹ (the frame's side), and an integer rounds to the same f32 from any width.
        let x0 = (xc as i32).min(side_i32(w) - 2);
        let y0 = (yc as i32).min(side_i32(h) - 2);
        let (fx, fy) = (xc - x0 as f32, yc - y0 as f32);
        let (x0, y0) = (x0 as u32, y0 as u32);
        (inside, Stencil { index: y0 as usize * w + x0 as usize, stride: w, fx, fy, x0, y0 })
    }

    /// (value, ∂/∂x, ∂/∂y) of `data` (a plane of the stencil's size) — the same formulas as
    /// [`sample`] for in-frame points.
    #[inline]
    pub fn sample(&self, data: &[f32]) -> (f32, f32, f32) {
        let (r0, r1) = (self.index, self.index + self.stride);
        bilinear([data[r0], data[r0 + 1], data[r1], data[r1 + 1]], self.fx, self.fy)
    }

    /// The bicubic weights of this stencil, shared by every channel sampled with it.
    #[inline(always)]
    pub fn cubic(&self) -> Cubic {
        let (kx, dkx) = keys(self.fx);
        let (ky, dky) = keys(self.fy);
        Cubic { corner: self.cubic_corner(), kx, dkx, ky, dky }
    }

    /// Index of the top-left bicubic tap in the padded planes ([`CubicPlanes`]): the tap
    /// (x0 − 1, y0 − 1) is (x0 − 1 + PAD, y0 − 1 + PAD) there.
    #[inline(always)]
    fn cubic_corner(&self) -> usize {
        let (x, y) = (self.x0 as usize + PAD - 1, self.y0 as usize + PAD - 1);
        y * (self.stride + 2 * PAD) + x
    }
}

/// C channels of one frame for bicubic sampling: interleaved per pixel, and padded by one
/// pixel on every side with the edge repeated, so that the 4×4 taps of any in-frame point are
/// four rows of 4·C contiguous samples. That is what lets the sampler run without gathers or
/// border branches, as wide vector operations (for the two gradient channels, 8 floats a row).
#[derive(Clone, Debug, PartialEq)]
pub struct CubicPlanes<const C: usize> {
    /// Width of the padded planes (the frame's + 2·PAD).
    stride: usize,
    /// (width + 2·PAD) × (height + 2·PAD) pixels of C channels, row-major.
    data: Vec<[f32; C]>,
}

/// Pixels of padding on each side of [`CubicPlanes`]: the taps reach one pixel before a stencil's
/// cell and one after it.
const PAD: usize = 1;

impl<const C: usize> CubicPlanes<C> {
    /// The padded, interleaved copy of `planes` (all of one size, at least 2×2).
    pub fn new(planes: [&Plane; C]) -> Self {
        let (w, h) = (planes[0].width, planes[0].height);
        assert!(planes.iter().all(|p| (p.width, p.height) == (w, h)), "channels of different sizes");
        let stride = w + 2 * PAD;
        let data = (0..(h + 2 * PAD) * stride)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i % stride) as isize - PAD as isize, (i / stride) as isize - PAD as isize);
                planes.map(|p| p.at_clamped(x, y))
            })
            .collect();
        CubicPlanes { stride, data }
    }
}

/// The bicubic weights of a stencil and where its taps start.
#[derive(Clone, Copy, Debug)]
pub struct Cubic {
    /// Index of the top-left tap in the padded planes.
    corner: usize,
    kx: [f32; 4],
    dkx: [f32; 4],
    ky: [f32; 4],
    dky: [f32; 4],
}

impl Cubic {
    /// (value, ∂/∂x, ∂/∂y) of every channel of `planes` (of the stencil's size). The rows are
    /// combined first, as whole 4·C-wide vectors: column sums c_i = Σ_j k_j(fy) I[j, i] and
    /// c'_i = Σ_j k_j'(fy) I[j, i], then I = Σ_i k_i(fx) c_i, ∂I/∂x = Σ_i k_i'(fx) c_i,
    /// ∂I/∂y = Σ_i k_i(fx) c'_i.
    #[inline(always)]
    pub fn sample<const C: usize>(&self, planes: &CubicPlanes<C>) -> [(f32, f32, f32); C] {
        let stride = planes.stride;
        let (mut col, mut col_dy) = ([[0.0f32; C]; 4], [[0.0f32; C]; 4]);
        for j in 0..4 {
            let row = &planes.data[self.corner + j * stride..][..4];
            for i in 0..4 {
                for c in 0..C {
                    col[i][c] += self.ky[j] * row[i][c];
                    col_dy[i][c] += self.dky[j] * row[i][c];
                }
            }
        }
        let mut out = [(0.0f32, 0.0f32, 0.0f32); C];
        for (c, o) in out.iter_mut().enumerate() {
            for i in 0..4 {
                o.0 += self.kx[i] * col[i][c];
                o.1 += self.dkx[i] * col[i][c];
                o.2 += self.kx[i] * col_dy[i][c];
            }
        }
        out
    }
}

/// [`Stencil::locate_clamped`] and [`Cubic::sample`] of a run of up to `N` points at once, each
/// point's numbers the same to the bit as the two functions give it: the points are located and
/// their weights computed lane by lane, so that those loops vectorise across the points; the
/// taps are read and their rows combined point by point, as whole 4·C-wide vectors (for the two
/// gradient channels, eight points' sums then transposed in registers); the columns are then
/// combined across the points again. The single-point sampler does the first and the
/// last part one point at a time, in scalar arithmetic.
pub struct CubicRun<const C: usize, const N: usize> {
    /// Whether each point lies in the frame.
    pub inside: [bool; N],
    /// Per channel: the value, ∂/∂x and ∂/∂y at each point.
    pub samples: [[[f32; N]; 3]; C],
    fx: [f32; N],
    fy: [f32; N],
    corner: [usize; N],
    kx: [[f32; N]; 4],
    dkx: [[f32; N]; 4],
    ky: [[f32; N]; 4],
    dky: [[f32; N]; 4],
    /// Per tap column and channel: Σ_j k_j(fy) I[j, i] and Σ_j k_j'(fy) I[j, i] at each point.
    columns: [[[f32; N]; C]; 4],
    columns_dy: [[[f32; N]; C]; 4],
}

impl<const C: usize, const N: usize> Default for CubicRun<C, N> {
    fn default() -> Self {
        CubicRun {
            inside: [false; N],
            samples: [[[0.0; N]; 3]; C],
            fx: [0.0; N],
            fy: [0.0; N],
            corner: [0; N],
            kx: [[0.0; N]; 4],
            dkx: [[0.0; N]; 4],
            ky: [[0.0; N]; 4],
            dky: [[0.0; N]; 4],
            columns: [[[0.0; N]; C]; 4],
            columns_dy: [[[0.0; N]; C]; 4],
        }
    }
}

impl<const C: usize, const N: usize> CubicRun<C, N> {
    /// Samples `planes` (of a `w × h` frame) at the first `n` of the points (`xs`, `ys`). The
    /// lanes from `n` on are computed from whatever the arrays hold there and never read.
    #[inline(always)]
    pub fn sample(&mut self, planes: &CubicPlanes<C>, (w, h): (usize, usize), xs: &[f32; N], ys: &[f32; N], n: usize) {
        let (mut x0, mut y0) = ([0u32; N], [0u32; N]);
        for k in 0..N {
            let (inside, st) = Stencil::locate_clamped(w, h, xs[k], ys[k]);
            self.inside[k] = inside;
            (self.fx[k], self.fy[k], x0[k], y0[k]) = (st.fx, st.fy, st.x0, st.y0);
        }
        // The top-left tap (x0 − 1, y0 − 1) is (x0, y0) in the planes padded by one pixel.
        const { assert!(PAD == 1) };
        lane_indices(&x0, &y0, planes.stride, planes.data.len(), &mut self.corner);
        for k in 0..N {
            let ((kx, dkx), (ky, dky)) = (keys(self.fx[k]), keys(self.fy[k]));
            for i in 0..4 {
                (self.kx[i][k], self.dkx[i][k], self.ky[i][k], self.dky[i][k]) = (kx[i], dkx[i], ky[i], dky[i]);
            }
        }
        if 4 * C == 8 && N.is_multiple_of(8) {
            self.columns_by_eights(planes, n);
        } else {
            self.columns_by_points(planes, n);
        }
        for c in 0..C {
            for k in 0..N {
                let mut o = (0.0f32, 0.0f32, 0.0f32);
                for i in 0..4 {
                    o.0 += self.kx[i][k] * self.columns[i][c][k];
                    o.1 += self.dkx[i][k] * self.columns[i][c][k];
                    o.2 += self.kx[i][k] * self.columns_dy[i][c][k];
                }
                (self.samples[c][0][k], self.samples[c][1][k], self.samples[c][2][k]) = o;
            }
        }
    }

    /// The column sums of the first `n` points, one point at a time: its four rows of taps
    /// combined as 4·C-wide vectors, then written lane by lane into `columns`.
    #[inline(always)]
    fn columns_by_points(&mut self, planes: &CubicPlanes<C>, n: usize) {
        let stride = planes.stride;
        for k in 0..n {
            let (mut col, mut col_dy) = ([[0.0f32; C]; 4], [[0.0f32; C]; 4]);
            for j in 0..4 {
                let row = &planes.data[self.corner[k] + j * stride..][..4];
                let (a, b) = (self.ky[j][k], self.dky[j][k]);
                for i in 0..4 {
                    for c in 0..C {
                        col[i][c] += a * row[i][c];
                        col_dy[i][c] += b * row[i][c];
                    }
                }
            }
            for i in 0..4 {
                for c in 0..C {
                    self.columns[i][c][k] = col[i][c];
                    self.columns_dy[i][c][k] = col_dy[i][c];
                }
            }
        }
    }

    /// [`CubicRun::columns_by_points`] for 4·C = 8 (the two gradient channels), eight points at a
    /// time: each point's rows combined as one f32x8 in the same order of operations, then the
    /// eight points' sums transposed in registers, so that each (tap column, channel) is stored
    /// as one vector across the points instead of sixteen scalar stores a point. Lanes from `n`
    /// up to the next multiple of 8 are computed from their clamped (in-frame) corners and never
    /// read.
    #[inline(always)]
    fn columns_by_eights(&mut self, planes: &CubicPlanes<C>, n: usize) {
        let stride = planes.stride;
        for block in (0..n.div_ceil(8)).map(|b| 8 * b) {
            let (mut cols, mut cols_dy) = ([f32x8::ZERO; 8], [f32x8::ZERO; 8]);
            for l in 0..8 {
                let k = block + l;
                let (mut col, mut col_dy) = (f32x8::ZERO, f32x8::ZERO);
                for j in 0..4 {
                    let row: [f32; 8] = planes.data[self.corner[k] + j * stride..][..4].as_flattened()[..8].try_into().expect("4 taps of 2 channels");
                    let taps = f32x8::from(row);
                    col += f32x8::splat(self.ky[j][k]) * taps;
                    col_dy += f32x8::splat(self.dky[j][k]) * taps;
                }
                (cols[l], cols_dy[l]) = (col, col_dy);
            }
            // Row m of the transposed block is entry m = i·C + c of the eight points' sums.
            let (t, t_dy) = (f32x8::transpose(cols), f32x8::transpose(cols_dy));
            for i in 0..4 {
                for c in 0..C {
                    self.columns[i][c][block..block + 8].copy_from_slice(&t[i * C + c].to_array());
                    self.columns_dy[i][c][block..block + 8].copy_from_slice(&t_dy[i * C + c].to_array());
                }
            }
        }
    }
}

/// [`Stencil::locate_clamped`] and [`Stencil::sample`] of a run of up to `N` points, for C planes
/// of one size, each point's numbers the same to the bit: the points are located lane by lane
/// (vectorised across them), their four taps read point by point, and the interpolation done
/// across the points again.
pub struct BilinearRun<const C: usize, const N: usize> {
    /// Whether each point lies in the frame.
    pub inside: [bool; N],
    /// Per channel: the value, ∂/∂x and ∂/∂y at each point.
    pub samples: [[[f32; N]; 3]; C],
    fx: [f32; N],
    fy: [f32; N],
    index: [usize; N],
    /// Per channel and corner (I00, I10, I01, I11): the tap of each point.
    taps: [[[f32; N]; 4]; C],
}

impl<const C: usize, const N: usize> Default for BilinearRun<C, N> {
    fn default() -> Self {
        BilinearRun { inside: [false; N], samples: [[[0.0; N]; 3]; C], fx: [0.0; N], fy: [0.0; N], index: [0; N], taps: [[[0.0; N]; 4]; C] }
    }
}

impl<const C: usize, const N: usize> BilinearRun<C, N> {
    /// Samples `planes` (each `w × h`) at the first `n` of the points (`xs`, `ys`). The lanes
    /// from `n` on are computed from whatever the arrays hold there and never read.
    #[inline(always)]
    pub fn sample(&mut self, planes: [&Plane; C], (w, h): (usize, usize), xs: &[f32; N], ys: &[f32; N], n: usize) {
        let (mut x0, mut y0) = ([0u32; N], [0u32; N]);
        for k in 0..N {
            let (inside, st) = Stencil::locate_clamped(w, h, xs[k], ys[k]);
            self.inside[k] = inside;
            (self.fx[k], self.fy[k], x0[k], y0[k]) = (st.fx, st.fy, st.x0, st.y0);
        }
        lane_indices(&x0, &y0, w, w * h, &mut self.index);
        for (plane, taps) in planes.iter().zip(&mut self.taps) {
            for k in 0..n {
                let (r0, r1) = (self.index[k], self.index[k] + w);
                (taps[0][k], taps[1][k], taps[2][k], taps[3][k]) = (plane.data[r0], plane.data[r0 + 1], plane.data[r1], plane.data[r1 + 1]);
            }
        }
        for (taps, out) in self.taps.iter().zip(&mut self.samples) {
            for k in 0..N {
                (out[0][k], out[1][k], out[2][k]) = bilinear([taps[0][k], taps[1][k], taps[2][k], taps[3][k]], self.fx[k], self.fy[k]);
            }
        }
    }
}

/// y0·stride + x0 of each lane (the index of a cell's top-left entry, [`Stencil::index`]), for a
/// plane of `len` entries. In u32 arithmetic when every index of the plane fits, which AVX2
/// multiplies eight lanes at a time where it has no 64-bit multiply; an in-plane index is below
/// `len`, so nothing wraps and the indices are the usize ones. Larger planes take usize.
#[inline(always)]
fn lane_indices<const N: usize>(x0: &[u32; N], y0: &[u32; N], stride: usize, len: usize, out: &mut [usize; N]) {
    if len <= u32::MAX as usize {
        let s = stride as u32;
        for k in 0..N {
            out[k] = (y0[k] * s + x0[k]) as usize;
        }
    } else {
        for k in 0..N {
            out[k] = y0[k] as usize * stride + x0[k] as usize;
        }
    }
}

/// A plane warped by a flow: `value[p] = img(p + flow(p))` with the derivatives with respect
/// to the flow at p, and the in-frame mask.
#[derive(Clone, Debug, Default)]
pub struct Warped {
    /// Warped values.
    pub value: Vec<f32>,
    /// ∂value/∂u.
    pub du: Vec<f32>,
    /// ∂value/∂v.
    pub dv: Vec<f32>,
    /// 1 where p + flow(p) is inside the frame, else 0.
    pub inside: Vec<f32>,
}

impl Warped {
    /// Warps `img` by `flow` (same size), in parallel over rows.
    pub fn new(img: &Plane, flow: &Flow) -> Self {
        let n = flow.pixels();
        let mut w = Warped { value: vec![0.0; n], du: vec![0.0; n], dv: vec![0.0; n], inside: vec![0.0; n] };
        w.update(img, flow);
        w
    }

    /// Re-warps in place (no allocation).
    pub fn update(&mut self, img: &Plane, flow: &Flow) {
        debug_assert_eq!((img.width, img.height), (flow.width, flow.height));
        let width = flow.width;
        let (u, v) = (flow.u(), flow.v());
        self.value
            .par_chunks_mut(width)
            .zip(self.du.par_chunks_mut(width))
            .zip(self.dv.par_chunks_mut(width))
            .zip(self.inside.par_chunks_mut(width))
            .enumerate()
            .for_each(|(y, (((val, du), dv), ins))| {
                let row = y * width;
                for x in 0..width {
                    let s = sample(img, x as f32 + u[row + x], y as f32 + v[row + x]);
                    val[x] = s.value;
                    du[x] = s.dx;
                    dv[x] = s.dy;
                    ins[x] = if s.inside { 1.0 } else { 0.0 };
                }
            });
    }
}

/// Resamples `src` to `width × height` with aligned pixel centres (bilinear), writing into `out`.
/// Used for upsampling flow between pyramid levels.
pub fn resample(src: &Plane, width: usize, height: usize, out: &mut [f32]) {
    let sx = src.width as f32 / width as f32;
    let sy = src.height as f32 / height as f32;
    let at = |i: usize, s: f32| (i as f32 + 0.5) * s - 0.5;
    if src.width < 2 || src.height < 2 {
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                *o = sample_any(src, at(x, sx), at(y, sy));
            }
        });
        return;
    }
    // The points of one output column share their source x, those of one row their source y:
    // each axis's cells are found once, as [`sample`] finds them, and each point's value is then
    // the bilinear formula on its four taps, in a loop with nothing else in it.
    let axis = |n: usize, size: usize, s: f32| -> Vec<(usize, f32)> { (0..n).map(|i| cell(at(i, s), size)).collect() };
    let (columns, rows, w) = (axis(width, src.width, sx), axis(height, src.height, sy), src.width);
    out.par_chunks_mut(width).zip(rows.par_iter()).for_each(|(row, &(y0, fy))| {
        let (r0, r1) = (&src.data[y0 * w..(y0 + 1) * w], &src.data[(y0 + 1) * w..(y0 + 2) * w]);
        for (o, &(x0, fx)) in row.iter_mut().zip(&columns) {
            *o = bilinear([r0[x0], r0[x0 + 1], r1[x0], r1[x0 + 1]], fx, fy).0;
        }
    });
}

/// Clamped bilinear sample that also works for planes of width or height 1.
#[inline]
fn sample_any(src: &Plane, x: f32, y: f32) -> f32 {
    if src.width >= 2 && src.height >= 2 {
        return sample(src, x, y).value;
    }
    let xi = x.round().clamp(0.0, (src.width - 1) as f32) as usize;
    let yi = y.round().clamp(0.0, (src.height - 1) as f32) as usize;
    src.data[yi * src.width + xi]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> Plane {
        // I = 2x + 3y + xy: bilinear interpolation is exact for it.
        let (w, h) = (6, 5);
        let data = (0..w * h).map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            2.0 * x + 3.0 * y + x * y
        });
        Plane::from_vec(w, h, data.collect())
    }

    /// Resampling by axes is the per-point sampler's value at every pixel centre, to the bit:
    /// down and up, by factors that are not whole, and planes of one row or column.
    #[test]
    fn resample_is_the_point_sampler_to_the_bit() {
        let mut rng = data_synth::rng::Rng::new(12);
        for ((w, h), (ow, oh)) in [((37, 23), (31, 20)), ((37, 23), (80, 51)), ((8, 8), (3, 2)), ((1, 9), (4, 5)), ((7, 1), (3, 3)), ((2, 2), (5, 7))] {
            let src = Plane::from_vec(w, h, (0..w * h).map(|_| (rng.normal() * 4.0) as f32).collect());
            let mut out = vec![0.0; ow * oh];
            resample(&src, ow, oh, &mut out);
            let (sx, sy) = (w as f32 / ow as f32, h as f32 / oh as f32);
            for y in 0..oh {
                for x in 0..ow {
                    let want = sample_any(&src, (x as f32 + 0.5) * sx - 0.5, (y as f32 + 0.5) * sy - 0.5);
                    assert_eq!(out[y * ow + x].to_bits(), want.to_bits(), "{w}x{h} → {ow}x{oh} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn bilinear_is_exact_on_bilinear_functions() {
        let img = ramp();
        for &(x, y) in &[(0.0, 0.0), (1.25, 2.5), (4.9, 3.99), (5.0, 4.0), (2.5, 0.1)] {
            let s = sample(&img, x, y);
            assert!((s.value - (2.0 * x + 3.0 * y + x * y)).abs() < 1e-4, "{x},{y}: {}", s.value);
            assert!((s.dx - (2.0 + y)).abs() < 1e-4);
            assert!((s.dy - (3.0 + x)).abs() < 1e-4);
            assert!(s.inside);
        }
    }

    #[test]
    fn stencil_agrees_with_sample_inside_and_rejects_outside() {
        let img = ramp();
        for &(x, y) in &[(0.0, 0.0), (1.25, 2.5), (4.9, 3.99), (5.0, 4.0)] {
            let s = sample(&img, x, y);
            let (v, dx, dy) = Stencil::locate(6, 5, x, y).unwrap().sample(&img.data);
            assert_eq!((v, dx, dy), (s.value, s.dx, s.dy));
        }
        for &(x, y) in &[(0.0, 0.0), (1.25, 2.5), (4.9, 3.99), (5.0, 4.0)] {
            let (inside, st) = Stencil::locate_clamped(6, 5, x, y);
            assert!(inside);
            assert_eq!(st.sample(&img.data), Stencil::locate(6, 5, x, y).unwrap().sample(&img.data));
        }
        for &(x, y) in &[(-0.1, 1.0), (1.0, f32::NAN), (7.0, 9.0), (f32::NEG_INFINITY, 2.0)] {
            let (inside, st) = Stencil::locate_clamped(6, 5, x, y);
            assert!(!inside);
            assert!(st.index + st.stride + 1 < img.data.len() && st.sample(&img.data).0.is_finite());
        }
        assert!(Stencil::locate(6, 5, -0.1, 1.0).is_none());
        assert!(Stencil::locate(6, 5, 1.0, f32::NAN).is_none());
    }

    #[test]
    fn outside_is_clamped_with_zero_derivative() {
        let img = ramp();
        let s = sample(&img, -3.0, 2.0);
        assert!(!s.inside);
        assert_eq!(s.dx, 0.0);
        assert!((s.value - sample(&img, 0.0, 2.0).value).abs() < 1e-6);
        let s = sample(&img, f32::NAN, 1.0);
        assert!(s.value.is_finite());
    }

    /// Keys' kernel reproduces quadratics exactly where all 16 taps are inside (Keys 1981), with
    /// their exact derivatives; at the border the repeated edge is the clamped sampler's rule.
    #[test]
    fn bicubic_is_exact_on_quadratics_and_interpolates() {
        let (w, h) = (9, 8);
        let q = |x: f32, y: f32| 1.0 + 2.0 * x + 3.0 * y + 0.5 * x * x - 0.25 * x * y + 0.3 * y * y;
        let img = Plane::from_vec(w, h, (0..w * h).map(|i| q((i % w) as f32, (i / w) as f32)).collect());
        let planes = CubicPlanes::new([&img]);
        for &(x, y) in &[(1.0, 1.0), (2.25, 3.5), (5.9, 4.01), (3.5, 5.75), (6.0, 6.0)] {
            let (v, dx, dy) = Stencil::locate(w, h, x, y).unwrap().cubic().sample(&planes)[0];
            assert!((v - q(x, y)).abs() < 1e-4, "value at {x},{y}: {v} against {}", q(x, y));
            assert!((dx - (2.0 + x - 0.25 * y)).abs() < 1e-4, "∂x at {x},{y}: {dx}");
            assert!((dy - (3.0 - 0.25 * x + 0.6 * y)).abs() < 1e-4, "∂y at {x},{y}: {dy}");
        }
        // Every pixel centre, borders included, returns the pixel itself.
        for i in 0..w * h {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            assert!((Stencil::locate(w, h, x, y).unwrap().cubic().sample(&planes)[0].0 - img.data[i]).abs() < 1e-4);
        }
    }

    /// The padded, interleaved sampler is the 4×4 sum by definition, taps clamped into the frame,
    /// at every kind of position (interior, every border, the last row and column), and each of
    /// several channels equals that channel sampled alone.
    #[test]
    fn bicubic_channels_match_the_clamped_definition() {
        let (w, h) = (7, 5);
        let mut rng = data_synth::rng::Rng::new(9);
        let mut plane = || Plane::from_vec(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect());
        let (a, b) = (plane(), plane());
        let (both, alone) = (CubicPlanes::new([&a, &b]), CubicPlanes::new([&b]));
        let mut points = vec![(6.0, 4.0), (0.0, 0.0), (5.99, 3.5), (0.3, 4.0), (6.0, 0.7)];
        points.extend((0..40).map(|_| (rng.uniform() as f32 * 6.0, rng.uniform() as f32 * 4.0)));
        for (x, y) in points {
            let st = Stencil::locate(w, h, x, y).unwrap();
            let (kx, dkx) = keys(st.fx);
            let (ky, dky) = keys(st.fy);
            let mut def = (0.0f64, 0.0f64, 0.0f64);
            for j in 0..4 {
                for i in 0..4 {
                    let p = a.at_clamped(st.x0 as isize - 1 + i as isize, st.y0 as isize - 1 + j as isize) as f64;
                    def.0 += (ky[j] * kx[i]) as f64 * p;
                    def.1 += (ky[j] * dkx[i]) as f64 * p;
                    def.2 += (dky[j] * kx[i]) as f64 * p;
                }
            }
            let [sa, sb] = st.cubic().sample(&both);
            for (got, want) in [(sa.0, def.0), (sa.1, def.1), (sa.2, def.2)] {
                assert!((got as f64 - want).abs() < 1e-5, "at ({x}, {y}): {got} against {want}");
            }
            assert_eq!(sb, st.cubic().sample(&alone)[0], "at ({x}, {y})");
        }
    }

    /// The reason for the kernel: its derivative is continuous across pixel columns, where the
    /// bilinear one jumps.
    #[test]
    fn bicubic_derivative_is_continuous_across_pixels() {
        let (w, h) = (8, 6);
        let mut rng = data_synth::rng::Rng::new(5);
        let img = Plane::from_vec(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect());
        let planes = CubicPlanes::new([&img]);
        let at = |x: f32| Stencil::locate(w, h, x, 2.5).unwrap();
        let (mut cubic_jump, mut linear_jump) = (0.0f32, 0.0f32);
        for x0 in 2..5 {
            let (l, r) = (at(x0 as f32 - 1e-3), at(x0 as f32 + 1e-3));
            cubic_jump = cubic_jump.max((l.cubic().sample(&planes)[0].1 - r.cubic().sample(&planes)[0].1).abs());
            linear_jump = linear_jump.max((l.sample(&img.data).1 - r.sample(&img.data).1).abs());
        }
        println!("largest ∂x jump across a column: bicubic {cubic_jump:.1e}, bilinear {linear_jump:.1e}");
        assert!(cubic_jump < 0.01, "bicubic ∂x jumps by {cubic_jump}");
        assert!(linear_jump > 0.1, "the random plane should make bilinear ∂x jump ({linear_jump})");
    }
}
