"""MAVLink routing between the vehicle's links, as ArduPilot does it (pure: no I/O).

ArduPilot's ``libraries/GCS_MAVLink/MAVLink_routing.cpp`` (``MAVLink_routing::check_and_forward``):

* every message received teaches a route: its (system, component) was seen on that link
  (not for system 0, nor for the vehicle's own system and component);
* a HEARTBEAT goes to every other link, except those where its sender is known;
* RADIO and RADIO_STATUS are never forwarded;
* a message with a target goes to each other link where that target was seen (target
  component 0: any component of the target system there); a broadcast (target system 0, or a
  message without a target) goes to every other link that has a route;
* it is handled locally when it is addressed to the vehicle (its system and component, or a
  broadcast), or addressed to its system but forwarded nowhere (no route to that component).

So a ground station on one link reaches the companion on another (system = the vehicle's, component
MAV_COMP_ID_ONBOARD_COMPUTER 191) once the companion has sent anything, and its answers come back.
"""

from __future__ import annotations

from dataclasses import dataclass

_NOT_FORWARDED = frozenset({"RADIO", "RADIO_STATUS"})


@dataclass(frozen=True)
class Route:
    """Where a message goes: the links to forward it to and whether the vehicle handles it."""

    forward_to: tuple[int, ...]
    local: bool


class RouteTable:
    """The (system, component) -> links learnt from received messages, and the routing decision."""

    def __init__(self, own_system: int, own_component: int) -> None:
        self.own = (own_system, own_component)
        self.routes: dict[tuple[int, int], set[int]] = {}
        self.forwarded = 0

    def learn(self, link: int, system: int, component: int) -> None:
        if system == 0 or (system, component) == self.own:
            return
        self.routes.setdefault((system, component), set()).add(link)

    def route(self, link: int, links: int, mtype: str, system: int, component: int,
              target_system: int | None, target_component: int | None) -> Route:
        """The decision for a message received on ``link`` (of ``links`` links) from ``system`` /
        ``component``; ``target_*`` None for a message type without that field."""
        if (system, component) == self.own:
            return Route((), True)  # our own message looped back (a miswired link): ArduPilot drops it
        self.learn(link, system, component)
        if mtype in _NOT_FORWARDED:
            return Route((), True)
        if mtype == "HEARTBEAT":
            known = self.routes.get((system, component), set())
            out = tuple(i for i in range(links) if i != link and i not in known)
            self.forwarded += bool(out)
            return Route(out, True)
        ts = -1 if target_system is None else target_system
        tc = -1 if target_component is None else target_component
        broadcast_system = ts in (0, -1)
        broadcast_component = tc in (0, -1)
        match_system = broadcast_system or ts == self.own[0]
        match_component = match_system and (broadcast_component or tc == self.own[1])
        local = match_system and match_component
        if local and not broadcast_system and not broadcast_component:
            return Route((), True)
        out: set[int] = set()
        for (rs, rc), where in self.routes.items():
            if broadcast_system or (ts == rs and (broadcast_component or tc == rc or not match_system)):
                out |= {i for i in where if i != link}
        if not out and match_system:
            local = True
        self.forwarded += bool(out)
        return Route(tuple(sorted(out)), local)
