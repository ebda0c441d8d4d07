"""The autopilot's fence (MAV_MISSION_TYPE_FENCE) as a mission's obstacles and fence, and back.

* :func:`zones_of_items`: fence items (MAV_CMD_NAV_FENCE_*) to :class:`~companion.mission.zones.Zone`\\ s:
  circles (5003/5004, param1 the radius), polygons (consecutive 5001/5002 vertices, param1 their
  count); the return point (5000) is ignored, noted.
* :func:`mission_with_fence`: a mission whose obstacles and fence are the fence's zones,
  converted by :func:`companion.mission.zones.zones_to_mission` (the .plan reader's conversion)
  through home (the mission's, else the vehicle's HOME_POSITION); :class:`FenceProblem` lists
  what cannot be flown.
* :func:`items_of_mission`: the mission's obstacles as exclusion circles and its fence as the
  inclusion circle about home, for ``companion fence upload``.
* :func:`download` / :func:`upload`: the transfers over a backend that has ``mission_transfer``
  (the pymavlink backend; MAVSDK's geofence plugin can upload but not download: refused,
  :data:`MAVSDK_NO_FENCE`).
"""

from __future__ import annotations

import dataclasses
import logging

from companion.core.frames import GeodeticPoint
from companion.mavlink import mission_protocol as mp
from companion.mission.model import Mission
from companion.mission.placement import _enu_of_geodetic
from companion.mission.qgc_plan import _lat_lon
from companion.mission.zones import Zone, zones_to_mission

log = logging.getLogger(__name__)

CMD_RETURN_POINT, CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION = 5000, 5001, 5002
CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION = 5003, 5004
FENCE_SOURCE = "autopilot fence"
MAVSDK_NO_FENCE = ("MAVSDK's geofence plugin uploads a fence but cannot download one (it has no download), so it "
                   "cannot read the autopilot's fence: use --backend pymavlink for --obstacles-from-fence and "
                   "companion fence")


class FenceProblem(ValueError):
    """The fence cannot be flown as this mission's obstacles and fence: ``problems`` say why."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = problems


def zones_of_items(items: list[mp.Item]) -> tuple[list[Zone], list[str], list[str]]:
    """The zones of a fence's items, the problems (malformed polygons, unknown commands) and notes."""
    zones, problems, notes = [], [], []
    i = 0
    while i < len(items):
        it = items[i]
        at = (it.x / 1e7, it.y / 1e7)
        if it.command in (CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION):
            zones.append(Zone(it.command == CMD_CIRCLE_INCLUSION, (at,), float(it.param1), f"fence item {i}"))
            i += 1
        elif it.command in (CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION):
            n = int(it.param1)
            group = items[i:i + n]
            if n < 3 or len(group) != n or any(g.command != it.command or int(g.param1) != n for g in group):
                problems.append(f"fence item {i}: a polygon of {n} vertices is not {n} consecutive vertices")
                break
            zones.append(Zone(it.command == CMD_POLY_INCLUSION, tuple((g.x / 1e7, g.y / 1e7) for g in group), None,
                              f"fence items {i}-{i + n - 1}"))
            i += n
        elif it.command == CMD_RETURN_POINT:
            notes.append(f"{FENCE_SOURCE}: fence item {i}: the breach return point is ignored")
            i += 1
        else:
            problems.append(f"fence item {i}: command {it.command} is not a fence command")
            i += 1
    return zones, problems, notes


def mission_with_fence(mission: Mission, items: list[mp.Item], home: GeodeticPoint) -> tuple[Mission, list[str]]:
    """``mission`` with the fence's exclusion zones as its obstacles and its inclusion zones as its
    fence radius (kept when the fence has none), and the notes; raises :class:`FenceProblem`."""
    zones, problems, notes = zones_of_items(items)

    def enu(zone: Zone, i: int, lat: float, lon: float) -> tuple[float, float]:
        return _enu_of_geodetic(GeodeticPoint(lat, lon, home.alt_m), home)

    contents = zones_to_mission(zones, enu, lambda zone, message: problems.append(f"{zone.where}: {message}"),
                                FENCE_SOURCE)
    if problems:
        raise FenceProblem(problems)
    notes += contents.notes
    limits = mission.limits
    if contents.fence is not None:
        limits = dataclasses.replace(limits, fence=dataclasses.replace(limits.fence, radius_m=contents.fence[0]))
    else:
        notes.append(f"{FENCE_SOURCE}: no inclusion zone: the mission's fence ({limits.fence.radius_m:g} m) is kept")
    obstacles = tuple(o for o, _ in contents.obstacles)
    changed = dataclasses.replace(mission, obstacles=obstacles, limits=limits)
    problems = path_problems(changed)
    if problems:
        raise FenceProblem(problems)
    return changed, notes


