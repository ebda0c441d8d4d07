# flight 298 of campaign missions/campaign_random.yaml (seed 1), on the emulated PX4 in 3.3 m/s
# of wind: flying north, upwind, along o4's west wall at the lean limit, the vehicle drifted 0.11 m
# into it while the law's cross-flow hold shrank with its forward push.
name: campaign_00298
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 14.342, north_m: 17.002}
    radius_m: 3.609
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -0.456, north_m: 2.047}
  radius_m: 0.901
- name: o2
  centre: {east_m: 7.181, north_m: 11.58}
  radius_m: 3.881
- name: o3
  centre: {east_m: 4.415, north_m: -0.726}
  radius_m: 2.426
- name: o4
  centre: {east_m: 4.852, north_m: 10.917}
  radius_m: 3.184
- name: o5
  centre: {east_m: 3.913, north_m: -2.648}
  radius_m: 3.447
- name: o6
  centre: {east_m: 9.074, north_m: 17.378}
  radius_m: 1.71
- name: o7
  centre: {east_m: 3.106, north_m: 2.596}
  radius_m: 2.034
- name: o8
  centre: {east_m: 0.166, north_m: 4.825}
  radius_m: 0.691
- name: o9
  centre: {east_m: 9.97, north_m: 19.179}
  radius_m: 0.984
- name: o10
  centre: {east_m: -2.582, north_m: 4.609}
  radius_m: 1.861
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [-3.231, 0.763, 0.0]
  gust_std_m_s: 0.907
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.03618, vel_std_m_s: 0.0063, att_std_rad: 0.00166, rate_std_rad_s: 0.0069}
  seed: 1624895302
