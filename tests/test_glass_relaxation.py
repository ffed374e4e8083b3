"""Glasses made in process on one rank (sphstudy.dynamics.relaxation): a glass is the damped
dynamics of the
module notes from its start, the cache file is named by the key's digest and served again,
a corrupt entry is named and rebuilt, a stopped relaxation resumes from its checkpoint, the
stopping rule is relative (any unit) and exact at its thresholds, and the defaults are
pinned (each is part of every glass's cache key)."""

import hashlib
import json

import h5py
import numpy as np
import pytest
from mpi4py import MPI
from scipy.special import ndtr

from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import gaussian_displacements
from sphstudy.dynamics import relaxation as glass
from sphstudy.dynamics.motion import Forces, integrate, lattice_density, start_state
from sphstudy.dynamics.relaxation import STATISTICS, GlassRule, _settled, glass_key, load_or_relax
from sphstudy.parallel.domain import Domain

CUBIC = get_kernel("cubic")
N, DX_OVER_H, SEED = 6, 0.8333, 5  # 216 particles; κh = 2.4 < L/2 = 3
UNSETTLED = {"settle_checks": 1000}  # a window longer than any run here: never settles


def _make(directory, **rule):
    return load_or_relax(MPI.COMM_SELF, 3, CUBIC, N, DX_OVER_H, SEED, GlassRule(**rule),
                         directory)  # fmt: skip


