"""Shared fixtures: the repository, the `epiflow` command built beside the package (the Python
results are checked against its files) and small synthetic pairs written by it."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAIR = REPO / "examples" / "pair" / "000000"


def _binary() -> Path:
    given = os.environ.get("EPIFLOW_BIN")
    path = Path(given) if given else REPO / "target" / "release" / "epiflow"
    if not path.is_file():
        pytest.fail(f"the epiflow command is not at {path}: build it with `cargo build --release` "
                    "(or set EPIFLOW_BIN)", pytrace=False)
    return path


@pytest.fixture(scope="module")
def cli():
    """Runs the epiflow command; fails the test with its stderr if it fails."""
    binary = _binary()

    def run(*args):
        r = subprocess.run([str(binary), "-q", *map(str, args)], capture_output=True, text=True)
        assert r.returncode == 0, f"epiflow {' '.join(map(str, args))}: {r.stderr}"
        return r

    return run


@pytest.fixture(scope="module")
def frames():
    """The example pair, as epiflow decodes it, and its paths."""
    import epiflow

    first, second = PAIR / "frame1.png", PAIR / "frame2.png"
    return epiflow.read_image(first), epiflow.read_image(second), first, second


@pytest.fixture(scope="module")
def synth_pairs(tmp_path_factory, cli):
    """Six 256×192 synthetic pairs written by `epiflow synth` (seed 7, one moving object)."""
    root = tmp_path_factory.mktemp("synth") / "pairs"
    cli("synth", "--out", root, "--count", 6, "--width", 256, "--height", 192, "--seed", 7, "--objects", 1)
    return root
