"""Sampled evaluation: the neighbourhoods of random targets, built without the box."""

import numpy as np
import pytest

from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.core.lattice import MAX_DISPLACEMENT, gaussian_displacements, sample_targets, size_box
from sphstudy.core.operators import FIXED_H_GRADIENTS, LAPLACIAN_ESTIMATORS
from sphstudy.particles.case import (
    build_periodic_set,
    build_sampled_set,
    evaluate_sampled,
    evaluate_set,
)

KERNELS = [get_kernel("cubic"), get_kernel("quintic")]


def test_displacements_never_exceed_the_box_muller_bound():
    # given a million standard-normal draws of the generator positions use
    xi = gaussian_displacements(np.arange(10**6), 3, seed=123)
    # then none exceeds the bound sampled neighbourhoods rely on (and the tails are normal)
    assert np.abs(xi).max() <= MAX_DISPLACEMENT
    assert 4.0 < np.abs(xi).max()


def test_sampled_targets_are_distinct_uniform_and_reproducible():
    geom = size_box(3, 0.5, 0.05, 2.0)
    a = sample_targets(geom, 5000, 9)
    assert len(np.unique(a)) == 5000 and a.min() >= 0 and a.max() < geom.n_particles
    np.testing.assert_array_equal(a, sample_targets(geom, 5000, 9))
    assert abs(a.mean() / geom.n_particles - 0.5) < 0.02  # uniform over the box
    with pytest.raises(ValueError, match="targets must be an integer"):
        sample_targets(geom, geom.n_particles + 1, 0)


@pytest.mark.parametrize("volume", ["nominal", pytest.param("summation", marks=pytest.mark.slow)])
def test_sampled_estimates_equal_the_full_box_particle_by_particle(volume):
    # given a disordered periodic box evaluated whole
    geom = size_box(3, 0.5, 0.1, max(k.kappa for k in KERNELS))
    sigma, seed = 0.2, 4
    wave = PlaneWave(geom.wave_vector)
    full = build_periodic_set(geom, sigma, seed)
    whole = evaluate_set(full, KERNELS, wave, FIXED_H_GRADIENTS, LAPLACIAN_ESTIMATORS,
                         volume)["estimates"]  # fmt: skip
    index = {g: i for i, g in enumerate(full.gids[: full.n_owned])}
    # when a few hundred random targets are evaluated from their neighbourhoods alone
    targets = sample_targets(geom, 120, 11)
    part = build_sampled_set(geom, targets, sigma, seed, volume=volume)
    sampled = evaluate_set(part, KERNELS, wave, FIXED_H_GRADIENTS, LAPLACIAN_ESTIMATORS,
                           volume)["estimates"]  # fmt: skip
    # then every estimate at every target is the full box's, to round-off
    rows = np.array([index[g] for g in targets])
    for kernel in KERNELS:
        for name in FIXED_H_GRADIENTS:
            got = sampled.gradients[kernel.label][name]
            want = whole.gradients[kernel.label][name][rows]
            assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)), (kernel, name)
        for name in LAPLACIAN_ESTIMATORS:
            got = sampled.laplacians[kernel.label][name]
            want = whole.laplacians[kernel.label][name][rows]
            assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want)), (kernel, name)


def test_sampled_norm_is_within_its_uncertainty_and_every_target_gives_the_full_norm():
    # given a disordered box and its full-box norms
    kernel = get_kernel("cubic")
    geom = size_box(3, 0.5, 0.05, kernel.kappa)  # 40³
    wave = PlaneWave(geom.wave_vector)
    full = evaluate_set(build_periodic_set(geom, 0.2, 1), [kernel], wave, ("standard", "rk1"))
    # when 3000 random targets are evaluated in batches
    targets = sample_targets(geom, 3000, 2)
    sampled = evaluate_sampled(geom, targets, [kernel], wave, ("standard", "rk1"),
                               sigma_over_dx=0.2, seed=1)  # fmt: skip
    # then each sampled L2 lies within 3 standard errors of the full-box L2
    for name in ("standard", "rk1"):
        s = sampled["kernels"][kernel.label]["gradient"][name]
        f = full["kernels"][kernel.label]["gradient"][name]
        assert 0 < s["l2_stderr"] < 0.05 * s["l2"]
        assert abs(s["l2"] - f["l2"]) <= 3 * s["l2_stderr"], (name, s, f)
    # and sampling every particle reproduces the full-box norm to round-off
    small = size_box(3, 0.5, 0.1, kernel.kappa)
    every = evaluate_sampled(small, np.arange(small.n_particles), [kernel], wave, ("standard",),
                             sigma_over_dx=0.2, seed=1)  # fmt: skip
    whole = evaluate_set(build_periodic_set(small, 0.2, 1), [kernel], wave, ("standard",))
    got = every["kernels"][kernel.label]["gradient"]["standard"]["l2"]
    want = whole["kernels"][kernel.label]["gradient"]["standard"]["l2"]
    assert got == pytest.approx(want, rel=1e-12)


