map_store:
  robot_radius_m: wide
