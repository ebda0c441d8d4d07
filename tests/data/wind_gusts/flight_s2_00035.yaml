# flight 35 of campaign missions/campaign_random.yaml with seed: 2, on the emulated PX4 in 4.8 m/s
# of wind with gusts of 0.86 m/s: holding station takes 96 % of the lean limit, and without the
# wind margin a gust blew the vehicle 0.36 m into the windward wall of the body it had just passed.
name: campaign_00035
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -11.012, north_m: 24.862}
    radius_m: 9.966
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 7.471, north_m: 6.5}
  radius_m: 3.347
- name: o2
  centre: {east_m: -1.608, north_m: 17.539}
  radius_m: 1.932
- name: o3
  centre: {east_m: -13.603, north_m: 16.94}
  radius_m: 2.556
- name: o4
  centre: {east_m: -0.997, north_m: 27.923}
  radius_m: 2.969
- name: o5
  centre: {east_m: -1.018, north_m: 9.192}
  radius_m: 3.057
- name: o6
  centre: {east_m: -12.789, north_m: 15.862}
  radius_m: 1.945
- name: o7
  centre: {east_m: -9.732, north_m: 8.37}
  radius_m: 0.484
- name: o8
  centre: {east_m: 3.214, north_m: 20.091}
  radius_m: 2.933
- name: o9
  centre: {east_m: 0.238, north_m: 7.741}
  radius_m: 3.966
- name: o10
  centre: {east_m: -3.774, north_m: 26.256}
  radius_m: 3.488
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [-4.632, -1.347, 0.0]
  gust_std_m_s: 0.861
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.0407, vel_std_m_s: 0.03537, att_std_rad: 0.00471, rate_std_rad_s: 0.01996}
  seed: 546369017
