# The site of `make demo`: the default world with a mission's actors. Actor times count from
# the simulator's actor clock, which the demo restarts when the robot has driven into the
# corridor (SimControl op restart_actors), so the encounters happen in front of the robot.
# - a person steps out of room B, crosses into the corridor and goes back (dynamic: clears
#   within 3 s of the robot stopping);
# - a box appears on the corridor route further on (static: stays; burnt into the map).
name: mission
base: default.yaml
actors:
  - type: person
    name: walker
    path: [[6.0, 2.6], [6.0, 0.45], [6.0, 2.6]]
    speed: 1.2
    start_time: 0.0
    before_start: absent
    after_end: absent
  - type: box
    name: parcel
    center: [8.6, 1.2]
    size: [0.3, 0.3, 0.4]
    appear_time: 3.0
