# yaml-language-server: $schema=flowpilot-mission.schema.json
# A moving obstacle crossing the path: constant velocity, from the moment the follow phase starts.
name: moving_crossing
description: >-
  East along a straight line at 2 m/s; an obstacle of radius 1.5 m starts 10 m south of the line,
  25 m east, when the follow phase starts, and crosses the line northwards at 0.8 m/s: the
  vehicle, 12.5 s later at its east, would meet it head on at the line.
home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
start: {east_m: 0, north_m: 0}
altitude_m: 5
yaw_deg: 90
path:
  line: {point: {east_m: 0, north_m: 0}, heading_deg: 90}
field:
  speed_m_s: 2.0
obstacles:
  - name: crossing
    centre: {east_m: 25, north_m: -10}
    radius_m: 1.5
    velocity: {east_m_s: 0, north_m_s: 0.8}
vehicle:
  drag_per_s: 0.37
  drag_quadratic_per_m: 0.022
limits:
  angle_max_deg: 30
  speed_max_m_s: 3
  telemetry_timeout_s: 1.0
  fence: {radius_m: 80, alt_max_m: 15}
end:
  time_s: 20
  action: hold
