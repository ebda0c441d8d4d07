# flight 547 of campaign missions/campaign_random.yaml with seed: 2. With each body's sense from
# the attractive field alone, the vehicle was held on the straight wall of a merged body that
# reaches across its circle and never reached the path.
name: campaign_00547
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 3.308, north_m: 28.376}
    radius_m: 7.916
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 8.666, north_m: 12.029}
  radius_m: 2.36
- name: o2
  centre: {east_m: 10.198, north_m: 23.513}
  radius_m: 2.867
- name: o3
  centre: {east_m: 0.896, north_m: 9.62}
  radius_m: 1.466
- name: o4
  centre: {east_m: 11.121, north_m: 23.548}
  radius_m: 1.508
- name: o5
  centre: {east_m: 10.668, north_m: 17.093}
  radius_m: 0.633
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: ardupilot
  wind_ned_m_s: [0.009, -0.019, 0.0]
  gust_std_m_s: 0.319
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.03731, vel_std_m_s: 0.01138, att_std_rad: 0.00455, rate_std_rad_s: 0.00962}
  seed: 1797831773
