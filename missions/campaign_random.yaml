# A campaign of random layouts: `companion campaign missions/campaign_random.yaml --out out/random`.
# Every flight is drawn from this spec and the seed alone (flight i from the streams
# numpy.random.default_rng([seed, i, group]), one per group: layout, wind, noise, choices, seeds), so
# the same spec and seed give the same flights on any number of workers or a Dask cluster, and
# changing one group (field: [published] instead of [default]) keeps the layouts of the others.
# A range is [lo, hi] (uniform) or one number; a choice is one value or a list (uniform).
flights: 1000
seed: 1
layout:
  circle_distance_m: [20, 40]     # the circle's centre from the start (0, 0), on a random bearing
  circle_radius_m: [3, 10]
  direction: [counter-clockwise]  # counter-clockwise | clockwise, or both
  obstacle_count: [0, 10]         # whole numbers, inclusive
  obstacle_radius_m: [0.2, 4]     # centres uniform from the start to the circle's centre, as wide
                                  # as the circle + 2 m each side; overlapping and on the path
                                  # allowed; the wall stays 1 m or more from the start
  speed_m_s: 2.0                  # field.speed_m_s of every layout
  altitude_m: 10
  end: {laps: 1}                  # the mission's end (laps and/or time_s); a flight that has not
                                  # finished by 2 x its nominal duration + 30 s is stopped
  mission:                        # mission keys merged into every layout (see companion.mission)
    limits: {angle_max_deg: 30}
environment:
  wind_max_m_s: 5                 # horizontal, speed uniform in [0, 5] m/s, direction uniform
  gust_std_m_s: [0, 1]            # gust standard deviation per axis, m/s
  gust_time_constant_s: 3
  sensor_noise:                   # standard deviation of the noise on what the law measures
    pos_std_m: [0, 0.05]
    vel_std_m_s: [0, 0.05]
    att_std_rad: [0, 0.005]
    rate_std_rad_s: [0, 0.02]
  fidelity: [paper, autopilot]
  autopilot: [ardupilot, px4]     # in autopilot fidelity
  field: [default]                # default | published (the field exactly as published), or both
