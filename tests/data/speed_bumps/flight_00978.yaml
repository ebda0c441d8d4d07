# flight 978 of campaign missions/campaign_random.yaml (seed 1): collided after the braking's speed bump
name: campaign_00978
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -30.139, north_m: 12.803}
    radius_m: 6.11
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -23.737, north_m: 6.307}
  radius_m: 0.933
- name: o2
  centre: {east_m: -8.02, north_m: 6.216}
  radius_m: 3.192
- name: o3
  centre: {east_m: -21.281, north_m: 0.561}
  radius_m: 2.589
- name: o4
  centre: {east_m: -23.27, north_m: 6.569}
  radius_m: 1.597
- name: o5
  centre: {east_m: -17.456, north_m: 2.485}
  radius_m: 3.084
- name: o6
  centre: {east_m: -14.598, north_m: -0.343}
  radius_m: 0.429
- name: o7
  centre: {east_m: -18.822, north_m: 1.72}
  radius_m: 3.761
- name: o8
  centre: {east_m: -5.844, north_m: 10.388}
  radius_m: 2.274
- name: o9
  centre: {east_m: -22.63, north_m: 15.129}
  radius_m: 1.32
- name: o10
  centre: {east_m: -1.28, north_m: 7.391}
  radius_m: 0.778
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: ardupilot
  wind_ned_m_s: [0.299, -1.343, 0.0]
  gust_std_m_s: 0.185
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.02872, vel_std_m_s: 0.03163, att_std_rad: 0.00243, rate_std_rad_s: 0.01344}
  seed: 604836297
