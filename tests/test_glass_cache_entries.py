"""A glass cache entry is trusted only as far as it is hashed (issue 33, findings 6, 12)."""

import json

import h5py
import pytest
from mpi4py import MPI

from sphstudy.core.kernels import get_kernel
from sphstudy.dynamics import relaxation as glass
from sphstudy.dynamics.relaxation import GlassRule, glass_key, load_or_relax

CUBIC = get_kernel("cubic")
N, DX_OVER_H, SEED = 6, 0.8333, 5  # 216 particles, as tests/test_glass_relaxation.py
RULE = {"max_steps": 20, "check_every": 10, "settle_checks": 1000}  # never settles


def _make(directory):
    return load_or_relax(MPI.COMM_SELF, 3, CUBIC, N, DX_OVER_H, SEED, GlassRule(**RULE),
                         directory)  # fmt: skip


def _path(directory):
    return glass.glass_path(directory, glass_key(CUBIC.label, 3, N, DX_OVER_H, SEED,
                                                 GlassRule(**RULE)))  # fmt: skip


@pytest.mark.parametrize("edit", ["info", "history"])
def test_an_entry_whose_info_or_history_was_edited_is_rebuilt_not_trusted(tmp_path, capfd, edit):
    # given a cached glass that did not settle in its 20 steps
    _, _, made = _make(tmp_path)
    assert not made["settled"] and made["steps"] == 20
    path = _path(tmp_path)
    # when its record is edited to say it settled after 50 steps (or its history changed)
    with h5py.File(path, "r+") as f:
        if edit == "info":
            f.attrs["info"] = json.dumps(json.loads(f.attrs["info"]) | {"settled": True,
                                                                         "steps": 50})
        else:
            f["history"][1, 0] = 15
    capfd.readouterr()
    _, _, info = _make(tmp_path)
    # then the entry is named as damaged and relaxed again, and the record is the real one
    assert ("is not usable (its info, key or history do not match their stored SHA-256); "
            "rebuilding it") in capfd.readouterr().err
    assert not info["cached"] and not info["settled"] and info["steps"] == 20


def test_an_entry_from_before_the_metadata_hash_is_rebuilt_saying_so(tmp_path, capfd):
    # given an entry with the positions' hash alone, as sphstudy stored them before
    _make(tmp_path)
    with h5py.File(_path(tmp_path), "r+") as f:
        del f.attrs["entry_sha256"]
    capfd.readouterr()
    # when it is asked for, then it is rebuilt, with the reason
    _, _, info = _make(tmp_path)
    assert "stored before its metadata was hashed" in capfd.readouterr().err
    assert not info["cached"]


def test_an_entry_that_is_a_directory_is_refused_naming_it(tmp_path):
    # given a directory where the cache entry belongs
    _path(tmp_path).mkdir(parents=True)
    # when the glass is asked for, then one ValueError names the entry, nothing is removed
    with pytest.raises(ValueError, match=r"glass cache entry .*glass-\w+\.h5 is not a regular"):
        _make(tmp_path)
    assert _path(tmp_path).is_dir()
