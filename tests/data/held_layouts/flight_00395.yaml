# flight 395 of campaign missions/campaign_random.yaml (seed 1). With the path's direction as every
# body's sense it was held for good beside a merged body outside the circle, round which the
# attractive field turns against the path's direction.
name: campaign_00395
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -23.494, north_m: -29.677}
    radius_m: 7.224
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 0.104, north_m: -7.627}
  radius_m: 1.723
- name: o2
  centre: {east_m: -24.702, north_m: -20.337}
  radius_m: 2.377
- name: o3
  centre: {east_m: -10.24, north_m: -1.419}
  radius_m: 1.476
- name: o4
  centre: {east_m: -7.486, north_m: -21.462}
  radius_m: 1.736
- name: o5
  centre: {east_m: -15.643, north_m: -20.467}
  radius_m: 3.623
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [0.279, -0.02, 0.0]
  gust_std_m_s: 0.143
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.02717, vel_std_m_s: 0.02331, att_std_rad: 0.002, rate_std_rad_s: 0.01297}
  seed: 535101297
