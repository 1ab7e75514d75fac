"""epiflow.flow: the command's bytes, every accepted dtype and layout, and clear refusals."""

import numpy as np
import pytest

import epiflow


def test_the_default_flow_is_the_commands_bit_for_bit(frames, cli, tmp_path):
    a, b, fa, fb = frames
    cli("refine", fa, fb, "-o", tmp_path / "cli.flo")
    epiflow.write_flow(tmp_path / "py.flo", epiflow.flow(a, b))
    assert (tmp_path / "py.flo").read_bytes() == (tmp_path / "cli.flo").read_bytes()


def test_settings_and_extra_outputs_are_the_commands(frames, cli, tmp_path):
    a, b, fa, fb = frames
    cli("refine", fa, fb, "--preset", "fast", "--smooth1", "0.02", "--occlusion", "abs", "--tau", "2",
        "-o", tmp_path / "f.flo", "--backward", tmp_path / "b.flo", "--occ", tmp_path / "occ.png")
    r = epiflow.flow(a, b, preset="fast", smooth1=0.02, occlusion_test="abs", tau=2.0, backward=True, occlusion=True,
                     confidence=True, report=True)
    assert isinstance(r, epiflow.FlowResult)
    np.testing.assert_array_equal(r.forward, epiflow.read_flow(tmp_path / "f.flo"))
    np.testing.assert_array_equal(r.backward, epiflow.read_flow(tmp_path / "b.flo"))
    np.testing.assert_array_equal(r.occlusion, epiflow.read_image(tmp_path / "occ.png") == 255)
    assert 0.0 < r.occlusion.mean() < 0.5
    assert r.confidence.shape == a.shape and r.confidence.dtype == np.float32
    assert 0.0 <= r.confidence.min() and r.confidence.max() <= 1.0 and r.confidence.mean() > 0.5
    assert r.report["config"]["energy"]["smooth1"] == pytest.approx(0.02)
    assert r.report["report"]["levels"] and "phases" in r.report
    np.testing.assert_array_equal(np.asarray(r), r.forward)


