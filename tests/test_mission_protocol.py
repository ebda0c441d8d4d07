"""The mission protocol's client (companion.mavlink.mission_protocol): the state machine alone
(lost, duplicated and out-of-turn messages, NACKs, timeouts), then the companion's session and the
simulator wired together in memory with real MAVLink bytes in both personalities (fence uploaded,
downloaded, read back; a download refused while another system uploads), and the fence as a
mission's obstacles and fence (companion.app.fence)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.app import fence
from companion.core.field import Obstacle
from companion.core.frames import GeodeticPoint, geodetic_from_ned
from companion.mavlink import mission_protocol as mp
from companion.mavlink.session import MavlinkSession
from companion.mission import load_mission
from flowpilot.statemachine import IllegalTransition
from sim.autopilot.personality import PX4
from sim.mavlink import MavlinkVehicle, SimConfig
from sim_support import MemClient, run_frames

FENCE = M.MAV_MISSION_TYPE_FENCE
HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)  # the simulator's default home


def _circle(east_m, north_m, radius_m, inclusion=False):
    p = geodetic_from_ned((north_m, east_m, 0.0), HOME)
    return mp.Item(fence.CMD_CIRCLE_INCLUSION if inclusion else fence.CMD_CIRCLE_EXCLUSION, param1=radius_m,
                   x=int(round(p.lat_deg * 1e7)), y=int(round(p.lon_deg * 1e7)))


ITEMS = [_circle(0, 0, 120, inclusion=True), _circle(20, 5, 4), _circle(-10, 30, 2.5)]


# --- the state machine alone -----------------------------------------------------------------------------


def test_download_asks_again_after_a_loss_ignores_duplicates_and_acks_at_the_end():
    d = mp.Download()
    assert d.start(0.0) == [mp.RequestList(FENCE)]
    assert d.tick(1.0) == []  # not late yet
    assert d.tick(1.6) == [mp.RequestList(FENCE)]  # the list request or its answer was lost
    assert d.receive(mp.MissionCountIn(2, FENCE), 1.7) == [mp.RequestItem(0, FENCE)]
    assert d.receive(mp.MissionCountIn(2, FENCE), 1.8) == []  # the answer to the first list, late
    assert d.receive(mp.MissionItemIn(1, ITEMS[1], FENCE), 1.9) == []  # out of turn
    assert d.receive(mp.MissionItemIn(0, ITEMS[0], FENCE), 2.0) == [mp.RequestItem(1, FENCE)]
    assert d.receive(mp.MissionItemIn(0, ITEMS[0], FENCE), 2.1) == []  # duplicated
    assert d.receive(mp.MissionItemIn(1, ITEMS[1], M.MAV_MISSION_TYPE_RALLY), 2.2) == []  # another type's
    assert d.tick(3.6) == [mp.RequestItem(1, FENCE)]
    assert d.receive(mp.MissionItemIn(1, ITEMS[1], FENCE), 3.7) == [mp.Ack(mp.ACCEPTED, FENCE)]
    assert d.done and d.items == ITEMS[:2] and d.resent == 2 and d.duplicates == 3


def test_download_gives_up_after_every_try_and_fails_on_a_nack():
    d = mp.Download(timeout_s=1.0, tries=3)
    d.start(0.0)
    sent = [d.tick(t) for t in (1.0, 2.0, 3.0)]
    assert sent == [[mp.RequestList(FENCE)], [mp.RequestList(FENCE)], []]
    assert d.state is mp.State.FAILED and "after 3 tries" in d.error
    d = mp.Download()
    d.start(0.0)
    assert d.receive(mp.MissionAckIn(M.MAV_MISSION_DENIED, FENCE), 0.1) == []
    assert d.state is mp.State.FAILED and "MAV_MISSION_DENIED" in d.error
    assert mp.Download().start(0.0) and mp.Download().receive(mp.MissionCountIn(0, FENCE), 0.0) == []  # not started


def test_an_empty_fence_downloads_as_no_items():
    d = mp.Download()
    d.start(0.0)
    assert d.receive(mp.MissionCountIn(0, FENCE), 0.1) == [mp.Ack(mp.ACCEPTED, FENCE)]
    assert d.done and d.items == []


def test_upload_answers_every_request_and_ends_on_the_autopilots_ack():
    u = mp.Upload(items=ITEMS)
    assert u.start(0.0) == [mp.Count(3, FENCE)]
    assert u.tick(1.6) == [mp.Count(3, FENCE)]  # no request: the count was lost
    assert u.receive(mp.MissionRequestIn(0, FENCE), 1.7) == [mp.ItemOut(0, ITEMS[0], FENCE)]
    assert u.receive(mp.MissionRequestIn(0, FENCE), 2.7) == [mp.ItemOut(0, ITEMS[0], FENCE)]  # the item was lost
    assert u.receive(mp.MissionAckIn(M.MAV_MISSION_INVALID_SEQUENCE, FENCE), 2.8) == []  # not an error
    assert u.tick(3.0) == []  # the autopilot drives the resends
    for k in (1, 2):
        assert u.receive(mp.MissionRequestIn(k, FENCE), 3.0 + k) == [mp.ItemOut(k, ITEMS[k], FENCE)]
    u.receive(mp.MissionAckIn(mp.ACCEPTED, FENCE), 6.0)
    assert u.done and u.duplicates == 2


def test_upload_refused_or_unacknowledged_says_why():
    u = mp.Upload(items=ITEMS)
    u.start(0.0)
    u.receive(mp.MissionRequestIn(0, FENCE), 0.1)
    u.receive(mp.MissionAckIn(M.MAV_MISSION_INVALID_PARAM1, FENCE), 0.2)
    assert u.state is mp.State.FAILED and "MAV_MISSION_INVALID_PARAM1" in u.error
    u = mp.Upload(items=ITEMS[:1], timeout_s=1.0, tries=2)
    u.start(0.0)
    u.receive(mp.MissionRequestIn(0, FENCE), 0.1)
    u.tick(1.2), u.tick(2.3)
    assert u.state is mp.State.FAILED and "no MISSION_ACK" in u.error
    u = mp.Upload(items=ITEMS[:1])
    u.start(0.0)
    u.receive(mp.MissionRequestIn(5, FENCE), 0.1)
    assert u.state is mp.State.FAILED and "item 5 of 1" in u.error


def test_the_table_refuses_an_illegal_move():
    d = mp.Download()
    with pytest.raises(IllegalTransition):
        d._move(mp.Event.REQUEST)


# --- the companion's session and the simulator, in memory ----------------------------------------------


class _Pair:
    """The companion's MavlinkSession on one link of a simulator, bytes both ways."""

    def __init__(self, sim: MavlinkVehicle) -> None:
        self.sim = sim
        self.link = sim.add_link("companion", datagram=True)
        self.session = MavlinkSession()
        self.events: list = []

    def pump(self) -> None:
        for chunk in self.sim.data_to_send(self.link):
            self.events.extend(self.session.receive(chunk, datagram=True))

    def run(self, transfer, drop=lambda out: False, seconds: float = 30.0):
        """Run a transfer to its end in simulated time; ``drop(out)`` loses what the companion sends."""
        run_frames(self.sim, 1.2)
        self.pump()
        t0 = self.sim.vehicle.time_s
        outs = transfer.start(0.0)
        while not transfer.finished and self.sim.vehicle.time_s - t0 < seconds:
            for out in outs:
                if not drop(out):
                    self.sim.receive(self.link, self.session.encode_mission(out))
            self.sim.step_frame()
            self.pump()
            now = self.sim.vehicle.time_s - t0
            outs = []
            for ev in self.events:
                if isinstance(ev, mp.MISSION_EVENTS):
                    outs += transfer.receive(ev, now)
            self.events.clear()
            outs += transfer.tick(now)
        for out in outs:
            self.sim.receive(self.link, self.session.encode_mission(out))
        return transfer


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_fence_uploaded_downloaded_and_read_back_over_mavlink_bytes(personality):
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0, **({"personality": PX4} if personality == "px4" else {})))
    pair = _Pair(sim)
    lost = {"n": 0}

    def lose_first_item(out):  # the first answer to item 1 is lost: the autopilot asks again
        if isinstance(out, mp.ItemOut) and out.seq == 1 and lost["n"] == 0:
            lost["n"] += 1
            return True
        return False

    up = pair.run(mp.Upload(items=ITEMS), drop=lose_first_item)
    assert up.done, up.error
    zones = sim.vehicle.fence_zones
    assert len(zones.circles) == 3 and zones.circles[1].center_n_m == pytest.approx(5.0, abs=0.01)
    down = mp.Download()
    pair.run(down, drop=lambda out: isinstance(out, mp.RequestItem) and out.seq == 2 and not down.resent)
    assert down.done and down.resent >= 1
    assert all(a.same(b) for a, b in zip(ITEMS, down.items)) and len(down.items) == 3
    assert sim.links[pair.link].counters.handler_errors == 0


