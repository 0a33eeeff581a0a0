# `make up` (python -m services.launch [--profile all-in-one]): one machine runs everything.
# {router}, {robot}, {site}, {world}, {map}, {runs} are filled in by the launcher.
router: true
processes:
  - name: sim
    cmd: [-m, services.sim, run, --world, "{world}", --connect, "{router}", --robot, "{robot}",
          --set, "map_frame={map}"]
  - name: map_store
    cmd: [-m, services.map_store, serve, --map, "{map}", --state, "{runs}/mapstate", --connect, "{router}",
          --set, "site={site}"]
  - name: depth_capture
    cmd: [-m, services.depth_capture, --connect, "{router}", --robot, "{robot}", --set, driver=sim]
  - name: motor_gateway
    cmd: [-m, services.motor_gateway, --connect, "{router}", --robot, "{robot}"]
  - name: localiser
    cmd: [-m, services.localiser, serve, --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: planner
    cmd: [-m, services.planner, serve, --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: obstacle_watch
    cmd: [-m, services.obstacle_watch, --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: navigator
    cmd: [-m, services.navigator, --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: recorder
    cmd: [-m, services.recorder, record, --out, "{runs}/up-{time}.mcap", --connect, "{router}"]
