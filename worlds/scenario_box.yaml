# Scenario: a box appears in the corridor ahead of the robot and stays: stop, static after
# 3 s, patch, new map version, re-plan around it. Times count from the actors' clock.
# The box overlaps the 0.40 m-wide robot on the corridor's centre line (y = 0.8) by 5 cm and
# leaves a 0.875 m gap to the south wall: room for the planner's 0.30 m clearance on both
# sides plus the patch's margin and the pose's error.
name: scenario_box
base: default.yaml
actors:
  - type: box
    name: parcel
    center: [6.6, 1.1]
    size: [0.3, 0.3, 0.4]
    appear_time: 0.0
