# A cluttered storeroom: tables, stools, boxes and bins, narrow gaps, one table wide enough to
# drive under. Metres; yaw in degrees.
name: cluttered
floor:
  outline: [[0, 0], [8, 0], [8, 6], [3, 6], [3, 4.5], [0, 4.5]]
walls:
  - {name: outer, points: [[0, 0], [8, 0], [8, 6], [3, 6], [3, 4.5], [0, 4.5]], closed: true, thickness: 0.15, height: 2.4}
furniture:
  - {type: table, name: wide_table, center: [2.0, 2.2], size: [1.8, 1.2], height: 0.75}
  - {type: table, name: stool1, center: [4.0, 1.0], size: [0.4, 0.4], height: 0.45, leg_size: 0.04}
  - {type: table, name: stool2, center: [4.7, 1.6], size: [0.4, 0.4], height: 0.45, leg_size: 0.04}
  - {type: box, name: box1, center: [6.5, 1.0], size: [0.6, 0.6, 0.5], yaw_deg: 15}
  - {type: box, name: box2, center: [6.6, 2.3], size: [0.8, 0.5, 0.9], yaw_deg: -30}
  - {type: box, name: box3, center: [5.2, 3.4], size: [0.5, 0.5, 0.3], yaw_deg: 45}
  - {type: box, name: low_bench, center: [1.5, 3.9], size: [1.6, 0.4, 0.2]}
  - {type: box, name: high_shelf, center: [7.6, 4.2], size: [0.35, 1.6, 0.6], z: 0.9}
  - {type: cylinder, name: bin1, center: [3.3, 3.5], radius: 0.18, height: 0.5}
  - {type: cylinder, name: bin2, center: [5.8, 5.2], radius: 0.25, height: 0.8}
  - {type: cylinder, name: post, center: [4.5, 4.8], radius: 0.1, height: 2.4}
  - {type: table, name: bench_table, center: [6.0, 4.3], size: [1.2, 0.6], height: 0.7}
start_pose: [0.6, 0.6, 0]
