# The default site, after the thesis' test site: three rooms off a long plain corridor,
# about 80 m^2 inside the outline. Metres; yaw in degrees.
name: default
description: Three rooms (A, B, C) north of a 12 m corridor; A and B share a door.
floor:
  outline: [[0, 0], [12, 0], [12, 6.6], [0, 6.6]]
walls:
  - name: outer
    points: [[0, 0], [12, 0], [12, 6.6], [0, 6.6]]
    closed: true
    thickness: 0.15
    height: 2.6
  - name: corridor_north
    points: [[0, 1.6], [12, 1.6]]
    height: 2.6
  - name: ab
    points: [[4, 1.6], [4, 6.6]]
    height: 2.6
  - name: bc
    points: [[8, 1.6], [8, 6.6]]
    height: 2.6
doorways:
  - {name: door_a, at: [2.0, 1.6], width: 0.9, lintel_height: 2.0}
  - {name: door_b, at: [6.0, 1.6], width: 0.9, lintel_height: 2.0}
  - {name: door_c, at: [10.0, 1.6], width: 1.0, lintel_height: 2.0}
  - {name: door_ab, at: [4.0, 4.8], width: 0.8, lintel_height: 2.0}
furniture:
  # room A
  - {type: table, name: meeting_table, center: [2.0, 4.4], size: [1.6, 0.9], height: 0.74}
  - {type: box, name: cabinet, center: [0.45, 5.8], size: [0.5, 1.2, 1.0]}
  - {type: box, name: sofa, center: [2.6, 6.15], size: [1.6, 0.7, 0.45]}
  # room B
  - {type: table, name: desk, center: [6.0, 5.95], size: [1.8, 0.8], height: 0.72}
  - {type: box, name: wall_shelf, center: [7.75, 3.6], size: [1.0, 0.3, 0.8], yaw_deg: 90, z: 0.5}
  - {type: table, name: stool, center: [5.2, 3.0], size: [0.45, 0.45], height: 0.45, leg_size: 0.04}
  - {type: cylinder, name: bin, center: [4.4, 2.05], radius: 0.2, height: 0.6}
  # room C
  - {type: box, name: bed, center: [11.0, 5.5], size: [1.9, 1.4, 0.5]}
  - {type: cylinder, name: column, center: [9.0, 4.2], radius: 0.15, height: 2.6}
  - {type: box, name: crate, center: [11.5, 2.3], size: [0.6, 0.6, 0.6], yaw_deg: 20}
start_pose: [1.0, 0.8, 0]
