"""Relaxed glasses (sphstudy.dynamics.relaxation, scene "glass"): determinism, cache, resume."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphstudy.campaign.spec import SpecError, parse_spec
from sphstudy.dynamics.relaxation import STATISTICS, GlassRule, _settled, glass_key, glass_path
from tests.scene_driver import launch

DRIVER = "tests.glass_driver"


def _settings(cache, n=8, kernel="cubic", **rule):
    lines = [f'cache = "{cache}"', f'kernel = "{kernel}"', f"n = {n}", "dx_over_h = 0.8333",
             "seed = 5", "[rule]"] + [f"{k} = {json.dumps(v)}" for k, v in rule.items()]
    return "\n".join(lines) + "\n"


def _glass(tmp_path, cache, n_ranks=1, **rule):
    out = launch(_settings(cache, **rule), n_ranks, tmp_path, module=DRIVER)
    return out["positions"], json.loads(str(out["info"]))


QUICK = {"max_steps": 200, "check_every": 10}


@pytest.mark.mpi
def test_a_glass_built_twice_from_the_same_key_is_identical_and_then_comes_from_the_cache(tmp_path):
    # given one key relaxed in two empty caches, on 2 ranks each
    first, info_first = _glass(tmp_path, tmp_path / "a", 2, **QUICK)
    second, info_second = _glass(tmp_path, tmp_path / "b", 2, **QUICK)
    # then the two glasses are the same bits, and each was relaxed (not loaded)
    assert np.array_equal(first, second)
    assert not info_first["cached"] and info_first["steps"] > 0
    # when the key is asked for again, then the cached glass is loaded, unchanged
    again, info_again = _glass(tmp_path, tmp_path / "a", 2, **QUICK)
    assert info_again["cached"] and np.array_equal(again, first)
    # and the particles did move: a relaxed glass is not its random start
    assert info_first["final_zeroth_moment_median"] < 0.5


@pytest.mark.mpi
def test_a_corrupt_or_unreadable_cache_entry_is_rebuilt(tmp_path, capfd):
    cache = tmp_path / "cache"
    original, _ = _glass(tmp_path, cache, **QUICK)
    key = glass_key("cubic", 3, 8, 0.8333, 5, GlassRule(**QUICK))
    path = glass_path(cache, key)
    assert path.exists()
    # given a flipped coordinate in the stored glass (its SHA-256 no longer matches)
    with h5py.File(path, "r+") as f:
        f["positions"][3, 1] += 0.25
    rebuilt, info = _glass(tmp_path, cache, **QUICK)
    # then it is rebuilt, identical to the original, and not served from the cache
    assert not info["cached"] and np.array_equal(rebuilt, original)
    # given a file that is not HDF5 at all, then it is rebuilt too
    path.write_bytes(b"not a glass")
    rebuilt, info = _glass(tmp_path, cache, **QUICK)
    assert not info["cached"] and np.array_equal(rebuilt, original)


@pytest.mark.slow
@pytest.mark.mpi
def test_a_killed_relaxation_resumes_from_its_last_checkpoint(tmp_path):
    # given a relaxation that cannot settle (its window is longer than the run),
    # checkpointed at every check
    rule = {"max_steps": 400, "check_every": 5, "checkpoint_every": 1, "settle_checks": 1000}
    settings = tmp_path / "spec.toml"
    settings.write_text(_settings(tmp_path / "killed", **rule))
    key = glass_key("cubic", 3, 8, 0.8333, 5, GlassRule(**rule))
    checkpoint = glass_path(tmp_path / "killed", key).with_suffix(".checkpoint.h5")
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    mpiexec = str(Path(sys.executable).parent / "mpiexec")
    cmd = [mpiexec, "-n", "2", sys.executable, "-m", DRIVER, str(settings), str(tmp_path / "x.npz")]
    proc = subprocess.Popen(cmd, env=env, cwd=Path(__file__).parent.parent,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    # when it is killed (SIGKILL, every rank) once a checkpoint past step 50 exists
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with h5py.File(checkpoint, "r") as f:
                if f.attrs["steps"] >= 50:
                    break
        except (OSError, KeyError):
            pass
        time.sleep(0.05)
    assert proc.poll() is None, "the relaxation ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    with h5py.File(checkpoint, "r") as f:
        at = int(f.attrs["steps"])
    # then the next run resumes from that step, and ends where an unbroken run ends
    resumed, info = _glass(tmp_path, tmp_path / "killed", 2, **rule)
    whole, info_whole = _glass(tmp_path, tmp_path / "whole", 2, **rule)
    assert info["resumed_from_step"] >= at >= 50 and info_whole["resumed_from_step"] == 0
    assert info["steps"] == info_whole["steps"] == 400
    assert np.array_equal(resumed, whole)
    assert not checkpoint.exists()  # a finished glass leaves no checkpoint behind


@pytest.mark.slow
@pytest.mark.mpi
def test_the_plus_form_orders_a_random_start_and_the_difference_form_does_not(tmp_path):
    # given the same random start relaxed by the two forms of the pressure force
    plus, plus_info = _glass(tmp_path, tmp_path / "c", form="symmetric")
    diff, diff_info = _glass(tmp_path, tmp_path / "c", form="difference")
    # then the "+" form (every pair repels at P > 0) leaves a far smaller zeroth-moment
    # residual and correction-matrix deviation than the difference form (Price 2012)
    assert plus_info["settled"] and diff_info["settled"]
    assert plus_info["final_zeroth_moment_median"] < 0.2 * diff_info["final_zeroth_moment_median"]
    plus_matrix, diff_matrix = (info["final_matrix_deviation_median"]
                                for info in (plus_info, diff_info))  # fmt: skip
    assert plus_matrix < 0.5 * diff_matrix


def _history(values):
    return [dict.fromkeys(STATISTICS, v) for v in values]


def test_the_stopping_rule_needs_a_full_window_within_the_tolerance():
    rule = GlassRule(settle_checks=3, settle_tolerance=0.05)
    # given statistics that still fall by 10% per check, then not settled
    assert not _settled(_history([1.0, 0.9, 0.81, 0.729]), rule)
    # given the last three within 5% of their mean, then settled
    assert _settled(_history([1.0, 0.5, 0.50, 0.51, 0.52]), rule)
    # given too few checks for a window past the start, then not settled
    assert not _settled(_history([1.0, 1.0, 1.0]), rule)


@pytest.mark.parametrize("key,value,message", [
    ("start", '"lattice"',
     "scene.glass.start = 'lattice' is not allowed; expected 'random' or 'jittered'"),
    ("form", '"plus"',
     "scene.glass.form = 'plus' is not allowed; expected 'symmetric' or 'difference'"),
    ("damping_time", "0",
     "scene.glass.damping_time = 0.0 is not allowed; expected a positive number"),
    ("max_steps", "10", "scene.glass.max_steps = 10 is below check_every"),
])  # fmt: skip
def test_a_bad_glass_key_is_refused_naming_it_and_the_allowed_values(key, value, message):
    text = ('[campaign]\nname = "g"\ndim = 3\n[grid]\nscene = ["glass"]\nkernel = ["cubic"]\n'
            'dx_over_h = [0.8333]\nh_over_lambda = [0.1]\n'
            f"[scene.glass]\n{key} = {value}\n")
    with pytest.raises(SpecError) as err:
        parse_spec(text)
    assert message in str(err.value)
