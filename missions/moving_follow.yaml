# yaml-language-server: $schema=flowpilot-mission.schema.json
# An obstacle that follows another MAVLink system: flowpilot-sim --traffic system_id=2 (see README).
name: moving_follow
description: >-
  East along a straight line at 2 m/s; the obstacle, of radius 1.5 m, is wherever MAVLink
  system 2 reports itself (its GLOBAL_POSITION_INT), moving on at its reported velocity between
  reports.
home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
start: {east_m: 0, north_m: 0}
altitude_m: 5
yaw_deg: 90
path:
  line: {point: {east_m: 0, north_m: 0}, heading_deg: 90}
field:
  speed_m_s: 2.0
obstacles:
  - name: traffic
    follow: {system_id: 2}
    radius_m: 1.5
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
