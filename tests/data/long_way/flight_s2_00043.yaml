# flight 43 of campaign missions/campaign_random.yaml with seed: 2. With each body's sense from
# the attractive field alone, the vehicle was led the long way round two merged bodies beside its
# approach and had not flown its lap by the time cap.
name: campaign_00043
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 37.311, north_m: -9.124}
    radius_m: 5.696
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 25.274, north_m: 0.294}
  radius_m: 1.71
- name: o2
  centre: {east_m: 9.223, north_m: -6.689}
  radius_m: 3.255
- name: o3
  centre: {east_m: 37.776, north_m: -6.002}
  radius_m: 0.373
- name: o4
  centre: {east_m: 22.556, north_m: -11.436}
  radius_m: 3.059
- name: o5
  centre: {east_m: 6.976, north_m: 5.447}
  radius_m: 0.353
- name: o6
  centre: {east_m: 20.176, north_m: -12.794}
  radius_m: 2.082
- name: o7
  centre: {east_m: 12.763, north_m: 2.908}
  radius_m: 3.432
- name: o8
  centre: {east_m: 35.642, north_m: -7.535}
  radius_m: 0.972
- name: o9
  centre: {east_m: 0.986, north_m: -4.653}
  radius_m: 3.016
- name: o10
  centre: {east_m: 14.957, north_m: -8.981}
  radius_m: 0.832
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [-2.101, 1.659, 0.0]
  gust_std_m_s: 0.435
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.00609, vel_std_m_s: 0.03707, att_std_rad: 0.00264, rate_std_rad_s: 0.01794}
  seed: 1147037523
