"""The disorder statistics (sphstudy.particles.disorder) against their definitions, in any unit.

Each statistic is recomputed particle by particle by brute force from the module notes —
|Σ_b V_b ∇W_ab| h_a, ‖M_a − I‖_F with M_a = Σ_b V_b ∇W_ab ⊗ (x_b − x_a), and
min_b r_ab / Δx — and its quantile is then the k-th smallest value, k = ⌈q n⌉, read off
1/100-decade bins: never below it, at most one bin (a factor 10^(1/100)) above it, and
always within the exact extremes of the values.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from sphstudy.core.boxes import BoxGeometry
from sphstudy.core.fields import PlaneWave
from sphstudy.core.kernels import get_kernel
from sphstudy.particles.case import build_periodic_set, measure_set
from sphstudy.particles.disorder import DISORDER_STATISTICS, finish_disorder, measure_disorder

CUBIC, QUINTIC = get_kernel("cubic"), get_kernel("quintic")
BIN = 10 ** (1 / 100)
# the metric keys each statistic gives a record (docs/usage.md, "Scenes")
RECORD_KEYS = {"zeroth_moment": ("zeroth_moment_median", "zeroth_moment_p99"),
               "matrix_deviation": ("matrix_deviation_median", "matrix_deviation_p99"),
               "nearest": ("nn_distance_median", "nn_distance_p01", "nn_distance_p99")}
QUANTILES = {"median": 0.5, "p01": 0.01, "p99": 0.99}


def _set(spacing=1 / 8, n=8, sigma=0.2, kappa=2.0, dx_over_h=1 / 1.2, seed=3):
    """A jittered periodic 3D box of n³ particles at lattice spacing ``spacing`` (any unit)."""
    h = spacing / dx_over_h
    geom = BoxGeometry(3, n, n * spacing, spacing, h, dx_over_h, h, h, 1, (1, 0, 0), kappa)
    return build_periodic_set(geom, sigma_over_dx=sigma, seed=seed)


def _brute_force(pset, kernel):
    """Per-target zeroth moment, matrix deviation and nearest distance (module notes)."""
    pos, h, dim = pset.positions, pset.geom.h, pset.positions.shape[1]
    volume = np.broadcast_to(np.asarray(pset.nominal_volume, dtype=float), (pos.shape[0],))
    zeroth, deviation, nearest = [], [], []
    for a in range(pset.n_targets):
        d = pos[a] - pos  # x_a − x_b
        r = np.linalg.norm(d, axis=1)
        inside = (r > 0) & (r < kernel.kappa * h)
        # ∇_a W_ab = w'(q) / h^(d+1) · (x_a − x_b) / r
        grad = (kernel.dw_dq(r[inside] / h, dim) / h ** (dim + 1) / r[inside])[:, None] * d[inside]
        zeroth.append(np.linalg.norm(volume[inside] @ grad) * h)
        matrix = np.einsum("b,bi,bj->ij", volume[inside], grad, -d[inside])
        deviation.append(np.linalg.norm(matrix - np.eye(dim)))
        nearest.append(r[r > 0].min() / pset.geom.dx)
    return {"zeroth_moment": np.array(zeroth), "matrix_deviation": np.array(deviation),
            "nn_distance": np.array(nearest)}  # fmt: skip


def _assert_read_within_a_bin(stats, values):
    for name, per_target in values.items():
        ordered = np.sort(per_target)
        names = QUANTILES if name == "nn_distance" else {"median": 0.5, "p99": 0.99}
        for label, q in names.items():
            kth = ordered[math.ceil(q * ordered.size) - 1]
            got = stats[f"{name}_{label}"]
            assert kth <= got <= kth * BIN, (name, label, got, kth)
            assert ordered[0] <= got <= ordered[-1], (name, label)


@pytest.mark.parametrize("spacing", [1 / 8, 1.0, 8.0])
def test_each_statistic_is_its_definitions_quantile_whatever_the_unit_of_length(spacing):
    # given a jittered box with Δx = 1/8, 1 or 8 (h = 1.2 Δx)
    pset = _set(spacing)
    # when its disorder is measured
    part, _ = measure_disorder(pset, [CUBIC])
    stats = finish_disorder(part, [CUBIC])[CUBIC.label]
    # then every statistic is the quantile of its brute-force per-particle values, which
    # are non-dimensional: the same at every spacing
    values = _brute_force(pset, CUBIC)
    _assert_read_within_a_bin(stats, values)
    reference = _brute_force(_set(1 / 8), CUBIC)
    for name in values:
        np.testing.assert_allclose(values[name], reference[name], rtol=1e-9, atol=1e-12)


def test_on_a_perfect_lattice_the_nearest_distance_is_one_spacing_and_the_moment_vanishes():
    # given a perfect lattice of spacing 0.3 (the extremes of each statistic agree)
    stats = finish_disorder(measure_disorder(_set(0.3, sigma=0.0), [CUBIC])[0],
                            [CUBIC])[CUBIC.label]  # fmt: skip
    # then the nearest distance is exactly one spacing at every quantile, not a bin edge
    for label in QUANTILES:
        assert stats[f"nn_distance_{label}"] == pytest.approx(1.0, rel=1e-12)
    # and Σ V ∇W vanishes by symmetry, to round-off
    assert stats["zeroth_moment_median"] < 1e-12 and stats["zeroth_moment_p99"] < 1e-12


def test_a_statistic_beyond_the_histograms_top_reads_within_its_exact_extremes():
    # given nominal volumes 10^7 times too large (a snapshot's m/ρ in the wrong unit): every
    # particle's M is about 10^7 I, past the histograms' last bin (10^6)
    pset = _set()
    pset = dataclasses.replace(pset, nominal_volume=1e7 * pset.geom.dx**3)
    values = _brute_force(pset, CUBIC)["matrix_deviation"]
    assert values.min() > 1e6
    stats = finish_disorder(measure_disorder(pset, [CUBIC])[0], [CUBIC])[CUBIC.label]
    # then its quantiles are not the bin's edge but lie within the values' extremes
    for label in ("median", "p99"):
        assert values.min() <= stats[f"matrix_deviation_{label}"] <= values.max()


@pytest.mark.parametrize("fused, asked", [("nominal", "summation"), ("summation", "nominal")])
def test_sums_a_pass_added_for_another_volume_rule_are_not_used(fused, asked):
    # given the two volume rules, whose statistics differ on a jittered box
    want = finish_disorder(measure_disorder(_set(), [CUBIC], asked)[0], [CUBIC])[CUBIC.label]
    other = finish_disorder(measure_disorder(_set(), [CUBIC], fused)[0], [CUBIC])[CUBIC.label]
    assert abs(want["zeroth_moment_median"] / other["zeroth_moment_median"] - 1) > 0.05
    # when the standard pass added its sums under one rule and the other is asked for
    pset = _set()
    measure_set(pset, [CUBIC], PlaneWave(pset.geom.wave_vector), ("standard",), volume=fused,
                disorder=True)  # fmt: skip
    assert "disorder_sums" in pset.cache
    got = finish_disorder(measure_disorder(pset, [CUBIC], asked)[0], [CUBIC])[CUBIC.label]
    # then the statistics are the asked rule's own
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-12), key


def test_a_cached_cell_list_narrower_than_the_widest_kernel_is_not_used():
    # given a box sized for the quintic (κ = 3) whose estimators ran with the cubic only
    # (κ = 2): the cell list they left is too narrow for the quintic's supports
    want = finish_disorder(measure_disorder(_set(kappa=3.0), [CUBIC, QUINTIC])[0],
                           [CUBIC, QUINTIC])  # fmt: skip
    pset = _set(kappa=3.0)
    measure_set(pset, [CUBIC], PlaneWave(pset.geom.wave_vector), ("standard",))
    assert pset.cache["cells"].radius < QUINTIC.kappa * pset.geom.h
    # when the disorder of both kernels is measured on it
    got = finish_disorder(measure_disorder(pset, [CUBIC, QUINTIC])[0], [CUBIC, QUINTIC])
    # then every statistic is that of a fresh set
    for label in want:
        for key, value in want[label].items():
            assert got[label][key] == pytest.approx(value, rel=1e-12), (label, key)


def test_the_seconds_are_the_clock_difference_around_the_measurement(monkeypatch):
    # given a clock that reads 5 s when the measurement starts and 12 s ever after
    import sphstudy.particles.disorder

    pset = _set()
    readings = iter([5.0])
    monkeypatch.setattr(sphstudy.particles.disorder.time, "perf_counter",
                        lambda: next(readings, 12.0))
    # then the measurement took 7 s
    _, seconds = measure_disorder(pset, [CUBIC])
    assert seconds == 7.0


def _second_arguments(monkeypatch, name):
    """The second argument of every call measure_disorder makes to its module's ``name``."""
    import sphstudy.particles.disorder

    seen = []
    original = getattr(sphstudy.particles.disorder, name)

    def counted(first, second, *args, **kwargs):
        seen.append(second)
        return original(first, second, *args, **kwargs)

    monkeypatch.setattr(sphstudy.particles.disorder, name, counted)
    return seen


