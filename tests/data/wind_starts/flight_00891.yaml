# flight 891 of campaign missions/campaign_random.yaml (seed 1): a start 1 m from a wall in 5 m/s of
# wind on the emulated PX4. Started level, the wind blew it 0.8 m into the obstacle.
name: campaign_00891
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -34.932, north_m: -17.857}
    radius_m: 4.897
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -3.081, north_m: -0.983}
  radius_m: 2.19
- name: o2
  centre: {east_m: -8.471, north_m: 1.879}
  radius_m: 2.12
- name: o3
  centre: {east_m: -33.414, north_m: -15.819}
  radius_m: 3.705
- name: o4
  centre: {east_m: -36.18, north_m: -13.043}
  radius_m: 2.53
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [0.728, -4.935, 0.0]
  gust_std_m_s: 0.864
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.03428, vel_std_m_s: 0.04193, att_std_rad: 0.00192, rate_std_rad_s: 0.01095}
  seed: 1820968319
