# yaml-language-server: $schema=flowpilot-mission.schema.json
# Sec. 6.2 of Rascon-Enriquez et al. (2020), as paper_obstacles.yaml, with its obstacles and fence
# from a QGroundControl plan: paper_obstacles.plan, written by
# `companion export-plan missions/paper_obstacles.yaml --home 19.5105,-99.1290,2240 -o missions/paper_obstacles.plan`
# (edit it in QGroundControl's Plan view: Fence, circles).
name: paper_obstacles_qgc
description: >-
  Sec. 6.2, simulation: as Sec. 6.1 (from (0, 0) to the circle of centre (40, 30) m, radius 10 m,
  gamma = 0.4 1/m, Kv = 2 m/s, Table 1 gains) with three cylindrical obstacles of radius 2 m
  near the approach, avoided by the hydrodynamic field of Sec. 5.
home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}   # the plan's planned home
start: {east_m: 0, north_m: 0}
altitude_m: 10
yaw_deg: 90
path:
  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10, direction: counter-clockwise}
field:
  gamma_per_m: 0.4
  speed_m_s: 2.0
  variant: default
obstacles: {plan: paper_obstacles.plan}   # exclusion circles: obstacles; inclusion circle: limits.fence.radius_m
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
  fence: {alt_max_m: 60}           # radius_m: the plan's inclusion circle
end:
  time_s: 60
  action: hold