def test_the_estimators_cell_list_is_reused_when_wide_enough_and_replaced_when_not(monkeypatch):
    # given a count of the cell lists measure_disorder builds itself
    built = _second_arguments(monkeypatch, "build_cell_list")
    # when the estimators ran with the same kernel (their list is exactly as wide as needed)
    pset = _set(kappa=3.0)
    measure_set(pset, [CUBIC], PlaneWave(pset.geom.wave_vector), ("standard",))
    measure_disorder(pset, [CUBIC])
    # then it builds none: the estimators' list serves
    assert built == []
    # and when a wider kernel is measured too, then it builds one as wide as the quintic's
    measure_disorder(pset, [CUBIC, QUINTIC])
    assert len(built) == 1 and built[0] >= QUINTIC.kappa * pset.geom.h


@pytest.mark.parametrize("volume", ["nominal", "summation"])
def test_on_a_perfect_lattice_one_particle_gives_the_whole_sets_statistics(volume, monkeypatch):
    # given a perfect periodic lattice with ghosts for the widest support (every particle's
    # neighbourhood the same, by the lattice's translations), measured whole
    def lattice():
        return _set(0.3, sigma=0.0, kappa=QUINTIC.kappa)

    want = finish_disorder(measure_disorder(lattice(), [CUBIC, QUINTIC], volume)[0],
                           [CUBIC, QUINTIC])  # fmt: skip
    walked = _second_arguments(monkeypatch, "disorder_sums")  # its targets: the first n
    # when it is measured as alike: one particle, counted for all
    pset = lattice()
    part, _ = measure_disorder(pset, [CUBIC, QUINTIC], volume, alike=True)
    got = finish_disorder(part, [CUBIC, QUINTIC])
    # then one target was walked, and its histograms count every target
    assert walked == [1]
    assert part.counts["disorder/nearest"].sum() == pset.n_targets
    # and every statistic is the whole set's: the nearest distance and ‖M − I‖ to
    # round-off (their extremes agree), Σ V ∇W round-off alone in both
    for label in want:
        assert set(got[label]) == set(want[label])
        for key, value in want[label].items():
            if key.startswith("zeroth_moment"):
                assert got[label][key] < 1e-12 and value < 1e-12, (label, key)
            else:
                assert got[label][key] == pytest.approx(value, rel=1e-12), (label, key)


