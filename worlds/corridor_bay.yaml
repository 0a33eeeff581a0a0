# A 1.2 m wide, 7 m long corridor (between the walls' faces) with a bay on its north side, for
# two robots meeting head-on: r1 at the corridor's west end, where it opens into a 3 x 3 m
# room, r2 at its dead east end, each facing the other. The bay (1.5 m wide, 1.1 m deep) is
# nearer r2's end. Metres; yaw in degrees.
name: corridor_bay
description: A 1.2 m corridor off a room, a dead end with a 1.5 x 1.1 m bay to step aside in.
floor:
  outline: [[-3.075, -0.975], [0.075, -0.975], [0.075, -0.075], [7.075, -0.075], [7.075, 1.275],
            [5.775, 1.275], [5.775, 2.375], [4.125, 2.375], [4.125, 1.275], [0.075, 1.275],
            [0.075, 2.175], [-3.075, 2.175]]
walls:
  # each wall line is its face moved out by half the thickness: 1.2 m between the faces
  - name: outer
    points: [[-3.075, -0.975], [0.075, -0.975], [0.075, -0.075], [7.075, -0.075], [7.075, 1.275],
             [5.775, 1.275], [5.775, 2.375], [4.125, 2.375], [4.125, 1.275], [0.075, 1.275],
             [0.075, 2.175], [-3.075, 2.175]]
    closed: true
    thickness: 0.15
    height: 2.6
furniture:
  # something for the localiser to see besides plain walls
  - {type: box, name: cabinet, center: [-2.7, 1.75], size: [0.5, 0.6, 1.0]}
  - {type: table, name: table, center: [-1.5, -0.2], size: [1.2, 0.7], height: 0.74}
  - {type: box, name: east_cabinet, center: [6.8, 0.15], size: [0.4, 0.3, 1.0]}
start_pose: [0.6, 0.6, 0]
robots:
  - {name: r1, start_pose: [0.6, 0.6, 0]}
  - {name: r2, start_pose: [6.4, 0.6, 180]}
