# flight 846 of campaign missions/campaign_random.yaml (seed 1). With each body's sense from the
# attractive field alone, the vehicle was led round the far side of a large merged body that
# reaches across its circle, at the braking's floor, and had not flown its lap by the time cap.
name: campaign_00846
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -14.181, north_m: -23.016}
    radius_m: 9.42
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -3.746, north_m: -17.487}
  radius_m: 2.327
- name: o2
  centre: {east_m: -16.98, north_m: -7.515}
  radius_m: 1.767
- name: o3
  centre: {east_m: -10.196, north_m: 0.308}
  radius_m: 3.667
- name: o4
  centre: {east_m: -12.1, north_m: -2.964}
  radius_m: 2.956
- name: o5
  centre: {east_m: -18.909, north_m: -15.205}
  radius_m: 3.335
- name: o6
  centre: {east_m: -17.534, north_m: -19.68}
  radius_m: 1.63
- name: o7
  centre: {east_m: -10.225, north_m: -11.652}
  radius_m: 0.391
limits: {angle_max_deg: 30}
simulation:
  fidelity: autopilot
  autopilot: px4
  wind_ned_m_s: [-2.233, 2.865, 0.0]
  gust_std_m_s: 0.68
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.01744, vel_std_m_s: 0.04755, att_std_rad: 0.00099, rate_std_rad_s: 0.00095}
  seed: 1556750189
