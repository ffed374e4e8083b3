"""The scheduling policy at its thresholds: a group whose idle share is exactly half, a queue
exactly as long as "long" begins, an empty campaign, and rank 0 waiting on several reports.
Every expected figure is worked out by hand from the policy as its docstrings state it."""

import pytest

from sphstudy.parallel.schedule import Planner, simulate


def test_an_end_game_group_goes_to_a_worker_only_if_it_would_idle_through_more_than_half():
    # given rank 0 taking a 4 s group (back at 1.25 × 4 = 5 s) and one worker that runs dry
    # at 4 s after its first grant, the queue short (not "long")
    # when the next group costs 2 s: the worker would idle 1 s, exactly half of it
    planner = Planner([4.0, 4.0, 2.0], workers=[1])
    grants, own = planner.decide(0.0)
    # then it is not granted (4 + 2/2 ≥ 5): rank 0 keeps it for its own next look
    assert own == 0 and grants == {1: [1]}
    # and when it costs 3 s (the worker would idle a third of it), not granted either
    assert Planner([4.0, 4.0, 3.0], workers=[1]).decide(0.0)[0] == {1: [1]}
    # but when it costs 1.5 s (the worker would idle 1 s of 1.5 s), it is granted
    assert Planner([4.0, 4.0, 1.5], workers=[1]).decide(0.0)[0] == {1: [1, 2]}


@pytest.mark.parametrize("groups, granted", [(5, [1]), (6, [1, 2]), (7, [1, 2])])
def test_a_long_queue_keeps_a_group_in_hand_beyond_rank_0s_next_look(groups, granted):
    # given equal 4 s groups and one worker: rank 0 takes one (back at 5 s), and the queue
    # is "long" while it holds at least 2 × (workers + 1) = 4 groups
    planner = Planner([4.0] * groups, workers=[1])
    # when rank 0 decides: the worker's first group is granted (it would idle from 0 s);
    # its second would start at 4 s, before 5 s, but half of it would run past 5 s
    grants, own = planner.decide(0.0)
    # then it is granted only while the queue left is long: 4 left of 6 (exactly the
    # threshold) or 5 of 7, and not with 3 left of 5
    assert own == 0 and grants == {1: granted}


def test_nothing_to_run_takes_no_time_at_full_efficiency():
    for policy in ("static", "dynamic"):
        assert simulate([], 4, policy) == {"seconds": 0.0, "efficiency": 1.0}


def test_rank_0_books_each_report_when_it_arrives_not_when_the_last_one_does():
    # given groups of 4, 3, 2.5, 2 and 2 s on 3 rank groups, 10 ms of books per group:
    # rank 0 takes the 4 s group; worker 1 gets 3 s then 2 s (ends at 5 s), worker 2 gets
    # 2.5 s then 2 s (ends at 4.5 s): each is granted while 0.5 × its cost would end before
    # rank 0's next look at 1.25 × 4 = 5 s
    costs = [4.0, 3.0, 2.5, 2.0, 2.0]
    planner = Planner(costs, workers=[1, 2])
    assert planner.decide(0.0) == ({1: [1, 4], 2: [2, 3]}, 0)
    s = 0.01
    result = simulate(costs, 3, "dynamic", serve_seconds=s)
    # then rank 0 finishes its group at 4 s (+ its books), books the two first reports,
    # waits for worker 2's last report (4.5 s), books it, waits for worker 1's (5 s) and
    # books it: the run ends at 5 s + one group's books
    assert result["seconds"] == pytest.approx(5.0 + s, rel=1e-12)
    assert result["efficiency"] == pytest.approx(sum(costs) / (3 * (5.0 + s)), rel=1e-12)
