# yaml-language-server: $schema=flowpilot-mission.schema.json
# Sec. 6.1 of Rascon-Enriquez et al. (2020): follow a circle, no obstacles.
name: paper_circle
description: >-
  Sec. 6.1, simulation: from (0, 0) to the circle of centre (40, 30) m and radius 10 m,
  gamma = 0.4 1/m, Kv = 2 m/s, the nested-saturation gains of Table 1.
start: {east_m: 0, north_m: 0}
altitude_m: 10
yaw_deg: 90                     # the paper's x axis (east)
path:
  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10, direction: counter-clockwise}
field:
  gamma_per_m: 0.4
  speed_m_s: 2.0
  variant: default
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
  speed_max_m_s: 5
  fence: {radius_m: 150, alt_max_m: 60}
end:
  time_s: 60
  action: hold