@pytest.mark.mpi
def test_sampled_campaign_on_two_ranks_agrees_with_the_full_campaign(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from sphstudy.campaign.store import read_cases

    # given the same small campaign, whole and with 1500 sampled targets per case
    spec = """
[campaign]
name = "{name}"
dim = 3
targets = {targets}

[grid]
kernel = ["cubic"]
dx_over_h = [0.5]
h_over_lambda = [0.05]
sigma_over_dx = [0.1]
estimator = ["standard", "corrected"]
"""
    mpiexec = Path(sys.executable).parent / "mpiexec"
    results = {}
    for name, targets in (("whole", 0), ("sampled", 1500), ("single", 1)):
        path = tmp_path / f"{name}.toml"
        path.write_text(spec.format(name=name, targets=targets))
        out = tmp_path / f"{name}.h5"
        # when each runs under mpiexec -n 2 (the sample split over the ranks)
        proc = subprocess.run([str(mpiexec), "-n", "2", sys.executable, "-m", "sphstudy.cli",
                               "run", str(path), "-o", str(out), "--quiet"],
                              capture_output=True, text=True, timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-3000:]
        results[name] = {c["params"]["estimator"]: c for c in read_cases(out).values()}
    # then each sampled L2 is within 3 of its standard errors of the whole-box L2,
    # and the record says it was sampled
    for estimator, case in results["sampled"].items():
        whole = results["whole"][estimator]["metrics"]["l2"]
        got, err = case["metrics"]["l2"], case["metrics"]["l2_stderr"]
        assert case["geometry"]["sampled_targets"] == 1500
        assert abs(got - whole) <= 3 * err, (estimator, got, whole, err)
        assert "l2_stderr" not in results["whole"][estimator]["metrics"]
    # and a sample smaller than the ranks (one rank with no share) still completes, its
    # one-target norm finite and its standard error undefined rather than invented
    for case in results["single"].values():
        assert np.isfinite(case["metrics"]["l2"]) and np.isnan(case["metrics"]["l2_stderr"])


def test_a_huge_box_is_refused_whole_and_planned_sampled():
    from sphstudy.campaign.runner import plan_campaign
    from sphstudy.campaign.spec import SpecError, parse_spec

    spec = """
[campaign]
name = "huge"
dim = 3
{targets}
[grid]
kernel = ["cubic"]
dx_over_h = [0.5]
h_over_lambda = [0.001953125]
sigma_over_dx = [0.1]
"""
    # given a 1024³ box (1.07e9 particles), when it is asked for whole, then it is refused
    with pytest.raises(SpecError, match="memory budget"):
        parse_spec(spec.format(targets=""))
    # and with 10⁴ sampled targets it is accepted, planned by the sample's cost and memory
    (row,) = plan_campaign(parse_spec(spec.format(targets="targets = 10000")), 4 * 2**30)
    assert row["particles"] == 1024**3
    assert row["pairs"] < 10_000 * 300 and row["memory_bytes"] < 2**31
    with pytest.raises(SpecError, match="campaign.targets"):
        parse_spec(spec.format(targets="targets = -5"))


@pytest.mark.slow
def test_stated_uncertainty_covers_the_full_box_norm_coverage():
    # given a 40³ disordered box and its full-box norms
    kernel = get_kernel("cubic")
    geom = size_box(3, 0.5, 0.05, kernel.kappa)
    wave = PlaneWave(geom.wave_vector)
    names = ("standard", "corrected")
    full = evaluate_set(build_periodic_set(geom, 0.1, 0), [kernel], wave, names)
    full = full["kernels"][kernel.label]["gradient"]
    # when 40 independent samples of 1000 targets each are evaluated
    z = {name: [] for name in names}
    for sample_seed in range(1000, 1040):
        targets = sample_targets(geom, 1000, sample_seed)
        got = evaluate_sampled(geom, targets, [kernel], wave, names, sigma_over_dx=0.1, seed=0)
        for name in names:
            s = got["kernels"][kernel.label]["gradient"][name]
            z[name].append((s["l2"] - full[name]["l2"]) / s["l2_stderr"])
    # then the 95% interval (±1.96 standard errors) covers the full norm about 95% of
    # the time (40 samples: ≥ 85% is 3 binomial standard deviations) and z has unit
    # spread (within what 40 samples allow)
    for name, values in z.items():
        values = np.array(values)
        assert np.mean(np.abs(values) < 1.96) >= 0.85, (name, values)
        assert 0.6 < values.std() < 1.4, (name, values.std())
