"""Shards of a campaign (`sphstudy run --shard I/N`): whole geometry groups, balanced."""

from pathlib import Path

import pytest

from sphstudy.campaign.runner import parse_shard, plan_campaign, plan_shards, shard_cases
from sphstudy.campaign.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "campaigns" / "demo.toml"
SLURM_SPEC = ROOT / "tests" / "campaigns" / "slurm.toml"


@pytest.mark.parametrize(("text", "want"), [("0/4", (0, 4)), ("3/4", (3, 4)), ("0/1", (0, 1))])
def test_shard_is_index_over_count_from_zero(text, want):
    assert parse_shard(text) == want


@pytest.mark.parametrize("text", ["4/4", "-1/4", "1", "a/b", "0/0", "1/2/3", ""])
def test_bad_shard_is_refused_with_the_form(text):
    with pytest.raises(ValueError, match=r"--shard must be I/N with 0 <= I < N"):
        parse_shard(text)


@pytest.mark.parametrize("count", [1, 2, 3, 5, 12])
def test_shards_partition_the_campaign_into_whole_groups(count):
    # given the demo (12 geometry groups of 4 cases) split into `count` shards
    campaign = load_spec(DEMO)
    parts = [shard_cases(campaign, i, count) for i in range(count)]
    ids = [c.case_id for part in parts for c in part]
    # then every case is in exactly one shard, and a group never spans two shards
    assert sorted(ids) == sorted(c.case_id for c in campaign.cases)
    for part in parts:
        keys = {c.geometry_key for c in part}
        assert all(k not in {c.geometry_key for p in parts if p is not part for c in p}
                   for k in keys)  # fmt: skip
    # and the split is the same on every call (a rerun of a shard redoes only its cases)
    assert [[c.case_id for c in p] for p in parts] == [
        [c.case_id for c in shard_cases(campaign, i, count)] for i in range(count)]


@pytest.mark.parametrize("count", [2, 3, 4, 7])
def test_shards_are_balanced_by_the_cost_model(count):
    # given the slurm test campaign: groups of three very different costs
    campaign = load_spec(SLURM_SPEC)
    shards = plan_shards(campaign, count)
    loads = [sum(r["seconds"] for r in s) for s in shards]
    largest = max(r["seconds"] for r in plan_campaign(campaign, 2**40))
    # then no shard exceeds the lightest by more than one group (the LPT guarantee)
    assert max(loads) - min(loads) <= largest * (1 + 1e-12)
    # and LPT is within 4/3 of the perfect balance (Graham 1969), a bound that can fail
    assert max(loads) <= 4 / 3 * max(sum(loads) / count, largest)


def test_more_shards_than_geometry_groups_is_refused():
    with pytest.raises(ValueError, match="has 12 geometry groups .* 1 to 12 shards; got 13"):
        plan_shards(load_spec(DEMO), 13)
