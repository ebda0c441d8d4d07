# flight 877 of campaign missions/campaign_random.yaml (seed 1): collided after the braking's speed bump
name: campaign_00877
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 2.811, north_m: -24.855}
    radius_m: 4.845
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -3.878, north_m: -7.41}
  radius_m: 1.757
- name: o2
  centre: {east_m: -1.716, north_m: -12.883}
  radius_m: 0.91
- name: o3
  centre: {east_m: -0.538, north_m: -4.593}
  radius_m: 2.58
- name: o4
  centre: {east_m: -4.02, north_m: -21.236}
  radius_m: 0.962
- name: o5
  centre: {east_m: 2.973, north_m: -20.019}
  radius_m: 1.423
- name: o6
  centre: {east_m: 7.961, north_m: -14.738}
  radius_m: 1.004
- name: o7
  centre: {east_m: 4.754, north_m: -2.129}
  radius_m: 2.063
- name: o8
  centre: {east_m: -4.179, north_m: -19.216}
  radius_m: 0.541
- name: o9
  centre: {east_m: -0.94, north_m: -20.385}
  radius_m: 1.988
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: ardupilot
  wind_ned_m_s: [1.797, -1.008, 0.0]
  gust_std_m_s: 0.022
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.01182, vel_std_m_s: 0.00258, att_std_rad: 0.00075, rate_std_rad_s: 0.00841}
  seed: 1937210447
