# yaml-language-server: $schema=flowpilot-obstacles.schema.json
# Three virtual obstacles beside the approach to the circle of Sec. 6.2 (Rascon-Enriquez et al.
# 2020).  Fig. 4 and 7 show three obstacles near the straight approach from (0, 0) but give no
# coordinates; these positions, 3 to 4 m to either side of that approach, reproduce what Sec. 6.2
# reports (the same convergence as without obstacles, small humps in the speed error).
description: Sec. 6.2 obstacles, beside the approach from (0, 0) to the circle
obstacles:
  - {name: A, centre: {east_m: 4, north_m: 8}, radius_m: 2}
  - {name: B, centre: {east_m: 16, north_m: 8}, radius_m: 2}
  - {name: C, centre: {east_m: 22, north_m: 20}, radius_m: 2}
