# Filter profile of the CARMEN robots (Pioneer-class, SICK laser) for
# `python -m evaluation.localiser evaluate --params deploy/localiser/carmen.yaml`: their raw wheel
# odometry is much noisier than the simulated robot's (deploy/params.yaml). On Freiburg 079 the
# ODOM increments never go backwards: where the robot reverses (168 scans) they say it drove
# forwards as far, 0.2-0.25 m of error in one scan interval, for up to 20 scans in a row.
# alpha3 (translation noise from translation) = 0.6 lets the particles follow that; the
# laser keeps the estimate on the truth.
localiser:
  filter:
    max_range_m: 8.0
    robot_radius_m: 0.27
    random_inject_max: 0.0
    kld:
      min_particles: 1000
    noise:
      alpha1: 0.2
      alpha2: 0.05
      alpha3: 0.6
      alpha4: 0.02
