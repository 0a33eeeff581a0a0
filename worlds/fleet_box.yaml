# The box scenario with two robots: r1 in the corridor drives east into the box that is there
# from the start (scenario_box.yaml); r2 waits in room A, facing its door, and follows later.
name: fleet_box
base: scenario_box.yaml
robots:
  - {name: r1, start_pose: [4.5, 0.8, 0]}
  - {name: r2, start_pose: [2.0, 2.6, -90]}
