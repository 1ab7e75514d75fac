"""Flow files, frames and flow pictures: bit-exact round trips and the command's pictures."""

import warnings

import numpy as np
import pytest

import epiflow


def random_flow(h=37, w=53, seed=0, scale=40.0):
    return (np.random.default_rng(seed).standard_normal((h, w, 2)) * scale).astype(np.float32)


@pytest.mark.parametrize("ext", ["flo", "npy"])
def test_flo_and_npy_round_trip_bit_exactly_in_any_memory_order(tmp_path, ext):
    f = random_flow()
    f[3, 4] = np.nan
    for i, x in enumerate([f, np.asfortranarray(f), f.astype(np.float64)]):
        epiflow.write_flow(tmp_path / f"f{i}.{ext}", x)
        back, valid = epiflow.read_flow(tmp_path / f"f{i}.{ext}", valid=True)
        assert back.dtype == np.float32 and back.shape == f.shape
        np.testing.assert_array_equal(back, f)  # NaN where unknown, equal elsewhere
        assert not valid[3, 4] and valid.sum() == valid.size - 1


def test_kitti_png_keeps_a_64th_of_a_pixel_and_marks_the_rest_invalid(tmp_path):
    f = random_flow(scale=100.0)
    f[0, 0] = (600.0, 0.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        epiflow.write_flow(tmp_path / "f.png", f)
    assert any("1 vectors are beyond the ±512 px" in str(x.message) for x in w)
    back, valid = epiflow.read_flow(tmp_path / "f.png", valid=True)
    assert not valid[0, 0] and np.isnan(back[0, 0]).all()
    ok = valid.copy()
    assert np.abs(back[ok] - f[ok]).max() <= 1 / 128 + 1e-6


def test_files_the_command_writes_read_back_as_the_command_reads_them(frames, cli, tmp_path):
    a, b, fa, fb = frames
    cli("refine", fa, fb, "--preset", "fast", "-o", tmp_path / "f.flo", "--viz", tmp_path / "viz.png")
    f = epiflow.read_flow(tmp_path / "f.flo")
    # The picture is refine's --viz, pixel for pixel.
    np.testing.assert_array_equal(epiflow.flow_to_color(f), epiflow.read_image(tmp_path / "viz.png"))
    # A 16-bit colour PNG is read as uint16 H×W×3; a grey one as H×W.
    assert a.dtype == np.uint8 and a.ndim == 2


@pytest.mark.parametrize("shape, dtype", [((7, 9), np.uint8), ((7, 9, 3), np.uint8), ((7, 9, 4), np.uint16), ((7, 9, 2), np.uint8)])
def test_images_round_trip_bit_exactly(tmp_path, shape, dtype):
    x = np.random.default_rng(3).integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)
    epiflow.write_image(tmp_path / "x.png", np.asfortranarray(x))
    back = epiflow.read_image(tmp_path / "x.png")
    assert back.dtype == dtype
    np.testing.assert_array_equal(back, x)
    with pytest.raises(TypeError, match="uint8 or uint16"):
        epiflow.write_image(tmp_path / "y.png", x.astype(np.float32))
    with pytest.raises(ValueError, match="y.jpg"):
        epiflow.write_image(tmp_path / "y.jpg", x)


def test_the_colour_wheel_is_white_at_rest_and_black_where_unknown():
    f = np.zeros((4, 5, 2), np.float32)
    f[0, 0] = (3.0, 0.0)
    f[1, 1] = np.nan
    c = epiflow.flow_to_color(f, max_flow=3.0)
    assert c.shape == (4, 5, 3) and c.dtype == np.uint8
    assert (c[2, 2] == 255).all() and (c[1, 1] == 0).all() and not (c[0, 0] == 255).all()
    with pytest.raises(ValueError, match="max_flow"):
        epiflow.flow_to_color(f, max_flow=0.0)


def test_bad_files_and_arrays_are_refused_clearly(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.flo"):
        epiflow.read_flow(tmp_path / "nothing.flo")
    (tmp_path / "torn.flo").write_bytes(b"PIEH\x05\x00\x00\x00")
    with pytest.raises(ValueError, match="torn.flo"):
        epiflow.read_flow(tmp_path / "torn.flo")
    with pytest.raises(ValueError, match="flow.txt"):
        epiflow.write_flow(tmp_path / "flow.txt", random_flow())
    with pytest.raises(ValueError, match="a flow is H×W×2"):
        epiflow.write_flow(tmp_path / "f.flo", np.zeros((4, 4, 3), np.float32))
    with pytest.raises(TypeError, match="float32"):
        epiflow.write_flow(tmp_path / "f.flo", np.zeros((4, 4, 2), np.int16))
    with pytest.raises(FileNotFoundError):
        epiflow.write_flow(tmp_path / "missing" / "f.flo", random_flow())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["torn.flo"], "a refused write left a file"
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(ValueError, match="bad.png"):
        epiflow.read_image(tmp_path / "bad.png")