def test_every_dtype_and_layout_gives_the_same_flow(frames):
    a, b, _, _ = frames
    solve = lambda x, y: epiflow.flow(x, y, preset="fast", init="zero")
    want = solve(a, b)
    assert want.shape == a.shape + (2,) and want.dtype == np.float32
    # The same intensities as uint16, float32 and in other memory orders.
    for x, y in [
        (a.astype(np.uint16) * 257, b.astype(np.uint16) * 257),
        (a.astype(np.float32) / np.float32(255), b.astype(np.float32) / np.float32(255)),
        (np.asfortranarray(a), np.asfortranarray(b)),
        (np.ascontiguousarray(np.pad(a, ((0, 0), (0, 5)))[:, :-5]), b),  # a copy of a view
        (np.pad(a, ((0, 0), (0, 5)))[:, :-5], np.pad(b, ((3, 0), (0, 0)))[3:]),  # strided views
        (a[:, :, None], b[:, :, None]),
    ]:
        np.testing.assert_array_equal(solve(x, y), want)
    # float64 is taken to float32 first: the same flow within the rounding of the frames.
    f64 = solve(a / 255.0, b / 255.0)
    assert np.abs(f64 - want).max() < 1e-2
    # Colour: RGB, RGBA and their float forms agree; the luma weights are refine's.
    rgb = np.stack([a, np.roll(a, 1, axis=1), a // 2], axis=-1)
    rgb2 = np.stack([b, np.roll(b, 1, axis=1), b // 2], axis=-1)
    colour = solve(rgb, rgb2)
    np.testing.assert_array_equal(solve(rgb / np.float32(255), rgb2 / np.float32(255)), colour)
    alpha = np.full(a.shape + (1,), 255, np.uint8)
    np.testing.assert_array_equal(solve(np.concatenate([rgb, alpha], -1), np.concatenate([rgb2, alpha], -1)), colour)
    np.testing.assert_array_equal(solve(np.asfortranarray(rgb), rgb2), colour)


def test_a_flow_start_and_the_zero_start_are_taken(frames, tmp_path):
    a, b, _, _ = frames
    start = epiflow.flow(a, b, preset="fast", init="zero")
    epiflow.write_flow(tmp_path / "start.flo", start)
    from_array = epiflow.flow(a, b, preset="fast", init=start)
    np.testing.assert_array_equal(epiflow.flow(a, b, preset="fast", init=tmp_path / "start.flo"), from_array)
    assert not np.array_equal(from_array, start)


@pytest.mark.parametrize("x, error, words", [
    (np.zeros((240, 320), np.int32), TypeError, "uint8, uint16, float32 or float64"),
    (np.zeros((240, 320), bool), TypeError, "bool"),
    ([[0, 1], [1, 0]], TypeError, "int64"),
    ("frame1.png", TypeError, "epiflow.read_image"),
    (np.float32(0.5), ValueError, "a scalar"),
    (np.zeros((2, 240, 320, 3), np.uint8), ValueError, "2×240×320×3"),
    (np.zeros((240, 320, 5), np.uint8), ValueError, "240×320×5"),
    (np.zeros((0, 320), np.uint8), ValueError, "empty"),
    (np.full((240, 320), 2.0, np.float32), ValueError, "[0, 1]"),
    (np.full((240, 320), np.nan, np.float32), ValueError, "[0, 1]"),
])
def test_a_frame_of_the_wrong_kind_is_refused_clearly(frames, x, error, words):
    a, b, _, _ = frames
    with pytest.raises(error, match=None) as e:
        epiflow.flow(x, b)
    assert words in str(e.value), str(e.value)


def test_frames_that_do_not_fit_and_bad_settings_are_refused(frames):
    a, b, _, _ = frames
    with pytest.raises(ValueError, match="frames differ in size: 320x240 and 300x240"):
        epiflow.flow(a, b[:, :300])
    with pytest.raises(ValueError, match="too small"):
        epiflow.flow(a[:7, :20], b[:7, :20])
    with pytest.raises(ValueError, match="unknown field `smoth1`"):
        epiflow.flow(a, b, smoth1=0.02)
    with pytest.raises(ValueError, match="epipolar-weight"):
        epiflow.flow(a, b, epipolar_weight=-1.0)
    with pytest.raises(ValueError, match="sideways"):
        epiflow.flow(a, b, epipolar="sideways")
    with pytest.raises(ValueError, match="not a finite number"):
        epiflow.flow(a, b, smooth1=float("nan"))
    with pytest.raises(ValueError, match="preset"):
        epiflow.flow(a, b, preset="slow")
    with pytest.raises(ValueError, match="memory"):
        epiflow.flow(a, b, max_memory="1M")
    # Sizes and memory are checked from the shape, before a frame is copied: a 20000×20000
    # view of one byte is refused without the 1.6 GB its luma plane would take.
    huge = np.broadcast_to(np.uint8(7), (20000, 20000))
    with pytest.raises(ValueError, match="too large: at most 16384 pixels a side"):
        epiflow.flow(huge, huge)
    big = np.broadcast_to(np.uint8(7), (8000, 8000))
    with pytest.raises(ValueError, match="need about .* of memory"):
        epiflow.flow(big, big, max_memory="1G")
    with pytest.raises(ValueError, match="a flow is H×W×2"):
        epiflow.flow(a, b, init=np.zeros((240, 320, 3), np.float32))
    with pytest.raises(ValueError, match="model"):
        epiflow.flow(a, b, init="zero", model="weights.safetensors")
    with pytest.raises(FileNotFoundError, match="missing.flo"):
        epiflow.flow(a, b, init="missing.flo")
    with pytest.raises(ValueError, match="threads"):
        epiflow.flow(a, b, threads=0)
