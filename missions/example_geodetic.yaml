# yaml-language-server: $schema=flowpilot-mission.schema.json
# Every position in WGS-84 latitude/longitude, converted to local ENU metres through home.
name: example_geodetic
description: >-
  A circle of radius 10 m about 50 m north-east of home, one obstacle on the approach, all
  positions given as latitude/longitude (the centre is about 40 m east and 30 m north of home).
home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
start: {lat_deg: 19.5105, lon_deg: -99.1290}                    # home itself
altitude_m: 8
yaw_deg: 0                                                      # nose north
path:
  circle:
    centre: {lat_deg: 19.5107709, lon_deg: -99.1286191}
    radius_m: 10
    direction: clockwise
field:
  gamma_per_m: 0.4
  speed_m_s: 1.5
obstacles:
  - name: tree
    centre: {lat_deg: 19.5105452, lon_deg: -99.1289048}         # about 10 m east, 5 m north
    radius_m: 2
    sense: clockwise
limits:
  angle_max_deg: 25
  speed_max_m_s: 3
  fence: {radius_m: 100, alt_max_m: 30}
end:
  laps: 3
  time_s: 120
  action: return
