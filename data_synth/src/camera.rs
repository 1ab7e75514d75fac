//! Pinhole cameras and two-view geometry. World = first camera's frame; the second camera maps a
//! world point X to R X + t. Pixel coordinates: x = K X_cam / z, (0, 0) the centre of the
//! top-left pixel.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Intrinsics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length in pixels (square pixels).
    pub f: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl Intrinsics {
    /// K as a matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.f, 0.0, self.cx, 0.0, self.f, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a camera-frame point; `None` behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-9).then(|| (self.f * p.x / p.z + self.cx, self.f * p.y / p.z + self.cy))
    }

    /// The viewing ray through pixel (x, y), in the camera frame (z = 1).
    pub fn ray(&self, x: f64, y: f64) -> Vector3<f64> {
        Vector3::new((x - self.cx) / self.f, (y - self.cy) / self.f, 1.0)
    }
}

/// A rigid motion X ↦ R X + t.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rigid {
    /// Rotation.
    pub r: Matrix3<f64>,
    /// Translation.
    pub t: Vector3<f64>,
}

impl Rigid {
    /// The identity.
    pub fn identity() -> Self {
        Rigid { r: Matrix3::identity(), t: Vector3::zeros() }
    }

    /// Applies the motion.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }

    /// The inverse motion.
    pub fn inverse(&self) -> Rigid {
        let rt = self.r.transpose();
        Rigid { r: rt, t: -(rt * self.t) }
    }

    /// `self` after `first`: X ↦ self(first(X)).
    pub fn after(&self, first: &Rigid) -> Rigid {
        Rigid { r: self.r * first.r, t: self.r * first.t + self.t }
    }

    /// Rotation by the vector ω (axis × angle, Rodrigues) about `centre`, then translation by `t`.
    pub fn about(omega: Vector3<f64>, centre: Vector3<f64>, t: Vector3<f64>) -> Rigid {
        let r = nalgebra::Rotation3::new(omega).into_inner();
        Rigid { r, t: centre - r * centre + t }
    }
}

/// \[a\]ₓ, the cross-product matrix.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Fundamental matrix of a point set moving by `relative` (first camera frame → second camera
/// frame), both views with intrinsics K: F = K⁻ᵀ \[t\]ₓ R K⁻¹, so x₂ᵀ F x₁ = 0. Scaled to unit
/// Frobenius norm.
pub fn fundamental(k: &Intrinsics, relative: &Rigid) -> Matrix3<f64> {
    let ki = k.matrix().try_inverse().expect("K is invertible");
    let f = ki.transpose() * skew(&relative.t) * relative.r * ki;
    let n = f.norm();
    if n > 0.0 { f / n } else { f }
}
