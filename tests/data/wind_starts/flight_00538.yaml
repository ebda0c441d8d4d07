# flight 538 of campaign missions/campaign_random.yaml (seed 1): a start 1 m from a wall in 3.7 m/s of
# wind on the emulated PX4. Started level, or held against the wind with the law's disturbance
# estimate at 0, it was blown or flew into the obstacle in the first 2 s.
name: campaign_00538
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 13.993, north_m: -14.811}
    radius_m: 5.924
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 6.592, north_m: -6.727}
  radius_m: 1.898
- name: o2
  centre: {east_m: 13.697, north_m: -9.141}
  radius_m: 2.298
- name: o3
  centre: {east_m: 4.756, north_m: -0.836}
  radius_m: 3.778
- name: o4
  centre: {east_m: 11.263, north_m: -12.697}
  radius_m: 2.027
- name: o5
  centre: {east_m: 15.838, north_m: -10.577}
  radius_m: 1.144
- name: o6
  centre: {east_m: 11.789, north_m: -1.279}
  radius_m: 1.538
- name: o7
  centre: {east_m: 12.317, north_m: -10.215}
  radius_m: 0.349
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [0.755, -3.672, 0.0]
  gust_std_m_s: 0.557
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.01407, vel_std_m_s: 0.02038, att_std_rad: 0.00106, rate_std_rad_s: 0.01196}
  seed: 1573066130
