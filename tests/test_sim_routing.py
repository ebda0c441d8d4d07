"""MAVLink routing between the simulator's links (sim.mavlink.routing), as ArduPilot's
MAVLink_routing.cpp: the table alone, then two pymavlink endpoints on two links of one vehicle."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.mavlink import MavlinkVehicle, SimConfig
from sim.mavlink.routing import RouteTable
from tests.sim_support import MemClient

M = mavlink2


def test_the_table_forwards_to_where_the_target_was_seen_and_handles_what_is_addressed_to_the_vehicle():
    t = RouteTable(1, 1)
    t.learn(0, 1, 191)  # the companion on link 0
    t.learn(1, 255, 190)  # a ground station on link 1
    # a command for the companion, from the GCS: to link 0 only, not handled by the vehicle
    r = t.route(1, 3, "COMMAND_LONG", 255, 190, 1, 191)
    assert r.forward_to == (0,) and not r.local
    # the companion's answer to the GCS: to link 1
    assert t.route(0, 3, "COMMAND_ACK", 1, 191, 255, 190).forward_to == (1,)
    # for the autopilot itself: handled, forwarded nowhere
    r = t.route(1, 3, "COMMAND_LONG", 255, 190, 1, 1)
    assert r.forward_to == () and r.local
    # broadcast: every other link with a route, and handled
    r = t.route(1, 3, "COMMAND_LONG", 255, 190, 0, 0)
    assert r.forward_to == (0,) and r.local
    # the vehicle's system, a component seen nowhere: handled here (ArduPilot's !forwarded case)
    r = t.route(1, 3, "COMMAND_LONG", 255, 190, 1, 154)
    assert r.forward_to == () and r.local
    # another system, unknown: neither
    r = t.route(1, 3, "COMMAND_LONG", 255, 190, 7, 1)
    assert r.forward_to == () and not r.local
    # heartbeats: every other link (link 2 has no route yet), not back to where the sender is
    assert t.route(0, 3, "HEARTBEAT", 1, 191, None, None).forward_to == (1, 2)
    # a radio's own reports are never forwarded; our own looped back neither
    assert t.route(1, 3, "RADIO_STATUS", 51, 68, None, None).forward_to == ()
    assert t.route(1, 3, "COMMAND_ACK", 1, 1, 0, 0).forward_to == ()


def test_a_ground_station_on_one_link_reaches_the_companion_on_another_and_gets_its_answer():
    sim = MavlinkVehicle(SimConfig())
    companion = MemClient(sim, "companion", sysid=1, compid=191)
    gcs = MemClient(sim, "gcs", sysid=255, compid=190)
    companion.send(companion.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    # the companion's heartbeat reaches the GCS, unchanged
    beats = [m for m in gcs.take("HEARTBEAT") if m.get_srcComponent() == 191]
    assert len(beats) == 1 and beats[0].type == M.MAV_TYPE_ONBOARD_CONTROLLER
    gcs.send(gcs.mav.command_long_encode(1, 191, M.MAV_CMD_DO_ORBIT, 0, 20, 2, 0, 0, float("nan"), float("nan"),
                                         float("nan")))
    got = companion.take("COMMAND_LONG")
    assert len(got) == 1 and got[0].command == M.MAV_CMD_DO_ORBIT and got[0].get_srcSystem() == 255
    assert not gcs.take("COMMAND_ACK")  # the vehicle did not answer a command that was not its own
    assert sim.links[companion.link].counters.forwarded == 1
    companion.send(companion.mav.command_ack_encode(M.MAV_CMD_DO_ORBIT, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
    acks = gcs.take("COMMAND_ACK")
    assert len(acks) == 1 and acks[0].get_srcComponent() == 191 and acks[0].result == M.MAV_RESULT_ACCEPTED
    # a command for the autopilot is the autopilot's: answered by it, not forwarded
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.get_srcComponent() == 1
    assert not companion.take("COMMAND_LONG")
