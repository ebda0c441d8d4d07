# flight 925 of campaign missions/campaign_random.yaml with seed: 5 (paper fidelity, 7 obstacles).
# o1, o4 and o5 are one body; o4 stands on the circle. The route the attractive field's way goes
# round the body's north side to the circle, and from the circle's foot the body's circulation
# draws it east along the body's south wall into a sink 4.5 m off the circle. Followed over the
# approach and a lap from the start (1.25 x 48 m), the route ran out of length on the detour just
# before the sink, so it crawled 17.6 s and nothing was flipped; the vehicle was held there until
# the time cap (0.67 laps). Followed a lap past where it reaches the circle, it crawls 50.0 s, and
# nudged it does not fly its lap; flipped, the route goes round the body's south side and crawls
# 13.4 s.
name: campaign_00925
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -21.474, north_m: 5.067}
    radius_m: 4.973
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -10.024, north_m: 8.962}
  radius_m: 3.839
- name: o2
  centre: {east_m: -11.646, north_m: -3.69}
  radius_m: 1.73
- name: o3
  centre: {east_m: -21.568, north_m: -1.032}
  radius_m: 0.476
- name: o4
  centre: {east_m: -19.645, north_m: 10.665}
  radius_m: 2.905
- name: o5
  centre: {east_m: -1.858, north_m: 5.748}
  radius_m: 3.019
- name: o6
  centre: {east_m: -5.866, north_m: -4.365}
  radius_m: 3.911
- name: o7
  centre: {east_m: -4.719, north_m: -6.018}
  radius_m: 3.787
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [0.519, 0.099, 0.0]
  gust_std_m_s: 0.807
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.02067, vel_std_m_s: 0.03259, att_std_rad: 0.0043, rate_std_rad_s: 0.01757}
  seed: 1121679897