@pytest.mark.parametrize("statistics", [(), ("nearest",), ("matrix_deviation",),
                                        ("zeroth_moment", "nearest")])
def test_only_the_statistics_asked_for_are_measured_and_recorded(statistics):
    # given a jittered box, measured in full
    full = finish_disorder(measure_disorder(_set(), [CUBIC])[0], [CUBIC])[CUBIC.label]
    # when only some statistics are asked for
    part, _ = measure_disorder(_set(), [CUBIC], statistics=statistics)
    got = finish_disorder(part, [CUBIC])[CUBIC.label]
    # then exactly their keys come back (the keys a record is said to get), each the full
    # measurement's value
    assert sorted(got) == sorted(k for name in statistics for k in RECORD_KEYS[name])
    for key, value in got.items():
        assert value == pytest.approx(full[key], rel=1e-12), key
    # and with none asked for, nothing is walked at all
    if not statistics:
        assert not part.counts and not part.maxima


def test_a_campaign_records_the_statistics_it_asks_for_and_the_same_norms(tmp_path):
    # given one small campaign (a perfect and a jittered lattice) with the default
    # statistics, and the same asking for none
    from mpi4py import MPI

    from sphstudy.campaign.runner import run_campaign
    from sphstudy.campaign.spec import parse_spec
    from sphstudy.campaign.store import read_cases

    spec = ('[campaign]\nname = "d"\n{setting}\n[grid]\nkernel = ["cubic"]\n'
            'dx_over_h = [0.8]\nh_over_lambda = [0.15]\nsigma_over_dx = [0.0, 0.2]\n')
    records = {}
    for label, setting in (("all", ""), ("none", "disorder_statistics = []")):
        out = tmp_path / f"{label}.h5"
        run_campaign(parse_spec(spec.format(setting=setting)), out, MPI.COMM_WORLD, quiet=True)
        records[label] = {r["params"]["sigma_over_dx"]: r for r in read_cases(out).values()}
    every = [k for keys in RECORD_KEYS.values() for k in keys]
    for sigma in (0.0, 0.2):
        full, bare = records["all"][sigma]["metrics"], records["none"][sigma]["metrics"]
        # then the default records every statistic, on the perfect lattice too (there
        # measured on one particle: the nearest distance is one spacing)
        assert set(every) <= set(full), sigma
        # and asking for none records none of them
        assert not set(every) & set(bare), sigma
        # and the norms do not depend on which statistics were measured
        for key in ("l2", "linf", "l2_discretisation"):
            assert bare[key] == pytest.approx(full[key], rel=1e-12), (sigma, key)
    assert records["all"][0.0]["metrics"]["nn_distance_p01"] == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("statistics", [("zeroth_moment", "matrix_deviation"), ("nearest",),
                                        DISORDER_STATISTICS])
