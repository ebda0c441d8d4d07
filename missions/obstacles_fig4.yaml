# Three virtual obstacles beside the approach to the circle of Sec. 6.2 (Fig. 4 and 7 of
# Rascon-Enriquez et al. 2020 show them but give no coordinates; these are placeholders to tune).
description: Sec. 6.2 obstacles, positions read off Fig. 4 approximately
obstacles:
  - {name: A, centre: {east_m: 10, north_m: 11}, radius_m: 2}
  - {name: B, centre: {east_m: 18, north_m: 10}, radius_m: 2}
  - {name: C, centre: {east_m: 27, north_m: 23}, radius_m: 2}
