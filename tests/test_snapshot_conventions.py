"""Snapshot conventions derived, not copied: SWIFT's γ = H/h of every kernel from the kernel's
own second moment, the Phantom magic number at the shortest file that can hold it, and the
guards on a file's kernel metadata and on what sarracen raises."""

import math
import struct
import sys
from math import comb, factorial

import numpy as np
import pytest
from scipy import integrate

from sphstudy.particles.snapshots import SnapshotError, read_snapshot, snapshot_info
from tests.test_snapshots import swift_like_file


def _bspline(n):
    """The M_n B-spline (n unit boxes convolved) as a radial profile on [0, n/2]."""
    def w(r):
        return sum((-1) ** k * comb(n, k) * max(r + n / 2 - k, 0.0) ** (n - 1)
                   for k in range(n + 1)) / factorial(n - 1)  # fmt: skip
    return w, n / 2


def _wendland(poly, power):
    """(1 − q)^power · poly(q) on [0, 1] (Wendland 1995; Dehnen & Aly 2012, table 1)."""
    return (lambda q: (1 - q) ** power * np.polyval(poly[::-1], q)), 1.0


# SWIFT's names (HydroScheme/"Kernel function") and each kernel's profile per dimension:
# the Wendland functions are ψ_{d,k} of the lowest d they are positive definite for that
# SWIFT uses, ψ_{1,1} in 1D for C2 and the d = 3 forms in 2D and 3D
PROFILES = {
    "Cubic spline (M4)": {d: _bspline(4) for d in (1, 2, 3)},
    "Quartic spline (M5)": {d: _bspline(5) for d in (1, 2, 3)},
    "Quintic spline (M6)": {d: _bspline(6) for d in (1, 2, 3)},
    "Wendland C2": {1: _wendland([1, 3], 3), 2: _wendland([1, 4], 4), 3: _wendland([1, 4], 4)},
    "Wendland C4": {d: _wendland([1, 6, 35 / 3], 6) for d in (2, 3)},
    "Wendland C6": {d: _wendland([1, 8, 25, 32], 8) for d in (2, 3)},
}


def _gamma(profile, support, dim):
    """γ = H/(2σ) (Dehnen & Aly 2012: h = 2σ), σ² = ⟨r²⟩/d the per-axis variance of W."""
    moment = [integrate.quad(lambda r, p=p: r ** (dim - 1 + p) * profile(r), 0, support,
                             epsabs=0, epsrel=1e-13, limit=200)[0] for p in (0, 2)]  # fmt: skip
    return support / (2 * math.sqrt(moment[1] / moment[0] / dim))


def _swift_file(path, dim, hydro):
    """A SWIFT-layout file (test_snapshots' writer) with these HydroScheme attributes."""
    return swift_like_file(path, np.random.default_rng(dim), hydro, dim)


@pytest.mark.parametrize("name, dim", [(name, d) for name, dims in PROFILES.items()
                                       for d in dims])  # fmt: skip
def test_swift_h_uses_the_kernels_support_over_twice_its_standard_deviation(tmp_path, name,
                                                                            dim):
    # given SWIFT output naming its kernel but storing no gamma, in 1, 2 or 3 dimensions
    path = tmp_path / "snap.hdf5"
    coords, h_file = _swift_file(path, dim, {"Kernel function": np.bytes_(name)})
    # when it is read
    info, rows = snapshot_info(path), read_snapshot(path)
    # then h = γ h_file / 2 with γ = H/(2σ) of that kernel in that dimension, to the six
    # decimals SWIFT tabulates (and the float32 it stores them in)
    gamma = _gamma(*PROFILES[name][dim], dim)
    assert info.dim == dim and name in info.convention
    np.testing.assert_allclose(rows["h"], gamma * h_file.astype(np.float64) / 2, rtol=1.5e-6)
    np.testing.assert_array_equal(rows["positions"], coords[:, :dim])


@pytest.mark.parametrize("name", ["Wendland C4", "Wendland C6"])
def test_a_kernel_without_a_1d_form_is_refused_in_1d(tmp_path, name):
    # given 1D SWIFT output naming a Wendland kernel that has no 1D form and no gamma
    path = tmp_path / "snap.hdf5"
    _swift_file(path, 1, {"Kernel function": np.bytes_(name)})
    # then reading it names the metadata and says why
    with pytest.raises(SnapshotError, match="Kernel function.*no known gamma"):
        read_snapshot(path)


@pytest.mark.parametrize("gamma", [0.0, -1.825742, math.nan, math.inf])
def test_a_stored_kernel_gamma_that_is_not_positive_and_finite_is_refused(tmp_path, gamma):
    # given a stored gamma exactly at zero, below it, or not a number
    path = tmp_path / "snap.hdf5"
    _swift_file(path, 3, {"Kernel function": np.bytes_("Cubic spline (M4)"),
                          "Kernel gamma": np.float32(gamma)})  # fmt: skip
    with pytest.raises(SnapshotError, match="Kernel gamma: must be > 0"):
        read_snapshot(path)


# ------------------------------------------------------------------ the Phantom magic number
PHANTOM_MAGIC = 60769  # i1 of a Phantom dump's first record (Phantom docs/dumpfile.rst)


@pytest.mark.parametrize("head", [struct.pack("<ii", 4, PHANTOM_MAGIC),
                                  struct.pack(">ii", 4, PHANTOM_MAGIC),
                                  struct.pack("<iq", 8, PHANTOM_MAGIC),
                                  struct.pack(">iq", 8, PHANTOM_MAGIC)],
                         ids=["int32-little", "int32-big", "int64-little", "int64-big"])
def test_the_shortest_file_holding_the_magic_number_is_taken_for_a_phantom_dump(tmp_path, head):
    # given a file that is exactly a record marker and the magic number, no more
    path = tmp_path / "dump_00000"
    path.write_bytes(head)
    # then it is recognised as a Phantom dump (and sarracen, not detection, refuses it)
    with pytest.raises(SnapshotError, match="sarracen cannot read it as a Phantom dump"):
        snapshot_info(path)


def test_a_file_too_short_for_the_magic_number_is_not_a_phantom_dump(tmp_path):
    # given the magic's three low bytes after a record marker: 60769 < 2^23 reads the same,
    # signed, from a 3-byte slice, but the file cannot hold a 4-byte integer there
    path = tmp_path / "dump_00000"
    path.write_bytes(struct.pack("<i", 4) + PHANTOM_MAGIC.to_bytes(3, "little"))
    with pytest.raises(SnapshotError, match="neither HDF5 nor a Phantom dump"):
        snapshot_info(path)


@pytest.mark.parametrize("error", [OSError, ValueError, EOFError, KeyError, IndexError])
def test_what_sarracen_raises_on_a_malformed_dump_names_the_file(tmp_path, monkeypatch, error):
    # given a file with the magic number that sarracen fails to parse, with any of the
    # errors its parser raises on malformed records
    pytest.importorskip("sarracen")
    path = tmp_path / "dump_00000"
    path.write_bytes(struct.pack("<ii", 4, PHANTOM_MAGIC) + bytes(32))

    def broken(*args, **kwargs):
        raise error("malformed record")

    monkeypatch.setattr(sys.modules["sarracen"], "read_phantom", broken)
    # then the reader's own error names the file and what sarracen said
    with pytest.raises(SnapshotError, match=f"dump_00000: file: .*{error.__name__}"):
        snapshot_info(path)
