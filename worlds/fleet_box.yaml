# The box scenario with two robots: r1 at the corridor's west end drives into the box that
# appears in the corridor (scenario_box.yaml); r2 waits in room B, whose door the box is next to.
name: fleet_box
base: scenario_box.yaml
robots:
  - {name: r1, start_pose: [1.0, 0.8, 0]}
  - {name: r2, start_pose: [6.5, 2.6, -90]}
