# flight 500 of campaign missions/campaign_random.yaml with seed: 4 (paper fidelity, 10 obstacles,
# 3.2 m/s of wind). The attractive field turns clockwise round the merged body of o2 and o4-o10:
# that way the route goes round the body's south side, past o9 and o8, to the circle, and stands
# at a saddle beside o2 (69.6 s of crawl); nudged off it, it crawls 35.4 s and flies its lap.
# Flipped, it crawled 22.2 s over the approach and a lap counted from the start, so the planner
# kept the flip; but from the circle's foot the body's circulation then draws the route east
# along its south-west wall, where it is held, and the vehicle was held there until the time cap
# (0.54 laps). Followed a lap past where it reaches the circle, the flipped route crawls 52.2 s,
# and nudged it does not fly its lap.
name: campaign_00500
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -28.681, north_m: -4.706}
    radius_m: 4.572
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -3.187, north_m: 5.576}
  radius_m: 0.822
- name: o2
  centre: {east_m: -21.203, north_m: -2.854}
  radius_m: 1.963
- name: o3
  centre: {east_m: -29.576, north_m: 1.062}
  radius_m: 3.538
- name: o4
  centre: {east_m: -11.524, north_m: 1.817}
  radius_m: 1.095
- name: o5
  centre: {east_m: -14.85, north_m: -0.133}
  radius_m: 1.114
- name: o6
  centre: {east_m: -11.627, north_m: 0.373}
  radius_m: 0.909
- name: o7
  centre: {east_m: -15.944, north_m: 3.166}
  radius_m: 2.01
- name: o8
  centre: {east_m: -8.361, north_m: -7.949}
  radius_m: 2.9
- name: o9
  centre: {east_m: -1.963, north_m: -5.43}
  radius_m: 1.552
- name: o10
  centre: {east_m: -14.852, north_m: -1.388}
  radius_m: 3.48
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [-0.223, -3.179, 0.0]
  gust_std_m_s: 0.851
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.02393, vel_std_m_s: 0.00832, att_std_rad: 0.00383, rate_std_rad_s: 0.00503}
  seed: 2018013752
