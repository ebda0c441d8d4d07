"""The mission as data: frozen dataclasses, validated once when built from YAML (:mod:`.build`).

:class:`Mission` holds what to fly (path, obstacles, start, altitude, heading), how (field, gains,
vehicle model, control rate), within what (:class:`Limits`, :class:`Fence`) and until when
(:class:`EndCondition`); its methods build the :class:`~companion.core.field.VelocityField` and the
:class:`~companion.core.control.ControllerConfig` for it.  Positions are local ENU metres relative to
home, altitudes metres above home, yaw and headings MAVLink's (degrees clockwise from north).
Nothing here reads files or checks values: a Mission made in code is taken as given.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from companion.core.control import (
    G_M_S2,
    ControllerConfig,
    HoldGains,
    ReferenceLimits,
    SaturationGains,
    VehicleModel,
    rate_limits_frd_rad_s,
)
from companion.core.field import Body, FieldOptions, Follow, Obstacle, Path, VelocityField, plan_senses
from companion.core.frames import GeodeticPoint, heading_enu_from_yaw_ned
from companion.mission.simulation import SimulationEnvironment


# The disturbance observer's default bandwidth: simulation against the emulated autopilot shows it
# stable up to about 5 rad/s, so 3 leaves a margin (the README has the numbers).
DEFAULT_OBSERVER_BANDWIDTH_RAD_S = 3.0
# Outside the published law's region the saturation bounds grow up to this share of the lean
# limit's tilt for the velocity loop (companion.core.control, "The basin"); 0 = the law as published.
DEFAULT_RECOVERY_TILT_SHARE = ControllerConfig.recovery_tilt_share
# The top share of the lean limit the law keeps in reserve: reaching into it pushing forward, the
# speed asked for falls (companion.core.control, "Speed in a wind"); 0 = the law as published.
DEFAULT_LEAN_RESERVE_SHARE = ControllerConfig.lean_reserve_share
# The share of g tan(angle_max) a steady turn may use: the rest is left for tracking and gusts.
TURN_LEAN_SHARE = 0.5


def turn_accel_m_s2(angle_max_deg: float) -> float:
    """The lateral acceleration a steady turn may use: TURN_LEAN_SHARE of g tan(angle_max)."""
    return TURN_LEAN_SHARE * G_M_S2 * math.tan(math.radians(angle_max_deg))


@dataclass(frozen=True)
class Fence:
    """Inclusion cylinder around home (radius, ceiling) and the circular exclusion zones a
    vehicle's fence may also hold; the mission must lie inside it."""

    radius_m: float = 150.0
    alt_max_m: float = 60.0


@dataclass(frozen=True)
class Limits:
    """Envelope respected by the controller and checked by the failsafes."""

    angle_max_deg: float = 30.0
    speed_max_m_s: float = 5.0
    min_clearance_m: float = 0.0
    telemetry_timeout_s: float = 0.5
    # the wind check at engagement: holding station takes this share of the lean limit's tilt or
    # more (companion.app.phases.check_wind): the vehicle is landed instead of following
    wind_hold_share_max: float = 1.0
    fence: Fence = field(default_factory=Fence)


@dataclass(frozen=True)
class EndCondition:
    """When the follow phase ends (laps of the path, or time, whichever is given; both: the first
    reached) and what the vehicle does then: ``hold``, ``land`` or ``return``."""

    laps: float | None = None
    time_s: float | None = 60.0
    action: str = "hold"


