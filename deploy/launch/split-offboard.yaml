# Split profile, offboard PC: `python -m services.launch --profile split-offboard` from the
# repository root. The offboard router (deploy/zenoh/offboard.json5: authentication + ACL) listens
# on tcp/127.0.0.1:7447 for these services and connects to the robot router at
# tcp/kinbot-robot.local:7448 (edit `connect` in offboard.json5 for another address). Each
# service logs in with its own user (deploy/zenoh/clients/<user>.json5); only the navigator may
# publish motor commands. Start split-robot on the robot laptop. See deploy/README.md.
# Needs on nodes of the other machine (the navigator's motor gateway) are not waited for here.
nodes: [router, recorder, map_store, localiser, planner, navigator, console]
client_config: deploy/zenoh/clients/{name}.json5
override:
  router:
    cmd: [-m, common.router, --config, deploy/zenoh/offboard.json5]
