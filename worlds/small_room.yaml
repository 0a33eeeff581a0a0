# One small room with a crate and a desk the robot fits under: an exploration short enough for
# the test suite (`tests/integration/test_explore.py`). Metres; yaw in degrees.
name: small_room
floor:
  outline: [[0, 0], [3.2, 0], [3.2, 2.6], [0, 2.6]]
walls:
  - {name: outer, points: [[0, 0], [3.2, 0], [3.2, 2.6], [0, 2.6]], closed: true, thickness: 0.15, height: 2.4}
furniture:
  - {type: box, name: crate, center: [1.3, 1.85], size: [0.5, 0.4, 0.5], yaw_deg: 20}
  - {type: table, name: desk, center: [2.55, 2.15], size: [0.9, 0.5], height: 0.72}
start_pose: [0.7, 0.7, 0]
