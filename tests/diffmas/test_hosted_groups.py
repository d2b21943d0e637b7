"""Which robots' agents each agent process hosts (``--agents-per-process``)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from diffmas.runs.nodes import host_name, hosted_groups


@given(st.permutations(range(23)), st.integers(1, 30))
def test_groups_keep_the_order_and_cover_every_robot_once(order, k):
    groups = hosted_groups(order, k)
    assert [i for g in groups for i in g] == list(order)
    assert all(len(g) == k for g in groups[:-1]) and 1 <= len(groups[-1]) <= k
    assert len(groups) == -(-len(order) // k)


def test_one_per_process_is_a_process_per_robot():
    assert hosted_groups([2, 0, 1], 1) == [[2], [0], [1]]
    with pytest.raises(ValueError, match="0"):
        hosted_groups([0, 1], 0)


def test_a_host_is_named_by_its_robots():
    assert host_name([3]) == "agent-3"
    assert host_name([7, 2, 9]) == "agent-7+2"  # robot 7 and two more
    assert len("dm-" + host_name(list(range(384, 400)))) <= 15  # the kernel keeps 15 bytes of a name
