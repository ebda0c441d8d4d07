# flight 968 of campaign missions/campaign_random.yaml with seed: 3. A pole (o7) on the circle
# joins the merged body of o2-o6 and o8 beside it, so the body reaches across the circle. The
# attractive field turns round it clockwise; the ideal route that way rode the wall's streamline
# into the saddle where the flow leaves the wall and stood there, so the planner flipped the body
# to counter-clockwise, round which the flow circulates between the wall and the circle: the
# vehicle was held beside o3 until the time cap (0.80 laps).
name: campaign_00968
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -23.493, north_m: 1.876}
    radius_m: 7.226
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -1.614, north_m: 7.199}
  radius_m: 2.192
- name: o2
  centre: {east_m: -8.937, north_m: -8.31}
  radius_m: 2.784
- name: o3
  centre: {east_m: -13.179, north_m: -5.276}
  radius_m: 0.355
- name: o4
  centre: {east_m: -6.47, north_m: -4.028}
  radius_m: 1.96
- name: o5
  centre: {east_m: -3.049, north_m: -8.8}
  radius_m: 0.405
- name: o6
  centre: {east_m: -9.576, north_m: -0.318}
  radius_m: 2.023
- name: o7
  centre: {east_m: -17.176, north_m: 2.591}
  radius_m: 0.325
- name: o8
  centre: {east_m: -11.378, north_m: 6.601}
  radius_m: 2.344
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: ardupilot
  wind_ned_m_s: [-0.603, 0.693, 0.0]
  gust_std_m_s: 0.465
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.00043, vel_std_m_s: 0.04804, att_std_rad: 0.00241, rate_std_rad_s: 0.01784}
  seed: 50527002
