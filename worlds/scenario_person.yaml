# Scenario: a person steps out of room B into the corridor and back; the robot must wait
# and resume without a map patch. Times count from the actors' clock (restarted by the test).
name: scenario_person
base: default.yaml
actors:
  - type: person
    name: walker
    path: [[6.0, 2.6], [6.0, 0.45], [6.0, 2.6]]
    speed: 1.2
    start_time: 0.0
    before_start: absent
    after_end: absent
