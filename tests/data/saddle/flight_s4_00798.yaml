# flight 798 of campaign missions/campaign_random.yaml with seed: 4 (paper fidelity, 10
# obstacles, one merged body). The route the attractive field's way stands at saddles for most of
# its crawl (68.2 s; nudged, 10.0 s); flipped, it crawls 49.0 s (26.6 s nudged), each followed a
# lap past where it reaches the circle (over the approach and a lap counted from the start, the
# nudged routes crawled 7.2 and 15.4 s). Refused where the nudged route crawled any longer, or
# where it crawled 10 s longer over the longer route, the flip was not kept and the vehicle
# collided (0.05 m into a wall).
name: campaign_00798
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -9.95, north_m: 24.196}
    radius_m: 3.986
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 1.491, north_m: 4.322}
  radius_m: 3.326
- name: o2
  centre: {east_m: -3.378, north_m: 14.426}
  radius_m: 1.418
- name: o3
  centre: {east_m: -4.546, north_m: -1.484}
  radius_m: 3.488
- name: o4
  centre: {east_m: -5.425, north_m: 17.124}
  radius_m: 1.553
- name: o5
  centre: {east_m: -8.313, north_m: 7.875}
  radius_m: 2.912
- name: o6
  centre: {east_m: -1.723, north_m: 11.063}
  radius_m: 3.424
- name: o7
  centre: {east_m: -6.801, north_m: 13.107}
  radius_m: 3.882
- name: o8
  centre: {east_m: -2.638, north_m: 3.155}
  radius_m: 1.372
- name: o9
  centre: {east_m: -12.789, north_m: 19.573}
  radius_m: 2.63
- name: o10
  centre: {east_m: -7.597, north_m: 21.536}
  radius_m: 0.867
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [-2.57, -0.719, 0.0]
  gust_std_m_s: 0.402
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.04603, vel_std_m_s: 0.03697, att_std_rad: 0.00451, rate_std_rad_s: 0.00117}
  seed: 141591793