def _by_the_notes(rule, steps):
    """The module notes' relaxation: from the start, the chosen form at P = c²ρ (P₀ = c²ρ₀),
    unit mass, Δx = c = 1, damping τ h/c, the CFL step; positions by gid, wrapped."""
    h = 1.0 / DX_OVER_H
    rho0 = lattice_density(CUBIC, 3, 1.0, h)
    forces = Forces(CUBIC, h, 1.0, rho0, rho0, 1.0, rule.form, rule.stress_epsilon,
                    damping_time=rule.damping_time * h)  # fmt: skip
    gids = np.arange(N**3, dtype=np.int64)
    noise = gaussian_displacements(gids, 3, SEED)
    if rule.start == "random":
        start = N * ndtr(noise)
    else:
        sites = np.stack([gids % N, (gids // N) % N, gids // N**2], axis=1)
        start = sites + 0.5 + rule.start_sigma_over_dx * noise
    domain = Domain(MPI.COMM_SELF, 3, N, float(N))
    state = start_state(domain, start, gids)
    integrate(state, forces, steps, cfl=rule.cfl)
    return np.mod(state.positions[np.argsort(state.gids)], N)


@pytest.mark.parametrize("start", ["random", "jittered"])
def test_a_glass_is_the_damped_dynamics_of_the_notes_from_its_start(tmp_path, start):
    # given a relaxation that cannot settle, stopped after max_steps = 20
    rule = GlassRule(start=start, max_steps=20, check_every=10, **UNSETTLED)
    rows, gids, info = _make(tmp_path, start=start, max_steps=20, check_every=10, **UNSETTLED)
    # then it took exactly max_steps steps, was not settled, and is every particle's
    # position after those steps of the notes' dynamics, bit for bit (one rank both)
    assert info["steps"] == 20 and not info["settled"] and not info["cached"]
    assert np.array_equal(gids, np.arange(N**3))
    assert np.array_equal(rows, _by_the_notes(rule, 20))
    assert info["time_hc"] > 0 and info["ranks"] == 1


def test_max_steps_off_the_check_grid_ends_with_a_check_of_the_final_state(tmp_path):
    # given max_steps = 25 with a check every 10 steps
    rows, _, info = _make(tmp_path, max_steps=25, check_every=10, **UNSETTLED)
    path = glass.glass_path(tmp_path, glass_key(CUBIC.label, 3, N, DX_OVER_H, SEED,
                                                GlassRule(max_steps=25, check_every=10,
                                                          **UNSETTLED)))  # fmt: skip
    # then the checks are the start, steps 10 and 20, and the final step 25
    assert glass.read_history(path)["step"].tolist() == [0, 10, 20, 25]
    assert info["steps"] == 25


def test_the_cache_entry_is_named_by_the_keys_digest_and_served_again(tmp_path, monkeypatch):
    # given a glass made once (no checkpoint written: fewer checks than checkpoint_every)
    rule = {"max_steps": 20, "check_every": 10, **UNSETTLED}
    first, _, made = _make(tmp_path, **rule)
    # then it is stored under the first 20 hex digits of the SHA-256 of its key's JSON, so
    # an entry written by an earlier run is found again, and no checkpoint is left
    key = glass_key(CUBIC.label, 3, N, DX_OVER_H, SEED, GlassRule(**rule))
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"glass-{digest}.h5"]
    # when it is asked for again, then it is loaded, not relaxed
    monkeypatch.setattr(glass, "relax", lambda *a, **k: pytest.fail("relaxed again"))
    again, _, info = _make(tmp_path, **rule)
    assert info["cached"] and np.array_equal(again, first)
    assert {k: v for k, v in info.items() if k != "cached"} == {
        k: v for k, v in made.items() if k != "cached"}


def test_a_corrupt_entry_is_named_and_rebuilt(tmp_path, capfd):
    # given a cached glass with one coordinate changed (its SHA-256 no longer matches)
    rule = {"max_steps": 20, "check_every": 10, **UNSETTLED}
    original, _, _ = _make(tmp_path, **rule)
    (path,) = tmp_path.iterdir()
    with h5py.File(path, "r+") as f:
        f["positions"][3, 1] += 0.25
    capfd.readouterr()
    # when it is asked for, then the entry is named with the reason, rebuilt, identical
    rebuilt, _, info = _make(tmp_path, **rule)
    err = capfd.readouterr().err
    assert f"glass cache entry {path} is not usable (its positions do not match their stored " \
           "SHA-256); rebuilding it" in err
    assert not info["cached"] and np.array_equal(rebuilt, original)


class _Killed(Exception):
    """The relaxation's process dying, right after a checkpoint."""


def _kill_after_checkpoint(monkeypatch, at_step):
    write = glass._write

    def write_then_die(path, datasets, attrs):
        write(path, datasets, attrs)
        if path.name.endswith(".checkpoint.h5") and attrs["steps"] == at_step:
            raise _Killed

    monkeypatch.setattr(glass, "_write", write_then_die)


@pytest.mark.parametrize("ranks_recorded", [True, False], ids=["this-version", "no-ranks-attr"])
def test_a_stopped_relaxation_resumes_from_its_checkpoint(tmp_path, monkeypatch, capfd,
                                                           ranks_recorded):
    # given a relaxation checkpointed every 2 checks of 5 steps, stopped after the one at
    # step 20 (a checkpoint of an earlier version does not say on how many ranks)
    rule = {"max_steps": 30, "check_every": 5, "checkpoint_every": 2, **UNSETTLED}
    with monkeypatch.context() as m:
        _kill_after_checkpoint(m, 20)
        with pytest.raises(_Killed):
            _make(tmp_path / "stopped", **rule)
    (checkpoint,) = (tmp_path / "stopped").glob("*.checkpoint.h5")
    if not ranks_recorded:
        with h5py.File(checkpoint, "r+") as f:
            del f.attrs["ranks"]
    capfd.readouterr()
    # when it is asked for again
    resumed, _, info = _make(tmp_path / "stopped", **rule)
    err = capfd.readouterr().err
    # then it resumes from step 20 and ends where an unbroken relaxation ends, bit for bit
    whole, _, unbroken = _make(tmp_path / "whole", **rule)
    assert info["resumed_from_step"] == 20 and unbroken["resumed_from_step"] == 0
    assert info["steps"] == unbroken["steps"] == 30
    assert np.array_equal(resumed, whole)
    assert not checkpoint.exists()
    # and the ranks it was checkpointed on are recorded (0: not known), and said when they
    # differ from this run's
    assert info["resumed_ranks"] == (1 if ranks_recorded else 0)
    warned = "checkpointed on 0 ranks, now 1: the glass is then not bit for bit"
    assert (warned in err) == (not ranks_recorded)


def _history(values, other=1.0):
    """Checks whose three stopping statistics take ``values`` (the 1st percentile ``other``)."""
    return [dict.fromkeys(STATISTICS[:3], v) | {"nn_distance_p01": other} for v in values]


@pytest.mark.parametrize("scale", [2.0**-10, 1.0, 2.0**10])
def test_the_stopping_rule_is_relative_and_inclusive_at_its_tolerance(scale):
    # given a window of three checks 0.75, 1, 1.25 (× a unit, a power of two so that the
    # sums are exact): range 0.5 × their mean
    window = [scale * v for v in (0.75, 1.0, 1.25)]
    history = _history([5 * scale] + window)
    # then a tolerance of exactly 0.5 settles it, a smaller one does not
    assert _settled(history, GlassRule(settle_checks=3, settle_tolerance=0.5))
    assert not _settled(history, GlassRule(settle_checks=3, settle_tolerance=0.4375))
    # and a range of 0.06 about a mean of 0.51 (12% of it) is outside 5% in every unit
    history = _history([5 * scale] + [scale * v for v in (0.48, 0.51, 0.54)])
    assert not _settled(history, GlassRule(settle_checks=3, settle_tolerance=0.05))


def test_the_window_needs_one_check_more_than_its_length_and_ignores_the_1st_percentile():
    rule = GlassRule(settle_checks=3, settle_tolerance=0.05)
    # given exactly settle_checks + 1 checks, the last three equal: then settled
    assert _settled(_history([9.0, 1.0, 1.0, 1.0]), rule)
    # and a 1st percentile that still moves does not hold it back
    varying = _history([9.0, 1.0, 1.0, 1.0])
    for check, p01 in zip(varying, (0.1, 0.5, 0.2, 0.9), strict=True):
        check["nn_distance_p01"] = p01
    assert _settled(varying, rule)


def test_the_default_rule_is_pinned_since_each_default_is_in_every_glass_key():
    # the README's scene table states these defaults; cfl, the jitter of a jittered start
    # and the checkpoint interval are GlassRule's own: changing any of them renames every
    # cached glass (its key's digest), so they are pinned here too
    assert glass.RULE_DEFAULTS == {
        "start": "random", "start_sigma_over_dx": 0.3, "form": "symmetric",
        "damping_time": 2.0, "stress_epsilon": 0.0, "cfl": 0.25, "max_steps": 4000,
        "check_every": 25, "settle_tolerance": 0.05, "settle_checks": 4, "checkpoint_every": 4,
    }  # fmt: skip
