# A campaign of your own site: the mission file flown from random starts, in random wind, gusts and
# noise: `companion campaign missions/campaign_site.yaml --out out/site`.
# Each flight is the mission file with its start moved and a simulation: section added; every
# failure is saved as such a file in the output's failures/ folder, which
# `companion simulate FILE` replays exactly.
flights: 200
seed: 7
mission: paper_experiment.yaml    # relative to this file
start:                            # one of:
  radius_m: 3                     #   uniform in a disc of 3 m about the mission's start
  # box: {east_m: [-5, 5], north_m: [-2, 2]}   # or uniform offsets in a box, metres
environment:
  wind_max_m_s: 3
  gust_std_m_s: [0, 0.5]
  gust_time_constant_s: 3
  sensor_noise: {pos_std_m: 0.02, vel_std_m_s: 0.03, att_std_rad: 0.002, rate_std_rad_s: 0.01}
  fidelity: autopilot
  autopilot: [ardupilot, px4]
  # field: [default, published]   # absent: the mission's own field.variant
