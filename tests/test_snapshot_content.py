"""A `file` case is tied to the snapshot's contents, and a malformed snapshot is named
(issue 33, findings 1, 11, 13 and 14).

A result computed from one file must never be reported as "already done" for another
file at the same path, and a file swapped between the campaign's check and its build
must not be read unchecked.
"""

import hashlib
import io

import numpy as np
import pytest
from mpi4py import MPI

from sphstudy.campaign.runner import _group_cases, run_campaign
from sphstudy.campaign.spec import SpecError, load_spec
from sphstudy.campaign.store import read_cases
from sphstudy.parallel.domain import Domain
from sphstudy.particles.snapshots import (
    SnapshotError,
    snapshot_info,
    validate_snapshot,
    write_sphstudy_snapshot,
)
from sphstudy.scenes import scene_of
from tests.test_snapshots import phantom_dump, swift_like_file

SIDE = 6  # particles per side of the jittered lattice a snapshot holds
BOX = 1.0


def _jittered_snapshot(path, seed):
    """A jittered SIDE³ lattice in the unit box, h = 1.3 Δx; ``seed`` picks the jitter."""
    rng = np.random.default_rng(seed)
    dx = BOX / SIDE
    axis = (np.arange(SIDE) + 0.5) * dx
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    grid = (grid + rng.uniform(-0.2, 0.2, grid.shape) * dx) % BOX
    write_sphstudy_snapshot(path, grid, np.full(len(grid), 1.3 * dx), box=[BOX] * 3)


def _spec(tmp_path, snapshot):
    spec = tmp_path / "file.toml"
    spec.write_text(f'[campaign]\nname = "f"\n[grid]\nkernel = ["cubic"]\nscene = ["file"]\n'
                    f'h_over_lambda = [0.2]\nestimator = ["standard", "corrected"]\n'
                    f'[scene.file]\npath = "{snapshot}"\n')  # fmt: skip
    return spec


def _run(spec, output):
    log = io.StringIO()
    records = run_campaign(load_spec(spec), output, MPI.COMM_WORLD, log=log)
    return records, log.getvalue()


def _l2(path) -> dict:
    return {c["params"]["estimator"]: c["metrics"]["l2"] for c in read_cases(path).values()}


def test_a_rewritten_snapshot_is_computed_again_and_never_already_done(tmp_path):
    # given a campaign over a snapshot, run to completion
    snapshot = tmp_path / "particles.h5"
    _jittered_snapshot(snapshot, seed=1)
    spec = _spec(tmp_path, snapshot)
    _run(spec, tmp_path / "out.h5")
    before = _l2(tmp_path / "out.h5")
    # when the snapshot is overwritten with other particles and the campaign rerun on the
    # same output
    _jittered_snapshot(snapshot, seed=2)
    _, said = _run(spec, tmp_path / "out.h5")
    # then both cases are computed again, saying why, and the file holds the numbers of the
    # new contents (a fresh run on them gives the same bits), with their digest recorded
    assert "0 already done" in said and "2 computed again" in said
    assert "is not the file it was computed from" in said
    _run(spec, tmp_path / "fresh.h5")
    after = _l2(tmp_path / "out.h5")
    assert after == _l2(tmp_path / "fresh.h5")
    assert all(after[k] != before[k] for k in after)
    digest = hashlib.sha256(snapshot.read_bytes()).hexdigest()
    assert {c["geometry"]["sha256"] for c in read_cases(tmp_path / "out.h5").values()} == {
        digest}
    # and a third run, the file unchanged, has nothing to do
    _, said = _run(spec, tmp_path / "out.h5")
    assert "2 already done, 0 to run" in said and "computed again" not in said


def test_a_snapshot_replaced_after_the_check_is_refused_at_the_build(tmp_path):
    # given a campaign whose snapshot was checked, hashed and sized
    snapshot = tmp_path / "particles.h5"
    _jittered_snapshot(snapshot, seed=1)
    kernels, geom, cases = _group_cases(list(load_spec(_spec(tmp_path, snapshot)).cases))[0]
    # when another file replaces it before the particles are built (the compile window)
    _jittered_snapshot(tmp_path / "other.h5", seed=3)
    (tmp_path / "other.h5").replace(snapshot)
    # then the build refuses, naming the file, instead of reading the new rows with the
    # old file's median h and box
    domain = Domain.for_box(MPI.COMM_SELF, geom)
    with pytest.raises(ValueError, match="particles.h5 changed after the campaign checked it"):
        scene_of(cases[0].params).build(geom, domain, np.float64)


def _phantom_bytes(tmp_path, rng):
    path = tmp_path / "ok.dump"
    phantom_dump(path, rng)
    return path.read_bytes()


@pytest.mark.parametrize("damage", ["truncated", "garbage after the magic"])
def test_a_damaged_phantom_dump_is_named_not_a_reader_assertion(tmp_path, rng, damage):
    # given a Phantom dump cut in half, or its first record followed by garbage
    raw = _phantom_bytes(tmp_path, rng)
    bad = raw[: len(raw) // 2] if damage == "truncated" else (
        raw[:40] + rng.integers(0, 256, 400, dtype=np.uint8).tobytes())
    path = tmp_path / "bad.dump"
    path.write_bytes(bad)
    # when read for its header or validated, then one SnapshotError names the file
    for read in (snapshot_info, validate_snapshot):
        with pytest.raises(SnapshotError, match=r"bad\.dump: file: sarracen cannot read it"):
            read(path)


def test_a_box_that_is_not_numbers_is_named_with_its_field(tmp_path, rng):
    # given a SWIFT-like snapshot whose Header/BoxSize is a string
    import h5py

    path = tmp_path / "box.hdf5"
    swift_like_file(path, rng)
    with h5py.File(path, "a") as f:
        f["Header"].attrs["BoxSize"] = np.bytes_("big")
    # when read, then the file and the field are named
    with pytest.raises(SnapshotError, match=r"box\.hdf5: Header/BoxSize: must be numbers"):
        snapshot_info(path)


def test_a_snapshot_of_no_particles_is_refused_by_the_spec_naming_the_file(tmp_path):
    # given a snapshot that holds no particles
    path = tmp_path / "empty.h5"
    write_sphstudy_snapshot(path, np.zeros((0, 3)), np.zeros(0), box=[BOX] * 3)
    # when validated, and when a campaign names it, then both say so and name it
    with pytest.raises(SnapshotError, match="empty.h5: particles: the file holds no gas"):
        validate_snapshot(path)
    with pytest.raises(SpecError, match="empty.h5: particles: the file holds no gas"):
        load_spec(_spec(tmp_path, path))


def test_a_cube_of_n_cubed_particles_records_n_planes_per_axis(tmp_path):
    # given a snapshot of 16³ particles in the unit box (its mean spacing a cube root, a few
    # ulps above 1/16)
    path = tmp_path / "sixteen.h5"
    axis = (np.arange(16) + 0.5) / 16
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    write_sphstudy_snapshot(path, grid, np.full(len(grid), 1.3 / 16), box=[BOX] * 3)
    # when the campaign sizes it
    _, geom, _ = _group_cases(list(load_spec(_spec(tmp_path, path)).cases))[0]
    # then it records 16 planes per axis, as a 16³ lattice has
    assert geom.planes == (16, 16, 16) and geom.as_dict()["n"] == 16
