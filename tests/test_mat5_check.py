"""Damaged MAT-files that crash `scipy.io.loadmat` are refused with a one-line error naming the file.

`loadmat`'s compiled level-5 parser trusts the sizes a file states: about 5 %
of byte-damaged copies of a valid matrix model crashed the process with a
segmentation fault (scipy 1.17; one took a worker of the suite with it, in
`tests/test_fuzz.py`). `jaxupdate/io/_mat5_check.py` walks the structure
first. The three damages below are copies of the bundled writer's file that
crashed `loadmat` when found (an element larger than the file, two bytes of
data elements changed, a "line" of the binary doubled); each is checked
against `loadmat` itself in a process of its own, which must not read it.
"""

import subprocess
import sys

import numpy as np
import pytest

from jaxupdate.base._errors import InputError
from jaxupdate.io import load_model, write_matrix_model

from test_model_file import shear_building


def _damaged(good: bytes, i: int) -> bytes:
    """Damage `i` of the search that found the crashes: byte flips, a cut, or a line dropped or doubled."""
    rng = np.random.default_rng(i)
    b = bytearray(good)
    op = i % 3
    if op == 0:
        for k in rng.integers(0, len(b), rng.integers(1, 13)):
            b[k] = int(rng.integers(0, 256))
        return bytes(b)
    if op == 1:
        return bytes(b[: int(rng.integers(0, len(b)))])
    lines = bytes(b).splitlines(keepends=True)
    k = int(rng.integers(0, len(lines)))
    lines[k:k + 1] = [] if rng.random() < 0.5 else [lines[k], lines[k]]
    return b"".join(lines)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path_factory.mktemp("mat") / "good.mat"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    return path.read_bytes()


def test_the_valid_file_passes_the_walk_and_reads(good, tmp_path):
    path = tmp_path / "good.mat"
    path.write_bytes(good)
    assert load_model(path).affine.n_params == 4


@pytest.mark.parametrize("i", [18, 30, 62], ids=["element larger than the file", "data bytes changed", "line doubled"])
def test_bytes_that_crash_loadmat_are_refused_cleanly(good, tmp_path, i):
    path = tmp_path / f"damaged{i}.mat"
    path.write_bytes(_damaged(good, i))
    with pytest.raises(InputError) as err:
        load_model(path)
    msg = str(err.value)
    assert str(path) in msg and "damaged MAT-file" in msg and "\n" not in msg
    # the format's own reader cannot read these bytes either (it crashes or raises)
    run = subprocess.run([sys.executable, "-c", "import sys, scipy.io; scipy.io.loadmat(sys.argv[1])", str(path)],
                         capture_output=True, timeout=120)
    assert run.returncode != 0