@dataclass(frozen=True)
class Mission:
    """A validated mission (see :mod:`companion.mission` for the YAML it is read from).

    ``source`` is the file it was loaded from; ``start_enu_m`` is (east, north) metres relative to
    home; ``altitude_m`` is above home; ``yaw_deg`` is MAVLink's (clockwise from north);
    ``gamma_per_m`` and ``speed_m_s`` are the gamma of eq. (36) and the Kv of eq. (37)."""

    name: str
    source: str
    path: Path
    obstacles: tuple[Obstacle, ...]
    start_enu_m: tuple[float, float]
    altitude_m: float
    yaw_deg: float = 90.0
    gamma_per_m: float = 0.4
    speed_m_s: float = 2.0
    field_options: FieldOptions = field(default_factory=FieldOptions.default)
    gains: SaturationGains = field(default_factory=SaturationGains)
    hold: HoldGains = field(default_factory=HoldGains)
    reference_limits: ReferenceLimits = field(default_factory=ReferenceLimits)
    observer_bandwidth_rad_s: float = DEFAULT_OBSERVER_BANDWIDTH_RAD_S
    recovery_tilt_share: float = DEFAULT_RECOVERY_TILT_SHARE
    lean_reserve_share: float = DEFAULT_LEAN_RESERVE_SHARE
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    control_rate_hz: float = 50.0
    limits: Limits = field(default_factory=Limits)
    end: EndCondition = field(default_factory=EndCondition)
    home: GeodeticPoint | None = None
    description: str = ""
    simulation: SimulationEnvironment | None = None  # the file's simulation: section (companion simulate)
    obstacle_source: str | None = None  # the obstacle file the obstacles were read from (None: inline, a plan or none)
    # obstacles that follow another MAVLink system: in ``obstacles`` only from their first report
    # (:meth:`with_report`), placed there by the flight
    followed: tuple[Obstacle, ...] = ()
    # whether the field's senses are those of the route from the start (plan_senses): False for a
    # mission changed in flight (:meth:`changed_in_flight`)
    route_senses: bool = True

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves or follows another system."""
        return bool(self.followed) or any(o.moving for o in self.obstacles)

    def with_epoch(self, t0_s: float) -> "Mission":
        """The mission with each obstacle of constant velocity (not following) at its centre at
        ``t0_s`` (the field's clock: the moment the follow phase starts)."""
        return dataclasses.replace(self, obstacles=tuple(
            dataclasses.replace(o, t0_s=float(t0_s)) if o.moving and o.follow is None else o for o in self.obstacles))

    def with_report(self, follow: Follow, centre_enu_m, velocity_enu_m_s, t_s: float) -> "Mission":
        """The mission with the obstacle following ``follow`` at ``centre_enu_m`` at ``t_s`` and
        moving on at ``velocity_enu_m_s`` (constant-velocity extrapolation until the next report);
        the obstacle's place in ``obstacles`` is kept, a first report appends it."""
        template = next(o for o in self.followed if o.follow == follow)
        reported = dataclasses.replace(template, centre_enu_m=(float(centre_enu_m[0]), float(centre_enu_m[1])),
                                       velocity_enu_m_s=(float(velocity_enu_m_s[0]), float(velocity_enu_m_s[1])),
                                       t0_s=float(t_s))
        obstacles = list(self.obstacles)
        at = [i for i, o in enumerate(obstacles) if o.follow == follow]
        if at:
            obstacles[at[0]] = reported
        else:
            obstacles.append(reported)
        return dataclasses.replace(self, obstacles=tuple(obstacles))

    def keeping_reports(self, flown: "Mission") -> "Mission":
        """This mission (its obstacles changed in flight: an edit, the fence) with the followed
        obstacles ``flown`` has placed by their reports, for those this one still follows (so a change
        of the other obstacles does not drop them until their next report)."""
        follows = {o.follow for o in self.followed}
        kept = tuple(o for o in flown.obstacles if o.follow is not None and o.follow in follows)
        return dataclasses.replace(self, obstacles=tuple(o for o in self.obstacles if o.follow is None) + kept)

    def unreported(self) -> tuple[Obstacle, ...]:
        """The followed obstacles with no report yet."""
        seen = {o.follow for o in self.obstacles if o.follow is not None}
        return tuple(o for o in self.followed if o.follow not in seen)

    @property
    def turn_accel_m_s2(self) -> float:
        """The lateral acceleration a steady turn may use: TURN_LEAN_SHARE of g tan(angle_max)."""
        return turn_accel_m_s2(self.limits.angle_max_deg)

    def velocity_field(self, options: FieldOptions | None = None) -> VelocityField:
        """The mission's field, or one with other options.  The mission's own is built once (its
        bodies, hulls and senses) and shared: both are immutable, and a changed mission is a new
        one (``dataclasses.replace``)."""
        if options is None or options == self.field_options:
            return self._own_field
        return self._field_with(options)

    @property
    def bodies(self) -> tuple[Body, ...]:
        """The bodies the mission's field flies round, for their geometry (the loader's checks, the
        time cap): built once, without following the route."""
        return self._plain_field.bodies

    @functools.cached_property
    def _plain_field(self) -> VelocityField:
        return self._built(self.field_options)

    @functools.cached_property
    def _own_field(self) -> VelocityField:
        return self._planned(self._plain_field)

    def _field_with(self, options: FieldOptions) -> VelocityField:
        return self._planned(self._built(options))

    def _built(self, options: FieldOptions) -> VelocityField:
        """The mission's field with ``options``, its senses those :func:`companion.core.field.field_bodies` chooses."""
        return VelocityField(path=self.path, obstacles=self.obstacles, gamma_per_m=self.gamma_per_m,
                             speed_m_s=self.speed_m_s, options=options)

    def _planned(self, field: VelocityField) -> VelocityField:
        """``field`` with the senses of the route from the start (:func:`plan_senses`), for a mission
        flown from its start; as it is for one changed in flight or with followed obstacles (they
        join ``obstacles`` at their first report, and the senses must not change then)."""
        if not self.route_senses or self.followed:
            return field
        return plan_senses(field, self.start_enu_m)

    def changed_in_flight(self, flown: "Mission") -> "Mission":
        """This mission as a change in flight of ``flown`` (a live edit, the autopilot's fence, a
        DO_ORBIT): it does not follow the route again (up to seconds with many obstacles, in the
        control loop, and a new plan could turn a body the vehicle is flying round), and each of its
        obstacles without a sense of its own that ``flown`` also has (same name, centre and radius)
        is flown with the sense ``flown``'s field gives it."""
        flown_senses = {(o.name, o.centre_enu_m, o.radius_m): o.sense for o in flown.velocity_field().obstacles}
        obstacles = tuple(
            dataclasses.replace(o, sense=flown_senses.get((o.name, o.centre_enu_m, o.radius_m), 0)) if o.sense == 0 else o
            for o in self.obstacles)
        return dataclasses.replace(self, obstacles=obstacles, route_senses=False)

    def controller_config(
        self,
        output: str,
        hover_thrust_norm: float = 0.5,
        vehicle: VehicleModel | None = None,
        saturators: int | None = None,
        field_options: FieldOptions | None = None,
        tilt_compensated_thrust: bool = True,
        rate_max_frd_rad_s: Sequence[float | None] | None = None,
    ) -> ControllerConfig:
        """The law's configuration for this mission.  ``rate_max_frd_rad_s``: the vehicle's body-rate
        limits (roll, pitch, yaw; rad/s), None (or a None/0 entry) for a limit the vehicle does not
        state, which then takes :data:`companion.core.control.DEFAULT_RATE_MAX_FRD_RAD_S`."""
        gains = self.gains
        if saturators is not None and saturators != gains.saturators:
            gains = SaturationGains(**{**gains.__dict__, "saturators": saturators})
        return ControllerConfig(
            field=self.velocity_field(field_options),
            altitude_m=self.altitude_m,
            heading_enu_rad=heading_enu_from_yaw_ned(np.radians(self.yaw_deg)),
            gains=gains,
            hold=self.hold,
            angle_max_rad=float(np.radians(self.limits.angle_max_deg)),
            limits=self.reference_limits,
            hover_thrust_norm=hover_thrust_norm,
            output=output,
            vehicle=vehicle if vehicle is not None else self.vehicle,
            observer_bandwidth_rad_s=self.observer_bandwidth_rad_s,
            recovery_tilt_share=self.recovery_tilt_share,
            lean_reserve_share=self.lean_reserve_share,
            tilt_compensated_thrust=tilt_compensated_thrust,
            rate_max_frd_rad_s=rate_limits_frd_rad_s(rate_max_frd_rad_s),
        )
