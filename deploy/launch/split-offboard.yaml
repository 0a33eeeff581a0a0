# Split profile, offboard PC: `python -m services.launch --profile split-offboard` from the
# repository root. The offboard router (deploy/zenoh/offboard.json5: authentication + ACL) listens
# on tcp/127.0.0.1:7447 for these services and connects to the robot router at
# tcp/kinbot-robot.local:7448 (edit `connect` in offboard.json5 for another address). Each
# service logs in with its own user (deploy/zenoh/clients/<user>.json5); only the navigator may
# publish motor commands. Start split-robot on the robot laptop. See deploy/README.md.
router: false # the router below uses offboard.json5, not the launcher's plain router
processes:
  - name: router
    cmd: [-m, common.router, --config, deploy/zenoh/offboard.json5]
  - name: map_store
    cmd: [-m, services.map_store, serve, --map, "{map}", --config, deploy/zenoh/clients/map_store.json5,
          --connect, "{router}", --set, "site={site}"]
  - name: localiser
    cmd: [-m, services.localiser, serve, --config, deploy/zenoh/clients/localiser.json5,
          --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: planner
    cmd: [-m, services.planner, serve, --config, deploy/zenoh/clients/planner.json5,
          --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: navigator
    cmd: [-m, services.navigator, --config, deploy/zenoh/clients/navigator.json5,
          --connect, "{router}", --robot, "{robot}", --set, "site={site}"]
  - name: recorder
    cmd: [-m, services.recorder, record, --out, "{runs}/up-{time}.mcap",
          --config, deploy/zenoh/clients/recorder.json5, --connect, "{router}"]
