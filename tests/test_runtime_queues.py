"""Bounded, visible queues (issue 15, part 5), with a real talker process: a slow subscriber
keeps only its newest messages and counts what it dropped, where `egoseek node list --json` and
`topic info` show it, while a fast subscriber of the same topic misses nothing."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest
from test_runtime_faults import TALKER

from egoseek.messages import String
from egoseek.runtime.queues import QueueError, QueuePolicy, SubscriptionQueue

KEEP = 3


def number(msg: String) -> int:
    return int(msg.data.split()[-1])


def test_a_slow_subscriber_keeps_the_newest_and_counts_drops_and_a_fast_one_misses_nothing(
    hub, spawn_node, make_node
):
    spawn_node(TALKER, name="talker", params={"rate": 200.0})
    fast_node, slow_node = make_node("fast"), make_node("slow")
    fast: list[int] = []
    slow: list[int] = []
    fast_node.subscribe("chatter", String, lambda m: fast.append(number(m)), queue=1000)

    def on_slow(msg: String) -> None:
        slow.append(number(msg))
        time.sleep(0.05)  # ten messages arrive meanwhile

    subscription = slow_node.subscribe("chatter", String, on_slow, queue=KEEP)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: fast_node.spin_until(stop.is_set, timeout=60))
    spinner.start()
    try:
        slow_node.spin_until(lambda: len(slow) >= 20, timeout=60)
    finally:
        stop.set()
        spinner.join()
    stats = subscription.stats()
    assert stats["dropped"] > 0 and stats["peak_queued"] <= KEEP, stats
    assert any(b - a > 1 for a, b in zip(slow, slow[1:], strict=False)), slow  # skipped ahead
    heard = fast[fast.index(slow[0]) :]
    assert heard == list(range(heard[0], heard[0] + len(heard))), "the fast one lost messages"

    graph = hub.wait_for(lambda g: _dropped(g, "slow") > 0)
    assert _dropped(graph, "fast") == 0
    out = subprocess.run(
        [sys.executable, "-m", "egoseek", "node", "list", "--json"],
        env=hub.env, capture_output=True, text=True, timeout=60, check=True,
    ).stdout  # fmt: skip
    slow_entry = next(n for n in json.loads(out)["nodes"] if n["name"] == "slow")
    assert slow_entry["subscriptions"][0]["queue"]["keep_last"] == KEEP
    info = subprocess.run(
        [sys.executable, "-m", "egoseek", "topic", "info", "chatter"],
        env=hub.env, capture_output=True, text=True, timeout=60, check=True,
    ).stdout  # fmt: skip
    assert "slow" in info and "keep_last 3" in info and "dropped" in info, info


def _dropped(graph: dict, name: str) -> int:
    node = next(n for n in graph["nodes"] if n["name"] == name)
    return sum(q["dropped"] for q in node["subscriptions"])


def test_a_queue_is_bounded_in_bytes_and_keeps_the_newest_message():
    queue = SubscriptionQueue(QueuePolicy(keep_last=100, max_bytes=1000))
    for i in range(10):
        queue.push(i, 0.0, ((i,), None), 400)
    assert len(queue.items) == 2 and queue.bytes == 800 and queue.dropped_overflow == 8
    queue.push(10, 0.0, ((10,), None), 5000)  # bigger than the bound: kept alone
    assert [item[0] for item in queue.items] == [10]


@pytest.mark.parametrize(
    "policy, text",
    [(0, "keep_last must be an integer >= 1"), ("newest", "is not a policy"),
     ({"keep_last": 5, "depth": 2}, "unknown key"), ({"max_bytes": "lots"}, "a size such as")],
)  # fmt: skip
def test_a_bad_queue_policy_is_one_line_naming_the_fix(policy, text):
    with pytest.raises(QueueError, match=text) as error:
        QueuePolicy.parse(policy)
    assert "\n" not in str(error.value)


def test_queue_policies_parse():
    assert QueuePolicy.parse("latest").keep_last == 1
    assert QueuePolicy.parse({"keep_last": 4, "max_bytes": "8MiB"}).max_bytes == 8 * 2**20
