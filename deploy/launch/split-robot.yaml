# Split profile, robot laptop: `python -m services.launch --profile split-robot` from the
# repository root, after `python -m services.launch.secrets init` (deploy/README.md). The robot
# router (services.launch.router: deploy/zenoh/robot.json5 + certificates + the ACL generated
# from deploy/graph.yaml) listens over mutual TLS on tls/127.0.0.1:7447 for these services and on
# the link endpoint (--link, default tls/0.0.0.0:7448) for the offboard PC's router. Each service
# connects with its own certificate (deploy/secrets/clients/<user>.json5). Start split-offboard
# on the offboard PC.
# A split fleet (`secrets init --robots r1,r2,r3`): each robot laptop runs this with
# `--robot rN`; its router and services log in with rN's own certificates (`<user>@rN`,
# {login} below), which the other robots' routers do not know.
# For hardware instead of the simulator: drop `sim`, set depth_capture's driver and the motor
# gateway's serial port (override args below, or deploy/params.yaml). See deploy/README.md.
# The recorder keeps the robot's own recording (everything its router carries), so a lost
# link to the offboard PC loses nothing of depth, odometry and motor state.
nodes: [router, recorder, sim, depth_capture, motor_gateway, obstacle_watch]
client_config: "{secrets}/clients/{name}{login}.json5"
defaults:
  router: tls/127.0.0.1:7447
  link: tls/0.0.0.0:7448
override:
  router:
    cmd: [-m, services.launch.router, robot, --secrets, "{secrets}", --robot, "{robot}",
          --site, "{site}", --listen, "{router}", --listen, "{link}"]
