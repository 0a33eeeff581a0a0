# The default site with r2 parked in the corridor, facing r1 at the corridor's west end: a robot
# in another robot's way.
name: fleet_parked
base: default.yaml
robots:
  - {name: r1, start_pose: [1.0, 0.8, 0]}
  - {name: r2, start_pose: [4.5, 0.8, 180]}
