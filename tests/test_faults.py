"""The simulator's link faults (sim/mavlink/faults.py): each fault does what it says, seeded and in
the vehicle's time, and the simulator's MAVLink endpoint drops and counts what corruption breaks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sim.mavlink import MavlinkVehicle, SimConfig
from sim.mavlink.faults import QUEUE_LIMIT_S, REORDER_HOLD_S, FaultSpec, FaultyPipe, LinkFaults, parse_fault


def packets(count: int, size: int = 40) -> list[bytes]:
    return [bytes([k % 256]) * size for k in range(count)]


def run(spec: FaultSpec, sent: list[bytes], period_s: float = 0.02, seed: int = 1, tail_s: float = 3.0):
    """Push one packet every period and pop what is due at each step: (arrivals as (time, packet))."""
    pipe = FaultyPipe(spec, seed)
    out = []
    steps = len(sent) + int(tail_s / period_s)
    for k in range(steps):
        now = k * period_s
        if k < len(sent):
            pipe.push(sent[k], now)
        out += [(now, p) for p in pipe.pop_due(now)]
    return out, pipe.counters


def test_no_fault_passes_everything_at_once_in_order():
    sent = packets(100)
    out, c = run(FaultSpec(), sent)
    assert [p for _, p in out] == sent and [t for t, _ in out] == [0.02 * k for k in range(100)]
    assert c.packets == 100 and c.lost == c.blacked_out == c.corrupted == 0


def test_the_same_seed_gives_the_same_faults_and_another_seed_others():
    spec = FaultSpec(loss_pct=20, jitter_ms=30, duplicate_pct=5, reorder_pct=5, corrupt_per_byte=1e-3)
    a, b, c = (run(spec, packets(500), seed=s)[0] for s in (7, 7, 8))
    assert a == b and a != c


def test_loss_drops_that_share_of_the_packets():
    out, c = run(FaultSpec(loss_pct=20), packets(10_000), tail_s=0.0)
    # binomial(10000, 0.2): sd 40
    assert abs(c.lost - 2000) < 160 and len(out) == 10_000 - c.lost


def test_latency_and_jitter_delay_in_the_vehicles_time_and_keep_the_order():
    sent = packets(200)
    out, _ = run(FaultSpec(latency_ms=200, jitter_ms=50), sent, period_s=0.001)
    assert [p for _, p in out] == sent  # jitter alone does not reorder
    pipe = FaultyPipe(FaultSpec(latency_ms=200, jitter_ms=50), 3)
    delays = []
    for k in range(200):
        pipe.push(b"x", 0.1 * k)
        for t10 in range(1, 40):
            if pipe.pop_due(0.1 * k + 0.01 * t10):
                delays.append(0.01 * t10)
                break
    assert len(delays) == 200 and min(delays) >= 0.2 - 1e-9 and max(delays) <= 0.25 + 0.01 + 1e-9
    assert max(delays) - min(delays) >= 0.03  # the jitter is there


def test_reordering_holds_packets_back_behind_the_next():
    sent = packets(2000)
    out, c = run(FaultSpec(reorder_pct=10), sent, period_s=0.01)
    order = [p[0] for _, p in out]
    swaps = sum(1 for x, y in zip(order, order[1:]) if (y - x) % 256 > 128)
    assert abs(c.reordered - 200) < 60 and swaps >= 0.8 * c.reordered
    assert sorted(out, key=lambda tp: tp[0]) == out and len(out) == 2000
    assert REORDER_HOLD_S > 0.01


def test_duplication_delivers_twice():
    out, c = run(FaultSpec(duplicate_pct=10), packets(2000))
    assert abs(c.duplicated - 200) < 60 and len(out) == 2000 + c.duplicated


def test_blackouts_once_and_periodic():
    once = FaultSpec(blackout_s=1.0, blackout_at_s=2.0)
    assert [once.blacked_out(t) for t in (1.99, 2.0, 2.99, 3.0)] == [False, True, True, False]
    periodic = FaultSpec(blackout_s=0.3, blackout_at_s=1.0, blackout_every_s=2.0)
    assert [periodic.blacked_out(t) for t in (0.5, 1.1, 1.4, 3.1, 3.2999, 3.31, 5.0)] == [False, True, False, True, True, False, True]
    out, c = run(once, packets(250), period_s=0.02)  # 5 s of packets: 50 fall in the second
    assert c.blacked_out == 50 and not any(2.0 <= t < 3.0 for t, _ in out)


def test_corruption_breaks_packets_at_its_rate_and_the_endpoint_drops_and_counts_them():
    rate = 1e-3
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
    out, c = run(FaultSpec(corrupt_per_byte=rate), [frame] * 5000, tail_s=0.0)
    expected = 5000 * (1 - (1 - rate) ** len(frame))
    assert abs(c.corrupted - expected) < 4 * math.sqrt(expected)
    broken = [p for _, p in out if p != frame]
    assert len(broken) == c.corrupted and all(len(p) == len(frame) for p in broken)
    sim = MavlinkVehicle(SimConfig())
    link = sim.add_link("faulty", datagram=True)
    for p in broken:
        sim.receive(link, p)
    counters = sim.links[link].counters
    # a flipped byte fails the CRC, or breaks the framing (a flipped length or start byte)
    assert counters.bad_crc + counters.junk_bytes // len(frame) + counters.truncated >= 0.9 * len(broken)
    assert sim.links[link].messages_received <= 0.05 * len(broken)


def test_a_57600_baud_radio_carries_50_hz_telemetry_late_and_loses_what_overflows():
    # 5,760 bytes/s: 50 Hz of 60-byte packets (3,000 bytes/s) fit, 200 Hz (12,000 bytes/s) do not
    fits, c = run(FaultSpec(bandwidth_bytes_s=5760), packets(500, 60), period_s=0.02)
    assert c.overflowed == 0 and len(fits) == 500
    assert max(t - 0.02 * k for k, (t, _) in enumerate(fits)) <= 0.02 + 60 / 5760 + 1e-9
    over, c = run(FaultSpec(bandwidth_bytes_s=5760), packets(2000, 60), period_s=0.005)
    carried = len(over) * 60 / (2000 * 0.005 + 3.0)
    assert c.overflowed > 0 and carried <= 5760 * 1.01
    # what gets through waited at most the queue limit (plus its own time on the line)
    assert len(over) == 2000 - c.overflowed and QUEUE_LIMIT_S < 2.0


def test_fault_specs_parse_as_written_on_the_command_line():
    faults = parse_fault("loss=20,latency=200,jitter=50", {})
    assert faults[None].incoming == faults[None].outgoing == FaultSpec(loss_pct=20, latency_ms=200, jitter_ms=50)
    faults = parse_fault("0:out:bandwidth=5760", faults)
    assert faults[0].outgoing == FaultSpec(bandwidth_bytes_s=5760) and not faults[0].incoming.active
    faults = parse_fault("1:in:blackout=1@10/20,corrupt=1e-4,dup=1,reorder=2", faults)
    assert faults[1].incoming == FaultSpec(blackout_s=1, blackout_at_s=10, blackout_every_s=20, corrupt_per_byte=1e-4,
                                           duplicate_pct=1, reorder_pct=2)
    incoming, outgoing = faults[1].pipes(0)
    assert incoming is not None and outgoing is None


@pytest.mark.parametrize("text, message", [
    ("loss", "expected key=value"),
    ("lose=5", "unknown key 'lose'"),
    ("loss=120", "loss_pct must be in [0, 100]"),
    ("latency=-5", "latency_ms must be a finite number >= 0"),
    ("blackout=5@0/3", "blackout_every_s must be longer than blackout_s"),
    ("bandwidth=0", "bandwidth_bytes_s must be > 0"),
    ("loss=x", "could not convert"),
])
def test_bad_fault_specs_say_what_is_wrong(text, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_fault(text, {})


def test_link_faults_seed_each_direction_apart():
    both = LinkFaults(FaultSpec(loss_pct=50), FaultSpec(loss_pct=50))
    incoming, outgoing = both.pipes(4)
    for k in range(200):
        incoming.push(bytes([k]), 0.0)
        outgoing.push(bytes([k]), 0.0)
    assert incoming.pop_due(0.0) != outgoing.pop_due(0.0)
    assert np.isclose(incoming.counters.lost, 100, atol=30)
