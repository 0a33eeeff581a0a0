# An office floor with a loop: a ring corridor around a core of two offices, offices on the
# north side, a ceiling. Metres; yaw in degrees.
name: office_loop
floor:
  outline: [[0, 0], [14, 0], [14, 10], [0, 10]]
  ceiling_height: 2.7
walls:
  - {name: outer, points: [[0, 0], [14, 0], [14, 10], [0, 10]], closed: true, thickness: 0.2, height: 2.7}
  - {name: core, points: [[3, 2.5], [11, 2.5], [11, 6.5], [3, 6.5]], closed: true, height: 2.7}
  - {name: core_split, points: [[7, 2.5], [7, 6.5]], height: 2.7}
  - {name: north_offices, points: [[0, 8.2], [14, 8.2]], height: 2.7}
  - {name: north_split, points: [[7, 8.2], [7, 10]], height: 2.7}
doorways:
  - {name: core_w, at: [5.0, 2.5], width: 0.9, lintel_height: 2.1}
  - {name: core_e, at: [9.0, 6.5], width: 0.9, lintel_height: 2.1}
  - {name: north_w, at: [3.5, 8.2], width: 0.9, lintel_height: 2.1}
  - {name: north_e, at: [10.5, 8.2], width: 0.9, lintel_height: 2.1}
furniture:
  - {type: table, name: desk_w, center: [4.5, 5.7], size: [1.6, 0.8], height: 0.72}
  - {type: table, name: desk_e, center: [9.5, 3.3], size: [1.6, 0.8], height: 0.72}
  - {type: box, name: filing_w, center: [6.6, 3.2], size: [0.5, 0.8, 1.2]}
  - {type: box, name: filing_e, center: [7.4, 5.8], size: [0.5, 0.8, 1.2]}
  - {type: cylinder, name: pillar_sw, center: [1.3, 1.3], radius: 0.2, height: 2.7}
  - {type: cylinder, name: pillar_ne, center: [12.7, 7.2], radius: 0.2, height: 2.7}
  - {type: cylinder, name: plant, center: [13.3, 0.6], radius: 0.25, height: 1.2}
  - {type: table, name: meeting, center: [3.5, 9.1], size: [2.0, 1.0], height: 0.74}
  - {type: box, name: sofa, center: [11.5, 9.55], size: [2.0, 0.7, 0.45]}
  - {type: box, name: printer, center: [12.8, 4.5], size: [0.6, 0.7, 1.0]}
start_pose: [1.0, 4.5, 90]
actors:
  - type: person
    name: loop_walker
    path: [[1.2, 1.2], [12.8, 1.2], [12.8, 7.4], [1.2, 7.4]]
    speed: 0.8
    loop: true
    start_time: 0
