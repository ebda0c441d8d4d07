# flight 237 of campaign missions/campaign_random.yaml (seed 1). With the path's direction as every
# body's sense it was held for good beside a merged body outside the circle, round which the
# attractive field turns against the path's direction.
name: campaign_00237
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 31.217, north_m: -21.145}
    radius_m: 6.521
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 8.563, north_m: -13.017}
  radius_m: 2.323
- name: o2
  centre: {east_m: 7.236, north_m: -12.841}
  radius_m: 0.903
- name: o3
  centre: {east_m: 5.755, north_m: 5.34}
  radius_m: 2.049
- name: o4
  centre: {east_m: 20.244, north_m: -15.768}
  radius_m: 0.374
- name: o5
  centre: {east_m: 6.928, north_m: -6.461}
  radius_m: 0.426
- name: o6
  centre: {east_m: 6.462, north_m: -0.976}
  radius_m: 2.632
- name: o7
  centre: {east_m: 7.791, north_m: -4.536}
  radius_m: 3.787
- name: o8
  centre: {east_m: 20.408, north_m: -9.457}
  radius_m: 2.951
- name: o9
  centre: {east_m: 21.749, north_m: -21.608}
  radius_m: 3.469
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: ardupilot
  wind_ned_m_s: [-1.51, -1.216, 0.0]
  gust_std_m_s: 0.351
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.03677, vel_std_m_s: 0.00499, att_std_rad: 0.00258, rate_std_rad_s: 0.01143}
  seed: 675035149
