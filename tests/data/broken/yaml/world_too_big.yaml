name: broken
floor:
  outline: [[0, 0], [1.0e+4, 0], [1.0e+4, 1.0e+4], [0, 1.0e+4]]
walls:
  - {points: [[0, 0], [4, 0], [4, 3], [0, 3]], closed: true}
