# Two small rooms through a 0.9 m doorway, a crate in one and a desk in the other: an
# exploration short enough for the test suite (`tests/integration/test_explore.py`). Metres;
# yaw in degrees.
name: two_rooms
floor:
  outline: [[0, 0], [4.2, 0], [4.2, 2.6], [0, 2.6]]
walls:
  - {name: outer, points: [[0, 0], [4.2, 0], [4.2, 2.6], [0, 2.6]], closed: true, thickness: 0.15, height: 2.4}
  - {name: middle, points: [[2.5, 0], [2.5, 2.6]], thickness: 0.1, height: 2.4}
doorways:
  - {at: [2.5, 1.0], width: 0.9}
furniture:
  - {type: box, name: crate, center: [1.3, 1.95], size: [0.5, 0.4, 0.5], yaw_deg: 20}
  - {type: table, name: desk, center: [3.5, 2.15], size: [0.9, 0.5], height: 0.72}
start_pose: [0.7, 0.7, 0]
