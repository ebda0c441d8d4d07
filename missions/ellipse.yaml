# yaml-language-server: $schema=flowpilot-mission.schema.json
name: ellipse
description: >
  An ellipse 36 m by 16 m, its major axis 30 deg east of north, flown clockwise; a pole inside it
  near the southern end of the major axis (its wall 1 m from the path) and one outside its
  south-eastern side (its wall 0.5 m from the path): both within the field's margin of the path.
start: {east_m: 0, north_m: 0}
altitude_m: 5
yaw_deg: 90
path:
  ellipse:
    centre: {east_m: 20, north_m: 5}
    semi_major_m: 18
    semi_minor_m: 8
    heading_deg: 30
    direction: clockwise
field:
  speed_m_s: 2.0
obstacles:
  - {name: end_pole, centre: {east_m: 12.0, north_m: -8.86}, radius_m: 1.0}
  - {name: side_pole, centre: {east_m: 28.23, north_m: 0.25}, radius_m: 1.0}
end: {laps: 2, action: hold}
