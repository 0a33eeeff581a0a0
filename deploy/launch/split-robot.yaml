# Split profile, robot laptop: `python -m services.launch --profile split-robot` from the
# repository root. The robot router (deploy/zenoh/robot.json5: authentication + ACL) listens on
# tcp/127.0.0.1:7447 for these services and on tcp/0.0.0.0:7448 for the offboard PC's router;
# keep the launcher's --router at the config's local endpoint. Each service logs in with its own
# user (deploy/zenoh/clients/<user>.json5). Start split-offboard on the offboard PC.
# For hardware instead of the simulator: drop `sim`, set depth_capture's driver and the motor
# gateway's serial port (see deploy/params.yaml). See deploy/README.md.
router: false # the router below uses robot.json5, not the launcher's plain router
processes:
  - name: router
    cmd: [-m, common.router, --config, deploy/zenoh/robot.json5]
  - name: sim
    cmd: [-m, services.sim, run, --world, "{world}", --config, deploy/zenoh/clients/sim.json5,
          --connect, "{router}", --robot, "{robot}"]
  - name: depth_capture
    cmd: [-m, services.depth_capture, --config, deploy/zenoh/clients/depth_capture.json5,
          --connect, "{router}", --robot, "{robot}", --set, driver=sim]
  - name: motor_gateway
    cmd: [-m, services.motor_gateway, --config, deploy/zenoh/clients/motor_gateway.json5,
          --connect, "{router}", --robot, "{robot}"]
  - name: obstacle_watch
    cmd: [-m, services.obstacle_watch, --config, deploy/zenoh/clients/obstacle_watch.json5,
          --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