def test_download_while_another_system_uploads_is_refused_denied():
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0))
    gcs = MemClient(sim, "gcs")
    pair = _Pair(sim)
    run_frames(sim, 1.2, gcs)
    gcs.send(gcs.mav.mission_count_encode(1, 1, 2, FENCE))  # the ground station starts an upload, then waits
    d = pair.run(mp.Download())
    assert d.state is mp.State.FAILED and "MAV_MISSION_DENIED" in d.error
    assert sim.links[pair.link].counters.protocol_errors == 0


# --- the fence as a mission's obstacles and fence --------------------------------------------------------


def _mission():
    return load_mission("missions/paper_obstacles.yaml")


def test_fence_items_become_the_missions_obstacles_and_fence_and_back():
    m = _mission()
    home = m.home or HOME
    items = fence.items_of_mission(m, home)
    again, notes = fence.mission_with_fence(m, items, home)
    assert len(again.obstacles) == len(m.obstacles)
    for a, b in zip(m.obstacles, again.obstacles):
        assert math.dist(a.centre_enu_m, b.centre_enu_m) < 0.02 and a.radius_m == pytest.approx(b.radius_m)
    assert again.limits.fence.radius_m == pytest.approx(m.limits.fence.radius_m)
    assert notes == []


def test_inclusion_polygon_return_point_and_refusals():
    m = _mission()
    square = [geodetic_from_ned((n, e, 0.0), HOME) for n, e in ((-80, -80), (-80, 100), (90, 100), (90, -80))]
    poly = [mp.Item(fence.CMD_POLY_INCLUSION, param1=4, x=int(p.lat_deg * 1e7), y=int(p.lon_deg * 1e7)) for p in square]
    items = poly + [mp.Item(fence.CMD_RETURN_POINT, x=int(HOME.lat_deg * 1e7), y=int(HOME.lon_deg * 1e7)), ITEMS[1]]
    got, notes = fence.mission_with_fence(m, items, HOME)
    assert got.limits.fence.radius_m == pytest.approx(80.0, abs=0.05)  # home to the nearest edge
    assert got.obstacles == (Obstacle(got.obstacles[0].centre_enu_m, 4.0, name="fence item 5"),)
    assert any("inclusion polygon of 4 vertices" in n for n in notes) and any("return point" in n for n in notes)
    away = [geodetic_from_ned((n + 300, e, 0.0), HOME) for n, e in ((-80, -80), (-80, 100), (90, 100), (90, -80))]
    far = [mp.Item(fence.CMD_POLY_INCLUSION, param1=4, x=int(p.lat_deg * 1e7), y=int(p.lon_deg * 1e7)) for p in away]
    with pytest.raises(fence.FenceProblem) as info:
        fence.mission_with_fence(m, far + [_circle(20, 0, 0.05)], HOME)
    assert info.value.problems == [
        "fence items 0-3: home lies outside this inclusion polygon: the mission's fence is a circle around home inside it",
        "fence item 4: an exclusion circle of radius 0.05 m is smaller than the smallest obstacle a mission may hold (0.1 m)",
    ]
    with pytest.raises(fence.FenceProblem, match="polygon of 4 vertices is not 4 consecutive vertices"):
        fence.mission_with_fence(m, poly[:3], HOME)


