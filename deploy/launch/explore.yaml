# `make explore` (python -m evaluation.explore): the robot maps a site it has no map of. The
# mapper takes the localiser's place on the pose key and the map store's on the site's map keys
# (one owner of the growing map, so the planner, the navigator and the obstacle watch follow
# it as they follow a stored map); the explorer sends the navigator to frontiers. The map
# folder is written at the end, and the map store serves it in the other profiles.
nodes: [router, recorder, sim, depth_capture, motor_gateway, mapper, planner, obstacle_watch,
        navigator, explorer]
override:
  # no map frame: the map being built is the first odometry pose's frame; truth stays in the world's
  sim:
    cmd: [-m, services.sim, run, --world, "{world}", --connect, "{router}", --robot, "{robot}"]
  # the mapper's fields of the scan: the floor's reach and the obstacles to robot height
  depth_capture:
    args: [--set, scan_map_fields=true]
  # every depth frame recorded: the 3-D map is integrated from them after the run
  recorder:
    thins: {}
