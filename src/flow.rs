//! The flow field: planar u (right) and v (down) in pixels, stored as one contiguous buffer
//! `[u_0 … u_{N-1}, v_0 … v_{N-1}]` so that the optimiser's parameter vector *is* the field.
//!
//! Convention: pixel (x, y) of the first frame moves to (x + u, y + v) in the second.


/// A dense flow field (u, v) of `width × height` pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Flow {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `2 * width * height` values: the u plane, then the v plane.
    pub data: Vec<f32>,
}

impl Flow {
    /// The zero field.
    pub fn zeros(width: usize, height: usize) -> Self {
        Flow { width, height, data: vec![0.0; 2 * width * height] }
    }

    /// Wraps a buffer of `2 * width * height` values (the u plane, then the v plane); a buffer
    /// of another length is an error.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> crate::error::Result<Self> {
        let n = width.saturating_mul(height).saturating_mul(2);
        if data.len() != n {
            return Err(crate::error::Error::Invalid(format!("a {width}x{height} flow needs {n} values, got {}", data.len())));
        }
        Ok(Flow { width, height, data })
    }

    /// [`Flow::new`] where the length is right by construction.
    pub(crate) fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), 2 * width * height, "flow data length");
        Flow { width, height, data }
    }

    /// A constant field.
    pub fn constant(width: usize, height: usize, u: f32, v: f32) -> Self {
        let n = width * height;
        let mut data = vec![u; 2 * n];
        data[n..].fill(v);
        Flow { width, height, data }
    }

    /// The field with every vector reversed: −V, the backward flow a forward flow gives where the
    /// motion is locally a translation.
    pub fn negated(&self) -> Self {
        Flow { width: self.width, height: self.height, data: self.data.iter().map(|&x| -x).collect() }
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// The u plane.
    pub fn u(&self) -> &[f32] {
        &self.data[..self.pixels()]
    }

    /// The v plane.
    pub fn v(&self) -> &[f32] {
        &self.data[self.pixels()..]
    }

    /// Both planes, mutably.
    pub fn planes_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        let n = self.pixels();
        self.data.split_at_mut(n)
    }

    /// Sets every value to zero (keeps the allocation).
    pub fn clear(&mut self) {
        self.data.fill(0.0);
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|x| x.is_finite())
    }
}
