"""epiflow.synth, segment and Teacher: the command's stream, labels and pseudo-labels."""

import json
import shutil

import numpy as np
import pytest

import epiflow


def eight_bit(x):
    # How the command writes a [0, 1] plane as an 8-bit PNG: halves rounded away from zero
    # (numpy's round goes to even).
    v = np.clip(x, 0, 1).astype(np.float32) * np.float32(255)
    return np.where(v - np.floor(v) >= 0.5, np.ceil(v), np.floor(v)).astype(np.uint8)


def test_the_synth_stream_is_the_commands_pair_by_pair(synth_pairs):
    s = epiflow.synth(6, seed=7, width=256, height=192, objects=1)
    assert len(s) == 6
    for i in (0, 5):
        p, d = s[i], synth_pairs / f"{i:06}"
        assert p.index == i and p.frame1.shape == (192, 256) and p.frame1.dtype == np.float32
        np.testing.assert_array_equal(p.flow, epiflow.read_flow(d / "flow.flo"))
        np.testing.assert_array_equal(p.flow_backward, epiflow.read_flow(d / "extra" / "flow_backward.flo"))
        np.testing.assert_array_equal(eight_bit(p.frame1), epiflow.read_image(d / "frame1.png"))
        np.testing.assert_array_equal(eight_bit(p.frame2), epiflow.read_image(d / "frame2.png"))
        np.testing.assert_array_equal(p.occlusion, epiflow.read_image(d / "occ.png") == 255)
        np.testing.assert_array_equal(p.labels, epiflow.read_image(d / "extra" / "labels.png"))
        scene = json.loads((d / "scene.json").read_text())
        # scene.json stores the matrix column by column (nalgebra's order).
        np.testing.assert_array_equal(p.F, np.array(scene["objects"][0]["f"]).reshape(3, 3, order="F"))
        assert len(p.fundamentals) == len(scene["objects"]) == 2
    # F is row-major, x₂ᵀ F x₁ = 0: each visible point's Sampson distance to its own motion's F
    # is nil (the flow is exact; 1e-5 px allows the float32 of the flow).
    p = s[1]
    h, w = p.labels.shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x1 = np.stack([x, y, np.ones_like(x)], -1)
    x2 = np.stack([x + p.flow[..., 0], y + p.flow[..., 1], np.ones_like(x)], -1)
    for k, F in enumerate(p.fundamentals):
        m = (p.labels == k) & ~p.occlusion
        a, b = x1[m], x2[m]
        r = np.einsum("ni,ij,nj->n", b, F, a)
        fa, fb = a @ F.T, b @ F
        sampson = np.abs(r) / np.sqrt(fa[:, 0] ** 2 + fa[:, 1] ** 2 + fb[:, 0] ** 2 + fb[:, 1] ** 2)
        assert m.sum() > 1000 and sampson.max() < 1e-5, (k, sampson.max())


def test_a_stream_indexes_iterates_and_refuses_what_it_cannot_be():
    s = epiflow.synth(3, seed=1, width=64, height=48, start=10)
    assert [p.index for p in s] == [10, 11, 12]
    assert s[-1].index == 12 and [p.index for p in s[1:]] == [11, 12]
    np.testing.assert_array_equal(s[0].flow, epiflow.synth(seed=1, width=64, height=48)[10].flow)
    with pytest.raises(IndexError):
        s[3]
    endless = epiflow.synth(seed=1, width=64, height=48)
    with pytest.raises(TypeError, match="endless"):
        len(endless)
    with pytest.raises(ValueError, match="width and height"):
        epiflow.synth(2, width=8)
    with pytest.raises(ValueError, match="MIN <= MAX <= 20"):
        epiflow.synth(2, objects=(3, 1))
    with pytest.raises(ValueError, match="depth"):
        epiflow.synth(2, depth=(1.0, 2.0))
    with pytest.raises(FileNotFoundError):
        epiflow.synth(2, textures="/no/such/folder")


def test_segment_labels_the_truth_as_the_command_does(synth_pairs, cli, tmp_path):
    d = synth_pairs / "000001"
    a, b = epiflow.read_image(d / "frame1.png"), epiflow.read_image(d / "frame2.png")
    fwd, bwd = d / "flow.flo", d / "extra" / "flow_backward.flo"
    cli("segment", d / "frame1.png", d / "frame2.png", "--flow", fwd, "--flow-backward", bwd, "-o", tmp_path / "l.png")
    s = epiflow.segment(a, b, flow=epiflow.read_flow(fwd), flow_backward=epiflow.read_flow(bwd))
    np.testing.assert_array_equal(s.labels, epiflow.read_image(tmp_path / "l.png"))
    truth = epiflow.read_image(d / "extra" / "labels.png")
    assert len(s.fundamentals) == 2 and sum(s.pixels) == truth.size
    agree = max(np.mean(s.labels == truth), np.mean(s.labels == 1 - truth))
    assert agree > 0.95, agree
    with pytest.raises(ValueError, match="samples"):
        epiflow.segment(a, b, flow=epiflow.read_flow(fwd), samples=3)
    with pytest.raises(ValueError, match="give one or the other"):
        epiflow.segment(a, b, flow=epiflow.read_flow(fwd), init="zero")


def test_the_teacher_gives_distill_datas_files(synth_pairs, cli, tmp_path):
    pairs = tmp_path / "pairs"
    shutil.copytree(synth_pairs / "000002", pairs / "scene", ignore=shutil.ignore_patterns("extra", "*.flo", "*.json"))
    cli("distill-data", "--pairs", pairs, "--out", tmp_path / "cli", "--preset", "fast")
    (pair,) = epiflow.discover(pairs)
    assert pair.id == "scene/frame1__frame2"
    out = tmp_path / "cli" / pair.dir
    t = epiflow.Teacher(preset="fast")
    labels = t(epiflow.read_image(pair.first), epiflow.read_image(pair.second))
    np.testing.assert_array_equal(labels.forward, epiflow.read_flow(out / "forward.flo"))
    np.testing.assert_array_equal(labels.backward, epiflow.read_flow(out / "backward.flo"))
    np.testing.assert_array_equal(labels.occlusion, epiflow.read_image(out / "occ.png") == 255)
    np.testing.assert_array_equal(eight_bit(labels.confidence), epiflow.read_image(out / "confidence.png"))
    manifest = (tmp_path / "cli" / "manifest-0000-of-0001.jsonl").read_text()
    assert json.loads(manifest)["mean_confidence"] == labels.mean_confidence
    # label_pair writes the same files and the same manifest line.
    line = t.label_pair(pair, tmp_path / "py")
    assert line + "\n" == manifest
    for name in ("forward.flo", "backward.flo", "occ.png", "confidence.png"):
        assert (tmp_path / "py" / pair.dir / name).read_bytes() == (out / name).read_bytes(), name
