# yaml-language-server: $schema=flowpilot-mission.schema.json
# Sec. 6.3 of Rascon-Enriquez et al. (2020): the flight on a 3DR IRIS+ with a virtual obstacle.
name: paper_experiment
description: >-
  Sec. 6.3, experiment: from (0, 0) to the circle of centre (12, 12) m, radius 3 m, around a
  virtual obstacle of radius 1.5 m at (4, 4), straight on the approach (a head-on case).
  Home is the paper's site, Cinvestav Zacatenco, Mexico City.
home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
start: {east_m: 0, north_m: 0}
altitude_m: 5
yaw_deg: 90
path:
  circle: {centre: {east_m: 12, north_m: 12}, radius_m: 3, direction: counter-clockwise}
field:
  gamma_per_m: 0.4
  speed_m_s: 2.0
  variant: default
obstacles:
  - {name: virtual, centre: {east_m: 4, north_m: 4}, radius_m: 1.5}
control:                        # Table 1
  saturators: 3
  k2_per_s: 2
  k3_per_s: 2
  k4_per_s: 2
  b2_rad_s2: 0.2
  b3_rad_s2: 0.4
  b4_rad_s2: 0.8
  rate_hz: 50
vehicle:                        # what the law knows of the vehicle: here the IRIS of the built-in
  drag_per_s: 0.37              #   simulator (sim.params: rotor drag 4 c w_hover / m = 0.37 1/s,
  drag_quadratic_per_m: 0.022   #   body drag c_x / m = 0.022 1/m); for your vehicle D = g tan(tilt) / speed
limits:
  angle_max_deg: 30
  speed_max_m_s: 3
  min_clearance_m: 0.0
  telemetry_timeout_s: 0.5
  fence: {radius_m: 40, alt_max_m: 15}
end:
  laps: 2
  action: land
