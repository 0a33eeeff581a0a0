name: broken
floor:
  outline: [[0, 0], [4, 0], [4, 3], [0, 3]]
walls:
  - {points: [[0, 0], [4, 0], [4, 3], [0, 3]], closed: true, thickness: -1}
