# Split profile, robot laptop: `python -m services.launch --profile split-robot` from the
# repository root. The robot router (deploy/zenoh/robot.json5: authentication + ACL) listens on
# tcp/127.0.0.1:7447 for these services and on tcp/0.0.0.0:7448 for the offboard PC's router;
# keep the launcher's --router at the config's local endpoint. Each service logs in with its own
# user (deploy/zenoh/clients/<user>.json5). Start split-offboard on the offboard PC.
# For hardware instead of the simulator: drop `sim`, set depth_capture's driver and the motor
# gateway's serial port (override args below, or deploy/params.yaml). See deploy/README.md.
# The recorder keeps the robot's own recording (everything its router carries), so a lost
# link to the offboard PC loses nothing of depth, odometry and motor state.
nodes: [router, recorder, sim, depth_capture, motor_gateway, obstacle_watch]
client_config: deploy/zenoh/clients/{name}.json5
override:
  router:
    cmd: [-m, common.router, --config, deploy/zenoh/robot.json5]
