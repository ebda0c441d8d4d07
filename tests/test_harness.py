"""The end-to-end harness's ports: never one the kernel may hand to another socket meanwhile."""

from __future__ import annotations

import socket

from tests.harness import _ephemeral_range, free_port


def test_free_ports_lie_below_the_ephemeral_range_are_distinct_and_bindable():
    low, _ = _ephemeral_range()
    ports = [free_port() for _ in range(50)]
    assert len(set(ports)) == 50
    assert all(1024 <= p < low for p in ports)
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", ports[-1]))


def test_a_port_in_use_is_skipped():
    taken = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", taken + 1))
        nxt = free_port()
    assert nxt != taken + 1 and nxt > taken
