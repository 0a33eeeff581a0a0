# The default site with a fleet of three robots: r1 at the corridor's west end (the site's
# start pose), r2 in room B facing its door, r3 in the corridor's east part. Metres; yaw in
# degrees. Routes of tests/integration/test_fleet.py: r1 to room A, r2 out into the corridor,
# r3 to room C.
name: fleet
base: default.yaml
robots:
  - {name: r1, start_pose: [1.0, 0.8, 0]}
  - {name: r2, start_pose: [6.5, 2.6, -90]}
  - {name: r3, start_pose: [9.0, 0.8, 0]}