def path_problems(mission: Mission) -> list[str]:
    """What the loader's whole-mission checks would refuse in a mission whose obstacles and fence
    came from the autopilot: the path or the start outside the fence, every point of the path
    inside an exclusion zone (empty: it can be flown)."""
    import math

    import numpy as np

    from companion.mission.checks import _covering, _inside_discs
    from companion.mission.layout import _path_samples_enu_m

    out = []
    fence_m = mission.limits.fence.radius_m
    if math.hypot(*mission.start_enu_m) > fence_m:
        out.append(f"the mission's start is {math.hypot(*mission.start_enu_m):.1f} m from home, outside the fence "
                   f"({fence_m:.2f} m)")
    samples = _path_samples_enu_m(mission)
    if samples is not None and len(samples):
        reach = float(np.max(np.hypot(samples[:, 0], samples[:, 1])))
        if reach > fence_m:
            out.append(f"the mission's path reaches {reach:.1f} m from home, outside the fence ({fence_m:.2f} m)")
        if mission.obstacles:
            centres = np.array([o.centre_enu_m for o in mission.obstacles], dtype=float)
            radii = np.array([o.radius_m for o in mission.obstacles], dtype=float)
            if _covering(_inside_discs(samples, centres, radii)) is not None:  # the loader's test
                out.append("every point of the mission's path lies inside the fence's exclusion zones")
    return out


def items_of_mission(mission: Mission, home: GeodeticPoint) -> list[mp.Item]:
    """The mission's obstacles as exclusion circles, its fence as the inclusion circle about home."""

    def circle(command: int, lat_lon: list[float], radius_m: float) -> mp.Item:
        return mp.Item(command, param1=float(radius_m), x=int(round(lat_lon[0] * 1e7)), y=int(round(lat_lon[1] * 1e7)))

    items = [circle(CMD_CIRCLE_EXCLUSION, _lat_lon(o.centre_enu_m, home), o.radius_m) for o in mission.obstacles]
    items.append(circle(CMD_CIRCLE_INCLUSION, [home.lat_deg, home.lon_deg], mission.limits.fence.radius_m))
    return items


def describe(items: list[mp.Item]) -> str:
    zones, _, _ = zones_of_items(items)
    circles = sum(z.is_circle and not z.inclusion for z in zones)
    polygons = sum(not z.is_circle for z in zones)
    inclusion = sum(z.is_circle and z.inclusion for z in zones)
    return f"{circles} exclusion circle(s), {polygons} polygon(s), {inclusion} inclusion circle(s)"


async def download(backend) -> list[mp.Item]:
    """The autopilot's fence items; raises RuntimeError (what went wrong) when the download fails."""
    transfer = getattr(backend, "mission_transfer", None)
    if transfer is None:
        raise RuntimeError(MAVSDK_NO_FENCE)
    t = await transfer(mp.Download())
    if not t.done:
        raise RuntimeError(f"fence download failed: {t.error}")
    return list(t.items)


async def upload(backend, items: list[mp.Item]) -> list[mp.Item]:
    """Write ``items`` as the autopilot's fence and read it back; returns what was read back.
    Raises RuntimeError when the upload fails or the fence read back differs."""
    transfer = getattr(backend, "mission_transfer", None)
    if transfer is None:
        raise RuntimeError(MAVSDK_NO_FENCE)
    t = await transfer(mp.Upload(items=list(items)))
    if not t.done and not t.unacknowledged:
        raise RuntimeError(f"fence upload failed: {t.error}")
    back = await download(backend)
    if len(back) != len(items) or not all(a.same(b) for a, b in zip(items, back)):
        raise RuntimeError(f"the fence read back differs from what was written ({len(back)} items read back, "
                           f"{len(items)} written)")
    return back


# --- the `companion fence` commands' link (the edge: sockets and clocks) ------------------------------


async def connected(url: str, timeout_s: float, signing_key: bytes | None = None, want_home: bool = False):
    """A pymavlink backend on ``url`` once the autopilot's heartbeat arrived, and the vehicle's home
    (a GeodeticPoint from HOME_POSITION, asked for when ``want_home``; None otherwise).  Raises
    RuntimeError naming what did not come within ``timeout_s``."""
    import asyncio
    import time

    from companion.mavlink.backends import PymavlinkBackend
    from companion.mavlink.session import Heartbeat, HomePosition

    backend = PymavlinkBackend(signing_key=signing_key)
    await backend.open(url)
    deadline = time.monotonic() + timeout_s
    heartbeat, home, asked = False, None, 0.0
    try:
        while not heartbeat or (want_home and home is None):
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"no autopilot heartbeat on {url} within {timeout_s:g} s" if not heartbeat
                                   else f"no HOME_POSITION from the autopilot within {timeout_s:g} s")
            if heartbeat and want_home and time.monotonic() >= asked:
                asked = time.monotonic() + 2.0
                await backend.request_home()
            try:
                event = await asyncio.wait_for(backend.next_event(), min(left, 0.5))
            except asyncio.TimeoutError:
                continue
            if event is None:
                raise RuntimeError(f"the link {url} closed")
            heartbeat = heartbeat or isinstance(event, Heartbeat)
            if isinstance(event, HomePosition):
                home = GeodeticPoint(event.lat_deg, event.lon_deg, event.alt_m)
    except BaseException:
        await backend.close()
        raise
    return backend, home


def plan_of_items(items: list[mp.Item], home: GeodeticPoint | None) -> dict:
    """A QGroundControl plan holding the fence's zones as they are (circles and polygons, latitude/longitude)."""
    from companion.mission.qgc_plan import plan_of_zones

    zones, problems, _ = zones_of_items(items)
    if problems:
        raise FenceProblem(problems)
    return plan_of_zones(zones, home)
