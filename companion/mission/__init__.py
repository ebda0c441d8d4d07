"""Missions: what to fly, as frozen data built once from YAML and validated then.

:func:`load_mission` reads a mission file, :func:`load_obstacles` an obstacle file.  Every problem
found in a file is collected and raised together as one :class:`MissionError`, each problem naming
the file, the line (1-based) and the field (``path.circle.radius_m``, ``obstacles[2].centre``);
``str(err)`` lists them one per line as ``FILE:LINE: FIELD: message``.  Bad input never escapes as
a bare ``KeyError``/``TypeError`` or a YAML traceback.

Frames and units
----------------
Positions are local ENU metres relative to the home point (x east, y north), or geodetic WGS-84
latitude/longitude converted to local ENU through the home point (:mod:`companion.core.frames`).
Altitudes are metres above home.  Headings and yaw are MAVLink's: degrees clockwise from north.

Mission file
------------
Required: ``start``, ``altitude_m`` and ``path``.  The other values shown are the defaults, except
``name``, ``description``, ``home`` and ``obstacles``, which are examples.
::

    name: paper_circle              # default: the file name without .yaml
    description: "..."              # free text
    home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
                                    # WGS-84; alt_m optional (0).  Required when any position in
                                    # the mission or its obstacle file is geodetic.
    start: {east_m: 0, north_m: 0}  # POSITION where the vehicle starts following
    altitude_m: 10                  # above home, > 0, below limits.fence.alt_max_m
    yaw_deg: 90                     # heading held while following, MAVLink (0 north, 90 east);
                                    # 90 is the paper's x axis
    path:                           # exactly one of circle / line / rounded_polygon / ellipse
      circle: {centre: POSITION, radius_m: 10, direction: counter-clockwise}
                                    # radius_m > 0; direction counter-clockwise (default, the
                                    # paper's) or clockwise, seen from above
      # line: {point: POSITION, heading_deg: 45}
                                    # travelled along heading_deg, MAVLink (clockwise from north)
      # rounded_polygon: {vertices: [POSITION, POSITION, POSITION, ...], corner_radius_m: 4,
      #                   direction: counter-clockwise}
                                    # a simple polygon (convex or not, vertices either way round),
                                    # its corners rounded by arcs of corner_radius_m (default and
                                    # least: the smallest turn at field.speed_m_s); every edge
                                    # long enough to hold the arcs at its ends
      # ellipse: {centre: POSITION, semi_major_m: 15, semi_minor_m: 8, heading_deg: 30,
      #           direction: counter-clockwise}
                                    # semi_minor_m <= semi_major_m; heading_deg of the major
                                    # axis, MAVLink (clockwise from north), default 0
    field:
      gamma_per_m: 0.4              # eq. (36) gamma, > 0
      speed_m_s: 2.0                # Kv of eq. (37), > 0, <= limits.speed_max_m_s
      variant: default              # default (FieldOptions.default()) | published
                                    # (FieldOptions.published(), the field exactly as in the paper)
      vortex: 1.5                   # overrides of the variant's options (values shown: those of
      margin_m: 1.0                 #   default): 0 <= vortex < 2 (at 2 or more the stagnation
      smooth_blend: false           #   points leave the wall); margin_m >= 0; true | false;
      brake_gain_per_s: 0.5         #   >= 0, 0 = no braking (see companion.core.field);
      upstream_vortex: 2.5          #   >= 0, the circulation where the flow meets a wall, 0 = vortex
      wind_margin_m: 1.0            #   >= 0, how much farther off each windward wall the field keeps
                                    #   the vehicle when holding station at engagement takes the
                                    #   whole lean limit (none up to 0.7 of it; companion.core.field)
    obstacles: obstacles_fig4.yaml  # an OBSTACLE FILE, relative to this file, or an inline list,
                                    # or {plan: site.plan}: the exclusion circles of a
                                    # QGroundControl plan, its inclusion circle the fence radius
                                    # (needs home; see companion.mission.qgc_plan)
    # obstacles:
    #   - {name: A, centre: POSITION, radius_m: 2, sense: counter-clockwise}
    #                               # name optional (unique when given); radius_m >= 0.1; sense
    #                               # optional: counter-clockwise | clockwise, default: the path's
    #                               # obstacles may stand on or across the path and may overlap
    control:                        # defaults: SaturationGains (Table 1), HoldGains, ReferenceLimits
      saturators: 3                 # 3 | 4
      k1_per_s: 2                   # k1..k4 > 0 (1/s); k1, b1 used with 4 saturators only
      k2_per_s: 2
      k3_per_s: 2
      k4_per_s: 2
      b1_rad_s2: 0.08               # b1..b4 > 0 (rad/s^2)
      b2_rad_s2: 0.2
      b3_rad_s2: 0.4
      b4_rad_s2: 0.8
      kp_z_per_s2: 4                # altitude and yaw PD gains, eqs. (7)-(8), > 0
      kv_z_per_s: 4
      kp_yaw_per_s2: 4
      kv_yaw_per_s: 4
      climb_rate_max_m_s: 2.5       # > 0
      tilt_rate_max_rad_s: 10       # feed-forward guards (ReferenceLimits), > 0
      tilt_accel_max_rad_s2: 100
      observer_bandwidth_rad_s: 3   # disturbance observer, >= 0; 0 = the law exactly as published
      recovery_tilt_share: 0.5      # 0..1: bounds grown outside the published region; 0 = as published
      lean_reserve_share: 0.1       # 0..0.9: the top of the lean limit kept in reserve; asked to push
                                    #   forward into it, the law slows the speed; 0 = as published
      rate_hz: 50                   # control rate, 5..400
    vehicle:                        # what the law knows of the vehicle (VehicleModel)
      mass_kg: 1.5                  # > 0; with inertia_kg_m2, used by the torque output only
      inertia_kg_m2: [0.029125, 0.029125, 0.055225]
      drag_per_s: 0.0               # linear horizontal drag D >= 0: D = g tan(tilt) / speed in a
      drag_quadratic_per_m: 0.0     #   steady flight; quadratic body drag C >= 0
    limits:
      angle_max_deg: 30             # lean limit (ArduCopter ANGLE_MAX), 5..80
      speed_max_m_s: 5              # > 0
      min_clearance_m: 0.0          # failsafe distance to an obstacle's real wall, >= 0
      telemetry_timeout_s: 0.5      # > 0
      wind_hold_share_max: 1.0      # wind check at engagement (land): holding station takes this
                                    #   share of the lean limit's tilt or more; > 0
      fence: {radius_m: 150, alt_max_m: 60}   # inclusion cylinder around home, both > 0
    end:                            # default when absent: {time_s: 60, action: hold}
      laps: 2                       # laps of the path, > 0 (closed paths only), and/or
      time_s: 60                    # seconds of following, > 0; at least one of the two, and
                                    # with both the first reached ends the mission
      action: hold                  # hold (default) | land | return
    simulation:                     # optional: the world `companion simulate` flies the mission in
      fidelity: paper               # (and replays a campaign's failure exactly); its keys and
      seed: 0                       #   defaults: companion.mission.simulation

``POSITION`` is ``{east_m: .., north_m: ..}`` (local ENU metres relative to home) or
``{lat_deg: .., lon_deg: ..}`` (WGS-84 degrees, lat in [-90, 90], lon in [-180, 180]; needs
``home``), never a mix.  Plain YAML is accepted, including anchors, aliases and ``<<`` merges;
numbers must not be quoted.

Obstacle file
-------------
::

    description: "..."              # optional
    home: {lat_deg: .., lon_deg: ..}   # optional; the frame of its local positions and the home
                                    # of its geodetic ones when loaded alone
    obstacles:
      - {name: A, centre: POSITION, radius_m: 2}   # radius_m >= 0.1; obstacles may overlap

Loaded from a mission, geodetic obstacle positions are converted through the mission's home; local
ones are relative to the obstacle file's home when it has one (re-expressed through WGS-84 when the
two homes differ, which needs the mission to have a home too), else to the mission's.

Checks made when loading
------------------------
Syntax, types, ranges and enumerations of every field, unknown keys (with the closest known key
suggested) and duplicate keys; then, on the whole mission, only what cannot be flown:

* the start lies outside every obstacle by ``limits.min_clearance_m`` (``distance >= radius_m +
  min_clearance_m``) and not at the circle's centre; a start inside an obstacle's field margin or
  inside a group the field flies round as one is accepted (the field leads the vehicle out);
* a rounded polygon has at least 3 vertices, does not cross itself, and each edge holds the arcs
  of its two corners (``R tan(turn / 2)`` each); an ellipse's semi_minor_m is not the longer;
* the path is not wholly inside obstacles: some point of the closed path (or of the stretch of line
  flown in ``end.time_s``) lies outside every obstacle;
* nor wholly inside what the field flies round (below): the field pushes the vehicle out of an
  obstacle's field disc and of a merged group's circle, so such a path could never be reached
  (the message names the group's obstacles);
* ``field.speed_m_s <= limits.speed_max_m_s``;
* the path leaves room to turn at the lean limit: ``Kv^2 / R <= 0.5 g tan(angle_max)`` for R the
  circle's radius, the polygon's corner radius or the ellipse's tightest, ``b^2/a`` (half the lateral acceleration the lean limit allows, the other half left for
  correcting tracking errors), with either variant;
* the start, the whole closed path (or the stretch of line flown in ``end.time_s``) and every obstacle lie
  inside the fence, and the altitude below its ceiling;
* ``end`` gives ``laps`` or ``time_s``, and ``laps`` only with a closed path.

Each problem is reported where a user would edit: a cross-check at the item to change (the start,
the path, ``field.speed_m_s``), naming the other item's file and line in the message.

Any other layout is accepted, the default variant's field adapting to it
(:mod:`companion.core.field`): an obstacle on or across the path is flown round and the path
rejoined; obstacles whose field discs (``radius_m + margin_m``) overlap or leave a gap under 1.5 m
are flown round as one body; and the speed slows where the obstacles bend the field faster than the law can follow
(``brake_gain_per_s``), so an obstacle of any radius from 0.1 m is flown round, slower where it is
tighter than a turn at the mission's speed allows.  The published variant (the field exactly as
published) accepts the same layouts and adapts nothing.  ``companion check MISSION``
prints what the field does with a layout (:func:`companion.mission.layout.describe_layout`).

Modules
-------
The package exports :func:`load_mission`, :func:`load_obstacles`, :class:`Mission`,
:class:`EndCondition`, :class:`MissionError` and :class:`MissionProblem`; names with a leading
underscore are shared between its modules only.

=============== ===================================================================================
``model``       the frozen dataclasses: Mission (with its velocity field and controller
                configuration), Limits, Fence, EndCondition
``errors``      MissionProblem (file, line, field, message) and MissionError
``yaml_nodes``  reading YAML nodes with their lines: a file's root node, mappings against their
                keys, numbers against their ranges, problems reported rather than raised
``schema``      the keys each mapping may hold and the rule of each value (range, unit,
                enumeration, default), read by the loader and by ``json_schema``
``json_schema`` the JSON Schema of mission and obstacle files, generated from ``schema``
``qgc_plan``    QGroundControl .plan files: obstacles and fence read from one, a mission's written
``placement``   positions, frames and home, obstacles inline or from an obstacle file
``build``       load_mission and load_obstacles: the reader of each section, assembling a Mission
``checks``      the whole-mission checks listed above
``layout``      describe_layout: what the field does with a mission's obstacles, in words
=============== ===================================================================================
"""

from companion.mission.build import load_mission, load_obstacles
from companion.mission.errors import MissionError, MissionProblem
from companion.mission.model import EndCondition, Mission

__all__ = ["EndCondition", "Mission", "MissionError", "MissionProblem", "load_mission", "load_obstacles"]
