# flight 690 of campaign missions/campaign_random.yaml with seed: 2, on the emulated PX4 in 4.2 m/s
# of wind with gusts: holding station takes more than the 30 deg lean limit, and the vehicle,
# followed anyway, was blown 1 m into a wall.
name: campaign_00690
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -6.553, north_m: 29.109}
    radius_m: 8.271
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -8.138, north_m: 4.264}
  radius_m: 1.033
- name: o2
  centre: {east_m: -7.207, north_m: 6.407}
  radius_m: 1.553
- name: o3
  centre: {east_m: -0.978, north_m: 27.165}
  radius_m: 1.118
- name: o4
  centre: {east_m: -6.034, north_m: 17.689}
  radius_m: 1.633
- name: o5
  centre: {east_m: -2.623, north_m: 2.735}
  radius_m: 2.784
- name: o6
  centre: {east_m: -6.44, north_m: 7.662}
  radius_m: 1.79
- name: o7
  centre: {east_m: -8.241, north_m: 6.946}
  radius_m: 2.753
- name: o8
  centre: {east_m: -11.184, north_m: 23.055}
  radius_m: 0.616
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [-2.99, -3.014, 0.0]
  gust_std_m_s: 0.969
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.04036, vel_std_m_s: 0.03765, att_std_rad: 0.00267, rate_std_rad_s: 0.01822}
  seed: 1355292229
