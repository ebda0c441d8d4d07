"""The pymavlink backend's request logic against the simulator's sans-I/O endpoint over a
seeded lossy pipe (no socket: an in-memory transport carries the bytes both ways)."""

from __future__ import annotations

import asyncio

import pytest

from companion.mavlink.backends import PymavlinkBackend
from companion.mavlink.link import Transport
from sim.mavlink import MavlinkVehicle, SimConfig
from sim.mavlink.faults import FaultSpec, FaultyPipe

NAMES = ["ANGLE_MAX", "MOT_THST_HOVER", "GUID_OPTIONS", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN",
         "FENCE_ENABLE", "FENCE_RADIUS", "FENCE_ALT_MAX", "ATC_ANGLE_BOOST", "NOT_A_PARAMETER"]


class LossyVehicleTransport(Transport):
    """The companion's transport: what it sends goes through a lossy pipe to the simulator's
    endpoint, whose answers come back through another (both seeded; time is the vehicle's)."""

    def __init__(self, loss_pct: float, seed: int) -> None:
        super().__init__()
        self.vehicle = MavlinkVehicle(SimConfig())
        self.link = self.vehicle.add_link("test", datagram=True)
        self.up = FaultyPipe(FaultSpec(loss_pct=loss_pct), seed)
        self.down = FaultyPipe(FaultSpec(loss_pct=loss_pct), seed + 1)
        self.sent = 0

    def send(self, data: bytes) -> bool:
        self.sent += 1
        t = self.vehicle.vehicle.time_s
        self.up.push(data, t)
        for packet in self.up.pop_due(t):
            self.vehicle.receive(self.link, packet)
        self.answer()
        return True

    def answer(self) -> None:
        t = self.vehicle.vehicle.time_s
        for chunk in self.vehicle.data_to_send(self.link):
            self.down.push(chunk, t)
        for chunk in self.down.pop_due(t):
            self._received(chunk)

    def close(self) -> None:
        self.closed = True


async def _read(loss_pct: float, seed: int):
    backend = PymavlinkBackend(command_timeout_s=0.05)
    backend.transport = transport = LossyVehicleTransport(loss_pct, seed)
    backend._reader = asyncio.create_task(backend._read())
    while backend.session.target_system is None:  # the autopilot's heartbeat names its system
        transport.vehicle.send_heartbeats()
        transport.answer()
        await asyncio.sleep(0.01)
    transport.sent = 0
    try:
        return await backend.read_params(NAMES), transport.sent
    finally:
        await backend.close()


@pytest.mark.parametrize("seed", range(5))
def test_parameters_are_read_over_a_link_losing_half_the_packets_each_way(seed):
    """50 % loss each way (a quarter of the requests answered): every parameter the autopilot has
    is read, in rounds; the one it does not have is given up once rounds stop bringing answers."""
    values, sent = asyncio.run(_read(50.0, seed))
    assert all(values[n] is not None for n in NAMES[:-1]), values
    assert values["NOT_A_PARAMETER"] is None
    assert sent <= 25 * len(NAMES)


def test_a_clean_link_reads_in_one_round_and_gives_up_on_a_missing_name_after_three():
    values, sent = asyncio.run(_read(0.0, 0))
    assert values["ANGLE_MAX"] == pytest.approx(3000.0) and values["NOT_A_PARAMETER"] is None
    assert sent == len(NAMES) + 2  # every name once, the missing one three times in all


async def _streams_after_params(loss_pct: float, seed: int) -> tuple[dict, bool]:
    backend = PymavlinkBackend(command_timeout_s=0.05)
    backend.transport = transport = LossyVehicleTransport(loss_pct, seed)
    backend._reader = asyncio.create_task(backend._read())
    while backend.session.target_system is None:
        transport.vehicle.send_heartbeats()
        transport.answer()
        await asyncio.sleep(0.01)
    try:
        return await backend.read_params(NAMES), await backend.request_streams(50.0)
    finally:
        await backend.close()


@pytest.mark.parametrize("seed", range(5))
def test_every_stream_rate_is_set_over_a_link_losing_a_third_of_the_packets_each_way(seed):
    """Once a request has needed a resend, commands are tried LOSSY_COMMAND_TRIES times: every
    SET_MESSAGE_INTERVAL of the preflight is acknowledged over a link losing 35 % each way (the
    heartbeat's among them: at the default 1 Hz a lossy link soon goes 3 s without one).  With
    three tries 8 of 10 seeds left one unacknowledged."""
    values, accepted = asyncio.run(_streams_after_params(35.0, seed))
    assert accepted and values["ANGLE_MAX"] is not None
