# Scenario: a box appears in the corridor ahead of the robot and stays: stop, static after
# 3 s, patch, new map version, re-plan around it. Times count from the actors' clock.
name: scenario_box
base: default.yaml
actors:
  - type: box
    name: parcel
    center: [6.6, 0.95]
    size: [0.3, 0.3, 0.4]
    appear_time: 0.0
