# flight 747 of campaign missions/campaign_random.yaml (seed 1). With each body's sense from the
# attractive field alone, the vehicle was led round the far side of a large merged body that
# reaches across its circle, at the braking's floor, and had not flown its lap by the time cap.
name: campaign_00747
start: {east_m: 0.0, north_m: 0.0}
altitude_m: 10.0
path:
  circle:
    centre: {east_m: 4.216, north_m: -26.732}
    radius_m: 5.828
    direction: counter-clockwise
field: {speed_m_s: 2.0, variant: default}
vehicle: {drag_per_s: 0.37, drag_quadratic_per_m: 0.022}
end: {laps: 1}
obstacles:
- name: o1
  centre: {east_m: 10.19, north_m: -18.403}
  radius_m: 0.675
- name: o2
  centre: {east_m: -3.625, north_m: -15.403}
  radius_m: 2.327
- name: o3
  centre: {east_m: -2.59, north_m: -24.522}
  radius_m: 3.06
- name: o4
  centre: {east_m: -2.754, north_m: -22.879}
  radius_m: 2.901
- name: o5
  centre: {east_m: 5.398, north_m: -16.826}
  radius_m: 1.624
- name: o6
  centre: {east_m: 7.885, north_m: -24.271}
  radius_m: 1.187
limits: {angle_max_deg: 30}
simulation:
  fidelity: paper
  autopilot: px4
  wind_ned_m_s: [-1.393, 1.617, 0.0]
  gust_std_m_s: 0.914
  gust_time_constant_s: 3.0
  sensor_noise: {pos_std_m: 0.00206, vel_std_m_s: 0.00745, att_std_rad: 0.00489, rate_std_rad_s: 0.00408}
  seed: 817899478
