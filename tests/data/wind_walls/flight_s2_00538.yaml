# flight 538 of campaign missions/campaign_random.yaml with seed: 2, on the emulated PX4 in 4.4 m/s
# of wind: flying upwind along a wall at the lean limit, the vehicle drifted 0.37 m into it.
name: campaign_00538
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -5.486, north_m: 24.645}
    radius_m: 9.688
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 8.561, north_m: 9.935}
  radius_m: 2.667
- name: o2
  centre: {east_m: 8.515, north_m: 11.291}
  radius_m: 3.202
- name: o3
  centre: {east_m: 4.997, north_m: 8.994}
  radius_m: 1.345
- name: o4
  centre: {east_m: 4.83, north_m: 14.65}
  radius_m: 1.854
- name: o5
  centre: {east_m: 9.42, north_m: 3.306}
  radius_m: 0.671
- name: o6
  centre: {east_m: -8.298, north_m: 6.905}
  radius_m: 0.541
- name: o7
  centre: {east_m: -6.335, north_m: 10.217}
  radius_m: 1.178
- name: o8
  centre: {east_m: 0.246, north_m: 3.085}
  radius_m: 0.581
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [-2.066, 3.879, 0.0]
  gust_std_m_s: 0.876
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.02935, vel_std_m_s: 0.02243, att_std_rad: 0.00268, rate_std_rad_s: 0.01231}
  seed: 1558771494