def test_a_fence_the_path_cannot_be_flown_in_is_refused():
    m = load_mission("missions/paper_circle.yaml")  # circle of centre (40, 30) m, radius 10 m: 60 m from home at most
    with pytest.raises(fence.FenceProblem, match=r"path reaches 60.0 m from home, outside the fence \(50.00 m\)"):
        fence.mission_with_fence(m, [_circle(0, 0, 50, inclusion=True)], HOME)
    with pytest.raises(fence.FenceProblem, match="every point of the mission's path lies inside the fence's exclusion"):
        fence.mission_with_fence(m, [_circle(40, 30, 12)], HOME)


def test_the_session_turns_mission_messages_into_events_and_drops_a_non_finite_item():
    sim = MavlinkVehicle(SimConfig(gps_fix_delay_s=1.0))
    pair = _Pair(sim)
    run_frames(sim, 1.2)
    pair.pump()
    ap = M.MAVLink(None, srcSystem=1, srcComponent=1)
    item = ap.mission_item_encode(1, 191, 3, M.MAV_FRAME_GLOBAL, fence.CMD_CIRCLE_EXCLUSION, 0, 1, 2.5, 0, 0, 0,
                                  19.5105, -99.129, 0, FENCE)
    bad = ap.mission_item_encode(1, 191, 4, M.MAV_FRAME_GLOBAL, fence.CMD_CIRCLE_EXCLUSION, 0, 1, 2.5, 0, 0, 0,
                                 float("nan"), -99.129, 0, FENCE)
    before = pair.session.counters.bad_packets
    events = pair.session.receive(item.pack(ap) + bad.pack(ap))
    f32_e7 = lambda v: int(round(float(np.float32(v)) * 1e7))  # noqa: E731  (MISSION_ITEM's x/y are float32)
    assert events == [mp.MissionItemIn(3, mp.Item(fence.CMD_CIRCLE_EXCLUSION, M.MAV_FRAME_GLOBAL, 2.5, 0, 0, 0,
                                                  f32_e7(19.5105), f32_e7(-99.129), 0.0), FENCE)]
    assert pair.session.counters.bad_packets == before + 1
    out = M.MAVLink(None)
    got = out.parse_buffer(pair.session.encode_mission(mp.RequestItem(2, FENCE)))[0]
    assert (got.get_type(), got.seq, got.mission_type, got.target_system) == ("MISSION_REQUEST_INT", 2, FENCE, 1)
