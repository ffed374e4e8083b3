"""The dynamic scheduler (issue 21): its policy and its simulator on known cost lists, and
the real scheduler under mpiexec — same results on 1 and 3 ranks, uneven groups
spread by cost, and the simulator's static and dynamic figures side by side.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from sphstudy.campaign.store import read_cases
from sphstudy.parallel.schedule import Planner, simulate

MPIEXEC = Path(sys.executable).parent / "mpiexec"


def test_one_rank_group_runs_everything_in_sequence():
    costs = [3.0, 1.0, 2.0, 0.5]
    for policy in ("static", "dynamic"):
        result = simulate(costs, 1, policy, serve_seconds=0.0)
        assert result["seconds"] == pytest.approx(6.5) and result["efficiency"] == 1.0


def test_equal_groups_divide_evenly_and_bookkeeping_adds_its_time():
    # given 12 equal groups on 4 rank groups, then 3 rounds either way
    costs = [1.0] * 12
    assert simulate(costs, 4, "static", serve_seconds=0.0)["seconds"] == pytest.approx(3.0)
    assert simulate(costs, 4, "dynamic", serve_seconds=0.0)["seconds"] == pytest.approx(3.0)
    # and each report costs rank 0 its bookkeeping time (9 reports of workers, 3 rounds)
    assert simulate(costs, 4, "dynamic", serve_seconds=0.01)["seconds"] > 3.0
    assert simulate(costs, 4, "static", serve_seconds=0.01)["seconds"] == pytest.approx(3.12)


def test_uneven_groups_are_balanced_where_lockstep_rounds_wait():
    # given one large group per round beside small ones (lockstep waits for the large)
    costs = [4.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    static = simulate(costs, 2, "static", serve_seconds=0.0)
    dynamic = simulate(costs, 2, "dynamic", serve_seconds=0.0)
    # then lockstep is 4 + 1 + 1 + 1 + 1 = 8, list scheduling the optimum 8 too …
    assert static["seconds"] == pytest.approx(8.0)
    assert dynamic["seconds"] == pytest.approx(8.0)
    # … but with three large groups lockstep pairs a large with a small, dynamic does not
    costs = [4.0, 4.0, 4.0, 1.0, 1.0, 1.0, 1.0]
    assert simulate(costs, 2, "static", serve_seconds=0.0)["seconds"] == pytest.approx(10.0)
    assert simulate(costs, 2, "dynamic", serve_seconds=0.0)["seconds"] == pytest.approx(8.0)
    # and the makespan is never below the largest group nor the mean load
    for n in (2, 3, 5, 16):
        s = simulate(costs, n, "dynamic", serve_seconds=0.0)["seconds"]
        assert s >= max(max(costs), sum(costs) / n) - 1e-12


def test_the_planner_grants_largest_first_and_only_what_covers_rank_0s_next_group():
    planner = Planner([5.0, 1.0, 3.0, 1.0, 1.0], workers=[1])
    # when rank 0 decides at t = 0, then it takes the largest, and the worker gets the next
    # ones, largest first, while it would idle through most of each before 1.25 × 5 s
    grants, own = planner.decide(0.0)
    assert own == 0 and grants == {1: [2, 1, 3, 4]} and planner.dry[1] == pytest.approx(6.0)
    # and its first report (late: at 3.5 s) moves its estimate by as much
    planner.report(1, 3.5)
    assert list(planner.held[1]) == [1, 3, 4] and planner.dry[1] == pytest.approx(6.5)
    # and with nothing left rank 0 has no group and waits for the worker
    assert planner.decide(5.0) == ({}, None) and planner.busy()


@pytest.mark.parametrize("policy", ["static", "dynamic"])
def test_the_hdf5_rewrites_come_after_the_first_group_and_then_every_interval(policy):
    # given ten 4 s groups of 3 cases on one rank, rewrites at 0.1 s a new case, every 10 s
    result = simulate([4.0] * 10, 1, policy, serve_seconds=0.0, cases=[3] * 10,
                      write_seconds=0.1, interval=10.0)
    # then the file is written after group 1 (3 cases, at 4 s), and then after groups 4, 7
    # and 10, the first books ≥ 10 s after the last rewrite ended (9 new cases each)
    assert result["seconds"] == pytest.approx(40.0 + 0.3 + 3 * 0.9, rel=1e-12)
    # and without case counts nothing is written
    assert simulate([4.0] * 10, 1, policy, serve_seconds=0.0)["seconds"] == pytest.approx(40.0)


def _run(spec, out, n):
    cmd = [str(MPIEXEC), "-n", str(n), sys.executable, "-m", "sphstudy.cli", "run", str(spec),
           "-o", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.mpi
def test_1_and_3_ranks_give_the_same_file_and_every_group_runs_once(tmp_path):
    # given a campaign of groups of very different sizes
    spec = tmp_path / "uneven.toml"
    spec.write_text("""
[campaign]
name = "uneven"
dim = 2
timing = "separate"

