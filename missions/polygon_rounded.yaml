# yaml-language-server: $schema=flowpilot-mission.schema.json
name: polygon_rounded
description: >
  A non-convex pentagon (a notch in its north side) with corners rounded to the smallest turn the
  vehicle can fly at 2 m/s under the lean limit; a pole beside the east edge (its wall 0.5 m from
  the path) and one on the notch's eastern edge.
start: {east_m: 0, north_m: 0}
altitude_m: 5
yaw_deg: 90
path:
  rounded_polygon:
    vertices:
      - {east_m: 8, north_m: -10}
      - {east_m: 32, north_m: -10}
      - {east_m: 32, north_m: 10}
      - {east_m: 20, north_m: 2}
      - {east_m: 8, north_m: 10}
    direction: counter-clockwise
field:
  speed_m_s: 2.0
obstacles:
  - {name: east_pole, centre: {east_m: 33.5, north_m: 0}, radius_m: 1.0}
  - {name: notch_pole, centre: {east_m: 26, north_m: 6}, radius_m: 0.8}
end: {laps: 2, action: hold}
