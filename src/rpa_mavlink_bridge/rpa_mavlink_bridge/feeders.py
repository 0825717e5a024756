"""Who may feed the bridge: the pose topic's publishers, judged from the ROS graph (no rclpy here).

rclpy (Jazzy) hands a subscription callback the message info of each message: its
source and reception timestamps and sequence numbers, but not the publisher's GID.
So a pose cannot be traced to its publisher one by one. The graph can: it names each
publisher endpoint on the topic, with its node and GID. The rule is therefore about
the topic as a whole. With ``pose_publisher_node`` set, a pose is forwarded only
while the topic has exactly one publisher, and that publisher belongs to that node.
While any other publisher is in the graph, every pose is refused, because none can be
told apart. With it empty, poses from anyone are forwarded. In both cases a second
publisher is an error in the diagnostics.

With a node set, each pose costs one publisher count (about 20 us). The full look-up
(node names and GIDs, about 0.2 ms) runs when that count changes, and at every poll.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Publisher:
    node: str  # fully qualified: /namespace/name
    gid: str   # the endpoint's GID, hex


def fully_qualified(name: str, namespace: str) -> str:
    """``name`` resolved as ROS resolves a relative name: against ``namespace``, unless it starts with '/'."""
    if not name or name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def gid_hex(gid: Sequence[int]) -> str:
    return bytes(gid).hex()


class PublisherGate:
    """Judges the pose topic's publishers against the one node allowed to publish it ("" = any)."""

    def __init__(self, topic: str, allowed_node: str, list_publishers: Callable[[], list[Publisher]],
                 count_publishers: Callable[[], int]) -> None:
        self.topic = topic
        self.allowed_node = allowed_node
        self._list = list_publishers
        self._count = count_publishers
        self._seen_count = -1
        self.publishers: list[Publisher] = []
        self.problem = ""  # why the publishers are wrong, for the diagnostics; "" when they are right

    def refresh(self) -> None:
        """Look the publishers up in the graph and judge them."""
        pubs = self._list()
        self._seen_count = len(pubs)
        self.publishers = pubs
        self.problem = self._judge(pubs)

    def admits(self) -> bool:
        """May the pose that just arrived be forwarded? (refreshes first if the publisher count moved)"""
        if not self.allowed_node:
            return True  # any publisher: nothing to look up per pose (the poll still reports a second one)
        if self._count() != self._seen_count:
            self.refresh()
        return not self.problem and len(self.publishers) == 1

    def refusal(self) -> str:
        """Why :meth:`admits` said no."""
        return self.problem or f"no publisher on {self.topic} in the graph yet (expected {self.allowed_node})"

    def _judge(self, pubs: list[Publisher]) -> str:
        if len(pubs) > 1:
            return f"{len(pubs)} publishers on {self.topic}: {self.describe(pubs)}" + (
                f"; poses refused until only {self.allowed_node} publishes" if self.allowed_node else "")
        if not self.allowed_node:
            return ""
        if not pubs:
            return ""  # nobody publishes: not an intruder (the pose flow check reports the silence)
        if pubs[0].node != self.allowed_node:
            return f"{self.topic} is published by {pubs[0].node}, not {self.allowed_node}; poses refused"
        return ""

    def describe(self, pubs: list[Publisher] | None = None) -> str:
        pubs = self.publishers if pubs is None else pubs
        return ", ".join(f"{p.node} (gid {p.gid})" for p in pubs) or "none"