[grid]
kernel = ["cubic"]
dx_over_h = [0.7]
h_over_lambda = [0.2, 0.1, 0.05, 0.02]
sigma_over_dx = [0.1]
seed = [0, 1]
estimator = ["standard", "corrected"]
""")
    one = read_cases(tmp_path / "one.h5") if _run(spec, tmp_path / "one.h5", 1) else None
    _run(spec, tmp_path / "three.h5", 3)
    three = read_cases(tmp_path / "three.h5")
    # then the same cases with the same metrics, and no case twice in the journal
    assert set(one) == set(three) and len(one) == 16
    for case_id, rec in one.items():
        assert three[case_id]["metrics"]["l2"] == rec["metrics"]["l2"]
    lines = Path(str(tmp_path / "three.h5") + ".journal").read_bytes().splitlines()[1:]
    assert len(lines) == 16
    # and the simulator, from the measured times, gives both policies for 1 … 4 ranks
    proc = subprocess.run([sys.executable, "-m", "sphstudy.cli", "plan", str(spec),
                           "--simulate", "--ranks", "1,2,4", "--times-from",
                           str(tmp_path / "one.h5")], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    rows = [line.split("|") for line in proc.stdout.splitlines() if line.startswith("| 1 ")
            or line.startswith("| 2 ") or line.startswith("| 4 ")]  # fmt: skip
    assert len(rows) == 3 and f"measured in {tmp_path / 'one.h5'}" in proc.stdout
    # one rank: the measured times in sequence, each group's untimed share per case, plus
    # rank 0's books for each group
    from sphstudy.campaign.runner import (
        HDF5_SECONDS_PER_CASE,
        UNTIMED_SECONDS_PER_CASE,
        _group_cases,
        box_limit,
        measured_group_seconds,
    )
    from sphstudy.campaign.spec import load_spec
    from sphstudy.parallel.schedule import SERVE_SECONDS

    campaign = load_spec(spec)
    groups = _group_cases(list(campaign.cases), box_limit(campaign.settings))
    times = [t + UNTIMED_SECONDS_PER_CASE * len(g[2]) for t, g in
             zip(measured_group_seconds(campaign, tmp_path / "one.h5"), groups, strict=True)]
    # and one HDF5 rewrite (under 10 s in all), after the first group's books: the largest
    first = min(range(len(times)), key=lambda i: (-times[i], i))
    assert sum(times) < 10.0
    wall = (sum(times) + SERVE_SECONDS * len(times)
            + HDF5_SECONDS_PER_CASE * len(groups[first][2]))  # fmt: skip
    assert float(rows[0][6]) == pytest.approx(wall, abs=0.006)
    assert float(rows[0][7].strip().rstrip("%")) == pytest.approx(100 * sum(times) / wall, abs=0.6)


@pytest.mark.mpi
def test_a_large_box_runs_on_every_rank_and_the_small_ones_side_by_side(tmp_path):
    # given one box of 110,592 particles (two ranks' worth at 10⁵ a rank) and three small
    spec = tmp_path / "mixed.toml"
    spec.write_text("""
[campaign]
name = "mixed"
timing = "separate"

[grid]
kernel = ["cubic"]
dx_over_h = [0.7]
h_over_lambda = [0.03, 0.2, 0.15, 0.1]
sigma_over_dx = [0.0]
estimator = ["standard"]
""")
    # when it runs on 2 ranks with ranks_per_case auto
    proc = _run(spec, tmp_path / "mixed.h5", 2)
    # then the large box ran first on both ranks, the small ones on one rank each
    assert ("1 groups on 1 rank group of 2 ranks; then 3 groups on 2 rank groups of 1 rank "
            "each") in proc.stderr
    ranks = {r["geometry"]["n_particles"]: r["geometry"]["ranks"]
             for r in read_cases(tmp_path / "mixed.h5").values()}  # fmt: skip
    assert ranks == {110_592: 2, 2_744: 1, 1_000: 1, 343: 1}


def test_ranks_beyond_the_cores_share_them_and_stretch_the_wall_time():
    # given a campaign simulated on 4 ranks with a core each and on 4 ranks sharing 2 cores
    from sphstudy.campaign.runner import simulate_campaign
    from sphstudy.campaign.spec import parse_spec

    campaign = parse_spec("""
[campaign]
name = "shared"
[grid]
kernel = ["cubic"]
dx_over_h = [0.5, 0.7]
h_over_lambda = [0.2, 0.1]
sigma_over_dx = [0.1]
estimator = ["standard"]
seed = [0, 1, 2]
""")
    own = simulate_campaign(campaign, [1, 2, 4])["rows"]
    shared = simulate_campaign(campaign, [1, 2, 4], cores=2)["rows"]
    # then up to 2 ranks nothing changes, and 4 ranks take twice as long at half the efficiency
    for a, b in zip(own[:2], shared[:2], strict=True):
        assert a == b
    for policy in ("static", "dynamic"):
        assert shared[2][f"{policy}_seconds"] == pytest.approx(2 * own[2][f"{policy}_seconds"],
                                                               rel=1e-12)  # fmt: skip
        assert shared[2][f"{policy}_efficiency"] == pytest.approx(
            own[2][f"{policy}_efficiency"] / 2, rel=1e-12)

