# Split profile, offboard PC: `python -m services.launch --profile split-offboard` from the
# repository root, after the secrets are in place (deploy/README.md). The offboard router
# (services.launch.router: deploy/zenoh/offboard.json5 + certificates + the generated ACL) listens
# over mutual TLS on tls/127.0.0.1:7447 for these services and connects to the robot router at
# the link endpoint (--link, default tls/kinbot-robot.local:7448; the robot's certificate must
# name that address). Each service connects with its own certificate; only the navigator may
# publish motor commands. Start split-robot on the robot laptop.
# A split fleet: `--robots r1,r2,r3 --link r1=tls/HOST1:7448,r2=...`, one link endpoint per
# robot router ({links}); the per-robot nodes (localiser, navigator) run once per robot.
# Needs on nodes of the other machine (the navigator's motor gateway) are not waited for here.
# The recorder here records what crosses the link, less the robot's depth images (4.6 MB/s raw
# at 30 Hz, recorded by the robot's own recorder): no node here takes depth, so the link carries
# none (a Foxglove bridge started here would ask for it).
nodes: [router, recorder, map_store, localiser, planner, navigator, console]
client_config: "{secrets}/clients/{name}.json5"
defaults:
  router: tls/127.0.0.1:7447
  link: tls/kinbot-robot.local:7448
override:
  recorder:
    drops: ["kinbot/sim/{robot}/depth", "kinbot/{robot}/depth"]
  router:
    cmd: [-m, services.launch.router, offboard, --secrets, "{secrets}", --robot, "{robot}",
          --robots, "{robots}", --site, "{site}", --listen, "{router}", --link, "{links}"]
