//! The library's front door: an [`Estimator`] holds the solver's settings and where each solve
//! starts (the built-in network, as the command line does), and turns two frames into a flow.

use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::io::image::to_gray;
use crate::net::default_model::default_model;
use crate::net::weights::Model;
use crate::plane::Plane;
use crate::solver::{self, Refined, RefineConfig};
use image::DynamicImage;

/// Where a solve starts.
#[derive(Clone, Debug)]
pub enum Start {
    /// From zero.
    Zero,
    /// From the network's prediction (frames too small for the network start from zero).
    Network(Box<Model>),
    /// From a given flow of the frames' size (its unknown vectors start from zero).
    Flow(Flow),
}

impl Start {
    /// The built-in network.
    pub fn network() -> Result<Start> {
        Ok(Start::Network(Box::new(default_model()?)))
    }

    /// The starting flow for a pair (`None`: from zero). Featureless frames get none: the solve
    /// returns zero flow for them, and the network's pass over a large frame would cost more
    /// than anything else (8192×8192: 45 s and 8 GB, for a flow that is thrown away).
    pub fn flow(&self, first: &Plane, second: &Plane) -> Result<Option<Flow>> {
        if crate::solver::start::featureless(first) || crate::solver::start::featureless(second) {
            return Ok(None);
        }
        Ok(match self {
            Start::Zero => None,
            Start::Flow(f) => Some(f.clone()),
            Start::Network(m) if first.width < m.net.min_side() || first.height < m.net.min_side() => None,
            Start::Network(m) => Some(m.net.infer(&m.params, first, second)?),
        })
    }
}

/// Dense optical flow between two frames, with the command line's defaults.
///
/// ```
/// # fn main() -> epiflow::Result<()> {
/// let first = image::open("examples/pair/000000/frame1.png").expect("frame");
/// let second = image::open("examples/pair/000000/frame2.png").expect("frame");
/// let flow = epiflow::Estimator::new()?.flow(&first, &second)?;
/// assert_eq!((flow.width, flow.height), (first.width() as usize, first.height() as usize));
/// let array = flow.to_array(); // H×W×2, [y, x, 0] = u (right), [y, x, 1] = v (down)
/// assert_eq!(array.shape(), &[flow.height, flow.width, 2]);
/// # Ok(()) }
/// ```
#[derive(Clone, Debug)]
pub struct Estimator {
    /// The solver's settings.
    pub config: RefineConfig,
    /// Where each solve starts.
    pub start: Start,
}

impl Estimator {
    /// The default settings, starting from the built-in network: what `epiflow refine` does.
    pub fn new() -> Result<Estimator> {
        Ok(Estimator { config: RefineConfig::default(), start: Start::network()? })
    }

    /// The given settings and start.
    pub fn with(config: RefineConfig, start: Start) -> Result<Estimator> {
        config.validate()?;
        Ok(Estimator { config, start })
    }

    /// The flow mapping `first` onto `second`: pixel (x, y) of the first frame moves to
    /// (x + u, y + v). Images of any depth (8 or 16 bits, float) and layout (gray, gray and
    /// alpha, RGB, RGBA) are taken to luma as `epiflow refine` takes its files.
    pub fn flow(&self, first: &DynamicImage, second: &DynamicImage) -> Result<Flow> {
        Ok(self.solve(&to_gray(first), &to_gray(second))?.forward)
    }

    /// The whole solve of two luma planes (values in [0, 1]): forward and backward flow, the
    /// visibility mask and the report.
    pub fn solve(&self, first: &Plane, second: &Plane) -> Result<Refined> {
        solver::check_inputs(first, second, None)?;
        let init = self.start.flow(first, second)?;
        solver::refine_owned(first, second, &self.config, init)
    }
}

impl Plane {
    /// A plane from an H×W array (row-major or not).
    pub fn from_array(a: ndarray::ArrayView2<'_, f32>) -> Plane {
        let (h, w) = a.dim();
        Plane::from_vec(w, h, a.iter().copied().collect())
    }

    /// The plane as an H×W array.
    pub fn to_array(&self) -> ndarray::Array2<f32> {
        ndarray::Array2::from_shape_vec((self.height, self.width), self.data.clone()).expect("the plane's length is width × height")
    }
}

impl Flow {
    /// The flow as an H×W×2 array: `[y, x, 0]` is u, `[y, x, 1]` is v.
    pub fn to_array(&self) -> ndarray::Array3<f32> {
        let n = self.pixels();
        ndarray::Array3::from_shape_fn((self.height, self.width, 2), |(y, x, c)| self.data[c * n + y * self.width + x])
    }

    /// A flow from an H×W×2 array (any memory order).
    pub fn from_array(a: ndarray::ArrayView3<'_, f32>) -> Result<Flow> {
        let (h, w, c) = a.dim();
        if c != 2 {
            return Err(Error::Invalid(format!("a flow array is H×W×2, this one is {h}×{w}×{c}")));
        }
        let mut f = Flow::zeros(w, h);
        let (u, v) = f.planes_mut();
        for ((y, x, k), &value) in a.indexed_iter() {
            if k == 0 {
                u[y * w + x] = value;
            } else {
                v[y * w + x] = value;
            }
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Featureless frames start from nothing, whatever the start: no network pass, no given flow.
    #[test]
    fn featureless_frames_get_no_start() {
        let flat = Plane::from_vec(40, 40, vec![0.2; 1600]);
        let textured = Plane::from_vec(40, 40, (0..1600).map(|i| ((i * 37) % 101) as f32 / 100.0).collect());
        let given = Start::Flow(Flow::constant(40, 40, 1.0, 0.0));
        assert!(given.flow(&flat, &textured).unwrap().is_none());
        assert!(Start::network().unwrap().flow(&textured, &flat).unwrap().is_none());
        assert!(given.flow(&textured, &textured).unwrap().is_some());
        assert!(Start::network().unwrap().flow(&textured, &textured).unwrap().is_some());
    }

    #[test]
    fn arrays_round_trip_bit_exactly_and_a_wrong_shape_is_refused() {
        let data: Vec<f32> = (0..2 * 5 * 3).map(|i| i as f32 * 0.37 - 2.0).collect();
        let f = Flow::new(5, 3, data).unwrap();
        let a = f.to_array();
        assert_eq!(a[[2, 4, 0]], f.u()[2 * 5 + 4]);
        assert_eq!(a[[1, 3, 1]], f.v()[5 + 3]);
        assert_eq!(Flow::from_array(a.view()).unwrap(), f);
        // Another memory order gives the same flow.
        let fortran = a.t().as_standard_layout().into_owned().reversed_axes();
        assert!(!fortran.is_standard_layout());
        assert_eq!(Flow::from_array(fortran.view()).unwrap(), f);
        assert!(Flow::from_array(ndarray::Array3::<f32>::zeros((3, 5, 3)).view()).is_err());
        assert!(Flow::new(5, 3, vec![0.0; 7]).is_err());
        let p = Plane::new(4, 2, (0..8).map(|i| i as f32).collect()).unwrap();
        assert_eq!(Plane::from_array(p.to_array().view()), p);
    }
}