def test_the_nearest_distance_walks_only_when_asked_for(statistics, monkeypatch):
    # given a jittered box whose estimators' pass added the two sums
    pset = _set()
    measure_set(pset, [CUBIC], PlaneWave(pset.geom.wave_vector), ("standard",), disorder=True)
    walks = _second_arguments(monkeypatch, "nearest_distances")
    # when the statistics are measured
    measure_disorder(pset, [CUBIC], statistics=statistics)
    # then the nearest distance (a walk of its own) ran for the targets only if asked for
    assert walks == ([pset.n_targets] if "nearest" in statistics else [])


@pytest.mark.parametrize(("sigma", "timing", "kernels"),
                         [(0.0, "fused", ["cubic"]), (0.2, "fused", ["cubic"]),
                          (0.2, "separate", ["cubic", "wendland_c4"])],
                         ids=["perfect", "jittered", "separate-two-kernels"])
def test_after_the_warm_up_a_campaign_loads_no_pass(sigma, timing, kernels, monkeypatch):
    # given a one-case campaign of a jittered lattice (whose pass adds the disorder sums) or
    # a perfect one (whose pass does not), or a case per kernel timed apart (whose set's
    # statistics are measured for both kernels at once), in a process that has loaded no
    # generated pass
    from mpi4py import MPI

    from sphstudy.campaign import runner
    from sphstudy.campaign.spec import parse_spec
    from sphstudy.core import passes

    monkeypatch.setattr(passes, "_LOADED", {})
    warmed = []
    warm_up = runner.warm_up

    def recorded(*args, **kwargs):
        seconds = warm_up(*args, **kwargs)
        warmed.append(set(passes._LOADED))
        return seconds

    monkeypatch.setattr(runner, "warm_up", recorded)
    spec = (f'[campaign]\nname = "w"\ntiming = "{timing}"\n[grid]\n'
            f'kernel = {json.dumps(kernels)}\ndx_over_h = [0.8]\n'
            f'h_over_lambda = [0.15]\nsigma_over_dx = [{sigma}]\n')
    # when it runs (in memory), warming up first as every run does
    runner.run_campaign(parse_spec(spec), None, MPI.COMM_WORLD, quiet=True)
    # then the warm-up loaded every pass the case used: the first case's seconds hold no
    # load (nor, from an empty cache, a compile)
    assert len(warmed) == 1 and warmed[0]
    assert set(passes._LOADED) == warmed[0]
