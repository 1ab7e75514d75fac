"""Dense optical flow on the CPU, with no labelled data.

epiflow's solver (a coarse-to-fine variational energy of brightness, gradient and census
constancy with edge-aware smoothness and epipolar terms, minimised by L-BFGS on analytic
gradients, started by a small network) as a Python module::

    import epiflow
    first, second = epiflow.read_image("frame1.png"), epiflow.read_image("frame2.png")
    uv = epiflow.flow(first, second)              # H×W×2 float32: uv[y, x] = (u, v)
    epiflow.write_image("flow.png", epiflow.flow_to_color(uv))

Pixel (x, y) of the first frame moves to (x + u, y + v) in the second, as with
``epiflow refine``; the same frames and settings give the same bytes as the command's ``.flo``.

Frames are numpy arrays: uint8, uint16 or float (values in [0, 1]), grey (H×W) or colour
(H×W×3; H×W×4 drops the alpha), in any memory order. The solver's settings are keywords named
as the command line's flags (``smooth1=0.02`` for ``--smooth1 0.02``, ``no_rematch=True`` for
``--no-rematch``; the occlusion test ``--occlusion`` is ``occlusion_test``). Errors are Python
exceptions with the command line's messages: ``TypeError`` for an array of the wrong kind,
``ValueError`` for bad values, files and settings, ``OSError`` for files that cannot be read or
written. The solver releases the GIL, so that Python threads solve side by side.

Pseudo-labels: :class:`Teacher` gives ``epiflow distill-data``'s outputs for a pair;
:mod:`epiflow.distributed` labels a tree of frames on a Ray cluster.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterator, List, Literal, Optional, Sequence, Tuple, Union, overload

import numpy as np

from . import _epiflow

__version__: str = _epiflow.__version__

__all__ = [
    "flow",
    "FlowResult",
    "read_flow",
    "write_flow",
    "read_image",
    "write_image",
    "flow_to_color",
    "segment",
    "Segmentation",
    "synth",
    "Synth",
    "SynthPair",
    "Teacher",
    "Labels",
    "Pair",
    "discover",
]

PathLike = Union[str, "os.PathLike[str]"]
#: Where a solve starts: ``None`` or ``"net"`` (the network), ``"zero"``, a flow file, or an
#: H×W×2 flow array of the frames' size.
Init = Union[None, str, "os.PathLike[str]", np.ndarray]
Preset = Literal["default", "fast", "accurate"]


def _settings(preset: str, settings: dict) -> dict:
    if "preset" in settings:
        raise TypeError("preset is given once, as the preset keyword")
    return {"preset": preset, **settings}


def _array(a: Any) -> Any:
    # PIL images, lists and array-likes become arrays; an ndarray is passed as it is.
    if isinstance(a, (str, bytes, os.PathLike)):
        raise TypeError(f"expected an array, got the path {a!r}: read a frame with epiflow.read_image(path), "
                        "a flow with epiflow.read_flow(path)")
    return a if isinstance(a, np.ndarray) else np.asarray(a)


def _init(init: Init) -> Any:
    return _array(init) if init is not None and not isinstance(init, (str, os.PathLike)) else init


@dataclass(frozen=True)
class FlowResult:
    """The outputs of one solve, as asked of :func:`flow`.

    ``np.asarray(result)`` is the forward flow.
    """

    #: Forward flow, H×W×2 float32.
    forward: np.ndarray
    #: Backward flow (second frame to first), H×W×2 float32, with ``backward=True``.
    backward: Optional[np.ndarray] = None
    #: Occlusion of the first frame's pixels, H×W bool (True: occluded; the forward-backward
    #: test of the solve), with ``occlusion=True``.
    occlusion: Optional[np.ndarray] = None
    #: Confidence of each forward vector, H×W float32 in [0, 1] (``distill-data``'s), with
    #: ``confidence=True``.
    confidence: Optional[np.ndarray] = None
    #: What the solve did, as ``refine --report`` writes it (config, phases, per-level
    #: energies, iterations and seconds), with ``report=True``.
    report: Optional[dict] = None

    def __array__(self, dtype: Any = None, copy: Optional[bool] = None) -> np.ndarray:
        return self.forward if dtype is None else self.forward.astype(dtype)


@overload
def flow(first: Any, second: Any, *, preset: Preset = ..., init: Init = ..., model: Optional[PathLike] = ...,
         backward: Literal[False] = ..., occlusion: Literal[False] = ..., confidence: Literal[False] = ...,
         report: Literal[False] = ..., threads: Optional[int] = ..., **settings: Any) -> np.ndarray: ...
@overload
def flow(first: Any, second: Any, *, preset: Preset = ..., init: Init = ..., model: Optional[PathLike] = ...,
         backward: bool = ..., occlusion: bool = ..., confidence: bool = ..., report: bool = ...,
         threads: Optional[int] = ..., **settings: Any) -> Union[np.ndarray, FlowResult]: ...


def flow(first, second, *, preset="default", init=None, model=None, backward=False, occlusion=False,
         confidence=False, report=False, threads=None, **settings):
    """The optical flow from ``first`` to ``second``, H×W×2 float32: ``[y, x] = (u, v)``.

    Args:
        first, second: the frames, numpy arrays of one size (see the module's notes).
        preset: ``"default"``, ``"fast"`` (about two fifths of the time) or ``"accurate"`` (1.6–1.9
            times the time; better on Middlebury, Sintel final and KITTI 2012, worse on Flying
            Chairs, Sintel clean and the stereo pair).
        init: where the solve starts: ``None``/``"net"`` the built-in network (or ``model``),
            ``"zero"``, a flow file (.flo, KITTI .png, .npy) or an H×W×2 array.
        model: network weights (.safetensors) for ``init="net"``.
        backward, occlusion, confidence, report: also return the backward flow, the occlusion
            mask, the confidence or the report; with any of them the result is a
            :class:`FlowResult`.
        threads: worker threads of this call (default: one per core).
        **settings: the solver's settings, named as the command line's flags (``smooth1``,
            ``iterations``, ``epipolar="none"``, ``occlusion_test="none"``, ``max_memory="4G"``, …;
            ``epiflow refine --help-all`` lists them with their defaults).

    Returns:
        The forward flow, or a :class:`FlowResult` when more was asked.

    Raises:
        TypeError: a frame is not an array of an accepted dtype.
        ValueError: frames of another shape or size, values outside [0, 1], an unknown setting
            or a value out of its range, a solve larger than the memory allows.
    """
    out = _epiflow.solve(_array(first), _array(second), _settings(preset, settings), _init(init), model,
                         backward, occlusion, confidence, report, threads)
    if not (backward or occlusion or confidence or report):
        return out["forward"]
    rep = out.get("report")
    return FlowResult(forward=out["forward"], backward=out.get("backward"), occlusion=out.get("occlusion"),
                      confidence=out.get("confidence"), report=json.loads(rep) if rep is not None else None)


@overload
def read_flow(path: PathLike, *, valid: Literal[False] = ...) -> np.ndarray: ...
@overload
def read_flow(path: PathLike, *, valid: Literal[True]) -> Tuple[np.ndarray, np.ndarray]: ...


def read_flow(path, *, valid=False):
    """A flow file (.flo, KITTI 16-bit .png, .npy) as H×W×2 float32.

    Vectors the file marks unknown (.flo's 1e9, KITTI's invalid pixels, non-finite values) are
    NaN. With ``valid=True``, also the H×W bool mask of the known ones.
    """
    f, ok = _epiflow.read_flow(os.fspath(path))
    f[~ok] = np.nan
    return (f, ok) if valid else f


def write_flow(path: PathLike, flow: Any) -> None:
    """Writes an H×W×2 flow in the format of the path's extension (.flo, KITTI .png, .npy).

    The file is whole or absent: it is written to a temporary beside it and renamed. A KITTI PNG
    holds ±512 px; vectors beyond are written as invalid, with a warning. NaN vectors are
    written as unknown.
    """
    path = os.fspath(path)
    f = _array(flow)
    lost = _epiflow.unrepresentable(path, f)
    if lost:
        warnings.warn(f"{path}: {lost} vectors are beyond the ±512 px a KITTI PNG holds and are written as invalid "
                      "(use .flo or .npy to keep them)", stacklevel=2)
    _epiflow.write_flow(path, f)


def read_image(path: PathLike) -> np.ndarray:
    """A frame file (PNG, JPEG, PPM) decoded as ``epiflow refine`` decodes it.

    H×W for grey, H×W×3 (or ×2, ×4 with alpha) for colour; uint8, or uint16 for 16-bit PNGs.
    """
    return _epiflow.read_image(os.fspath(path))


def write_image(path: PathLike, image: Any) -> None:
    """Writes an image array as a PNG: uint8 or uint16, H×W (grey) or H×W×3 (×2, ×4 with alpha).

    The file is whole or absent. ``write_image("flow.png", flow_to_color(uv))`` saves a flow's
    picture.
    """
    _epiflow.write_image(os.fspath(path), _array(image))


def flow_to_color(flow: Any, max_flow: Optional[float] = None) -> np.ndarray:
    """The colour-wheel picture of a flow (Middlebury's), H×W×3 uint8, as ``refine --viz`` draws it.

    The hue is the direction, the saturation the magnitude relative to ``max_flow`` (default:
    the flow's largest magnitude). Unknown (NaN) vectors are black.
    """
    return _epiflow.flow_to_color(_array(flow), max_flow)


@dataclass(frozen=True)
class Segmentation:
    """The rigid motions of a pair (``epiflow segment``)."""

    #: Motion id of every pixel of the first frame, H×W uint8 (0: the largest motion; occluded
    #: pixels take their neighbours').
    labels: np.ndarray
    #: Each motion's fundamental matrix (3×3, x₂ᵀ F x₁ = 0, unit norm), by id.
    fundamentals: List[np.ndarray]
    #: Pixels of each motion, by id.
    pixels: List[int]
    #: The forward flow segmented (the one given, or the one solved).
    flow: np.ndarray


def segment(first: Any, second: Any, *, flow: Any = None, flow_backward: Any = None, motions: Optional[int] = None,
            samples: Optional[int] = None, lambda_: Optional[float] = None, motion_cost: Optional[float] = None,
            boundary: Optional[float] = None, max_pixels: Optional[int] = None, interior_px: Optional[float] = None,
            preset: Preset = "default", init: Init = None, model: Optional[PathLike] = None,
            threads: Optional[int] = None, **settings: Any) -> Segmentation:
    """Segments the motion from ``first`` to ``second`` into rigid motions, each with its F.

    Args:
        flow: segment this forward flow as it is instead of solving one; ``flow_backward``, its
            backward flow, adds the occlusion test (without it every pixel is segmented).
        motions: the number of motions (default: chosen by the cost per motion).
        samples: sampled points of the self-expression (default 800).
        lambda_: λ of the self-expression (default 10).
        motion_cost: the mean residual (px) a motion must save to be kept (default 0.02).
        boundary: the price of a label boundary between pixels of equal intensity (default 1).
        max_pixels: the largest frame searched at full resolution (default 100 000).
        interior_px: each F is refitted to its pixels at least this far from another motion's
            (default 8).
        preset, init, model, threads, settings: as for :func:`flow`; without ``epipolar`` the
            solve has no epipolar term (no camera F pulls a flow of several motions).
    """
    params = dict(motions=motions, samples=samples, lambda_=lambda_, motion_cost=motion_cost, boundary=boundary,
                  max_pixels=max_pixels, interior_px=interior_px)
    given = None if flow is None else _array(flow)
    given_b = None if flow_backward is None else _array(flow_backward)
    out = _epiflow.segment(_array(first), _array(second), _settings(preset, settings), params, "epipolar" in settings,
                           given, given_b, _init(init), model, threads)
    return Segmentation(labels=out["labels"], fundamentals=[np.array(f) for f in out["fundamentals"]],
                        pixels=list(out["pixels"]), flow=out["flow"])


@dataclass(frozen=True)
class SynthPair:
    """A synthetic pair with its exact ground truth (one folder of ``epiflow synth``)."""

    #: The pair's index in its stream.
    index: int
    #: The frames, H×W float32 in [0, 1] (``synth`` writes them rounded to 8 bits).
    frame1: np.ndarray
    frame2: np.ndarray
    #: Exact forward and backward flow, H×W×2 float32.
    flow: np.ndarray
    flow_backward: np.ndarray
    #: Occlusion of frame 1's pixels in frame 2 (and of frame 2's in frame 1), H×W bool.
    occlusion: np.ndarray
    occlusion_backward: np.ndarray
    #: Motion id of each pixel of frame 1 (0: the static world), H×W uint8.
    labels: np.ndarray
    #: The static world's fundamental matrix, 3×3 (x₂ᵀ F x₁ = 0, unit norm).
    F: np.ndarray
    #: Every motion's F, by id (0 is ``F``).
    fundamentals: List[np.ndarray]
    #: The scene's geometry: intrinsics, camera motion, objects (``scene.json``).
    meta: dict = field(repr=False)


class Synth(Sequence[SynthPair]):
    """A stream of synthetic pairs (see :func:`synth`): indexable, iterable and, with a count,
    sized, so it serves as a PyTorch ``Dataset`` as it is, or as the source of an
    ``IterableDataset``."""

    def __init__(self, count: Optional[int], seed: int, start: int, settings: dict):
        if count is not None and count < 0:
            raise ValueError(f"count must be ≥ 0, got {count}")
        if start < 0:
            raise ValueError(f"start must be ≥ 0, got {start}")
        self._stream = _epiflow.SynthStream(settings, seed)
        self.count, self.seed, self.start = count, seed, start

    def __len__(self) -> int:
        if self.count is None:
            raise TypeError("an endless stream (count=None) has no length")
        return self.count

    def __getitem__(self, i):  # type: ignore[override]
        if isinstance(i, slice):
            if self.count is None:
                raise TypeError("an endless stream (count=None) is not sliced")
            return [self[k] for k in range(*i.indices(self.count))]
        i = int(i)
        if self.count is not None:
            if i < 0:
                i += self.count
            if not 0 <= i < self.count:
                raise IndexError(f"pair {i} of a stream of {self.count}")
        elif i < 0:
            raise IndexError("an endless stream (count=None) has no negative indices")
        d = self._stream.pair(self.start + i)
        meta = json.loads(d["meta"])
        # scene.json holds each F as nalgebra stores it, column by column.
        fs = [np.array(o["f"], dtype=np.float64).reshape(3, 3, order="F") for o in meta["objects"]]
        return SynthPair(index=self.start + i, frame1=d["frame1"], frame2=d["frame2"], flow=d["flow"],
                         flow_backward=d["flow_backward"], occlusion=d["occlusion"],
                         occlusion_backward=d["occlusion_backward"], labels=d["labels"], F=fs[0], fundamentals=fs,
                         meta=meta)

    def __iter__(self) -> Iterator[SynthPair]:
        i = 0
        while self.count is None or i < self.count:
            yield self[i]
            i += 1


def synth(count: Optional[int] = None, *, seed: int = 0, start: int = 0, width: int = 512, height: int = 384,
          objects: Union[int, Tuple[int, int]] = (0, 3), motion: float = 1.0, nuisances: bool = False,
          depth: Tuple[float, float] = (8.0, 14.0), stereo: bool = False, textures: Optional[PathLike] = None,
          leaves: int = 0) -> Synth:
    """Synthetic pairs with exact flow, occlusion, motion labels and F: ``epiflow synth``'s stream.

    Pair ``start + i`` of the stream ``seed`` is the same whatever ``count`` is, and the same as
    the folder ``epiflow synth --seed SEED`` writes for that index.

    Args:
        count: the number of pairs (None: endless).
        objects: moving objects per scene, K or (MIN, MAX), at most 20.
        motion: scale of camera and object motion (1: the default ranges).
        nuisances: photometric nuisances (gain, bias, vignetting, blur, noise).
        depth: distance range of the background wall (3 ≤ MIN ≤ MAX ≤ 1000; nearer, larger flow).
        stereo: rectified stereo pairs (the flow is (−disparity, 0)).
        textures: a folder of photographs to texture about half of the surfaces with.
        leaves: dead-leaves tiles added to the textures.

    Example, as a PyTorch dataset::

        pairs = epiflow.synth(10_000, width=256, height=192)
        loader = torch.utils.data.DataLoader(pairs, batch_size=8, num_workers=4,
                                             collate_fn=lambda b: b)
    """
    if isinstance(objects, int):
        objects = (objects, objects)
    settings = dict(width=width, height=height, objects=list(objects), motion=motion, nuisances=nuisances,
                    depth=list(depth), stereo=stereo, textures=None if textures is None else os.fspath(textures),
                    leaves=leaves)
    return Synth(count, seed, start, settings)


@dataclass(frozen=True)
class Labels:
    """A pair's pseudo-labels: what ``epiflow distill-data`` writes for it."""

    #: Forward and backward flow, H×W×2 float32 (``forward.flo``, ``backward.flo``).
    forward: np.ndarray
    backward: np.ndarray
    #: Occlusion of the first frame's pixels, H×W bool (``occ.png``).
    occlusion: np.ndarray
    #: Confidence of each forward vector, H×W float32 in [0, 1] (``confidence.png``).
    confidence: np.ndarray
    #: Its mean (the manifest's ``mean_confidence``).
    mean_confidence: float


@dataclass(frozen=True)
class Pair:
    """One unlabelled pair of a folder tree, as ``distill-data`` finds it."""

    #: Its id: the folder under the root and the two frames' stems.
    id: str
    #: Its output folder, relative to the output root.
    dir: str
    #: The frames.
    first: str
    second: str


def discover(root: PathLike) -> List[Pair]:
    """Every pair under ``root`` in ``distill-data``'s order: in each folder, its frame sequence's
    consecutive frames (images named as masks, flows or labels are skipped)."""
    return [Pair(i, d, a, b) for i, d, a, b in _epiflow.discover(os.fspath(root))]


class Teacher:
    """The solver as a pseudo-label function: ``distill-data``'s outputs for a pair.

    ``Teacher(preset=..., init=..., model=..., **settings)`` takes :func:`flow`'s settings; the
    backward flow is always solved (the occlusion and the confidence need it).
    """

    def __init__(self, *, preset: Preset = "default", init: Optional[PathLike] = None,
                 model: Optional[PathLike] = None, threads: Optional[int] = None, **settings: Any):
        self._settings = _settings(preset, settings)
        self._inner = _epiflow.Teacher(self._settings, _init(init), model, threads)

    def __call__(self, first: Any, second: Any) -> Labels:
        """The labels of two frames (arrays, as for :func:`flow`)."""
        d = self._inner.label_frames(_array(first), _array(second))
        return Labels(forward=d["forward"], backward=d["backward"], occlusion=d["occlusion"],
                      confidence=d["confidence"], mean_confidence=float(d["mean_confidence"]))

    def label_pair(self, pair: Pair, out: PathLike) -> str:
        """Labels ``pair`` into the output tree ``out`` as ``distill-data`` does (each file whole)
        and returns its manifest line (JSON, without the newline)."""
        return self._inner.label_pair(pair.id, pair.dir, pair.first, pair.second, os.fspath(out))
