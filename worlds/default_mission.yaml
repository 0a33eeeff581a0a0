# The default site with the actors of a mission: a person crossing the corridor and a box
# that appears on the main route (the corridor towards room C) after 20 s.
name: default_mission
base: default.yaml
actors:
  - type: person
    name: walker
    path: [[6.0, 3.2], [6.0, 0.8], [10.0, 0.8], [10.0, 3.2]]
    speed: 1.0
    start_time: 5.0
  - type: box
    name: parcel
    center: [8.5, 0.5]
    size: [0.4, 0.4, 0.4]
    appear_time: 20.0
