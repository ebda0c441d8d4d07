# flight 124 of campaign missions/campaign_random.yaml (seed 1). With the path's direction as every
# body's sense it was held for good beside a merged body outside the circle, round which the
# attractive field turns against the path's direction.
name: campaign_00124
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: -28.687, north_m: 10.984}
    radius_m: 6.846
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: -17.261, north_m: 6.477}
  radius_m: 3.516
- name: o2
  centre: {east_m: -20.884, north_m: 11.984}
  radius_m: 0.671
- name: o3
  centre: {east_m: -18.295, north_m: -1.034}
  radius_m: 1.943
- name: o4
  centre: {east_m: -12.279, north_m: 9.85}
  radius_m: 0.75
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [0.629, 1.047, 0.0]
  gust_std_m_s: 0.354
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.01193, vel_std_m_s: 0.02913, att_std_rad: 0.00085, rate_std_rad_s: 0.01998}
  seed: 1222985127
