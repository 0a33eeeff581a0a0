# The process graph: every node of kinbot, its command, the keys it publishes / subscribes to /
# queries / answers (key -> schema), and the nodes that must be ready before it starts.
# Launch profiles (deploy/launch/<profile>.yaml) pick nodes from here and add per-profile
# arguments; `make up`, `make demo`, the simulator evaluation, the scenario tests and the README's
# key table all come from this one file (services/launch/graph.py).
#
# In commands: {router} {robot} {site} {world} {map} {recording} are filled by the launcher;
# {state} is the run's state folder (the map store's patches, the localiser's last pose, the
# navigator's goal).
# Keys: {robot} and {site} as above. A node is ready when it holds kinbot/<robot>/health/<name>
# (`ready: health`, the default) or, for the router, when its port accepts connections.
# `events:` lists outputs that appear only when something happens (an obstacle, a patch): the
# recorded-run contract test looks for them in the box scenario, the others in every run.
# `watches:` lists the liveliness tokens (health keys) a node follows.
# `drops:` (the recorder) lists keys it subscribes to but does not record by default: the
# simulator's raw depth, which depth capture republishes as kinbot/{robot}/depth (recorded).
# `thins:` (the recorder) keeps at most so many samples a second of each key under an
# expression: depth, stored losslessly, at 10 Hz keeps a robot's recording near 0.26 MB/s
# (30 Hz takes ~0.7 MB/s; the scan, the obstacle events and every other key stay at their
# full rate).
# `input_hz:` caps the inputs a node takes (key -> at most so many a second): zenoh drops the rest
# as they arrive, before the node's Python sees them. The map store, the planner, the explorer
# and the console draw on the pose (and the console on the obstacle events) at 5 Hz; the
# localiser publishes ~23 a second for the navigator, the obstacle watch and the recorder.
# `python -m services.launch --record-all` (`make up RECORD_ALL=1`) records them too, and
# every sample of what is thinned.
# `stop_s` is the stop budget: SIGTERM, then SIGKILL after that long.
# Zenoh's shared memory is on for the nodes a DepthFrame passes through (in or out, or everything:
# the recorder) and off for the others: its watchdog threads wake ~50 times a second.
# `nice` lowers a node's scheduling priority: on a busy laptop (and while everything starts)
# the control path — camera, obstacle watch, localiser, navigator, wheels — goes first, the
# operator's page and the recorder (which queues) after.
# `per: robot` nodes run once per robot of a fleet (`--robots r1,r2,r3`, `make up ROBOTS=3`), as
# `<node>@<robot>` on that robot's keys; the others run once for the site (their health token
# and stats on the first robot's keys), with their `fleet:` arguments when there is more than
# one robot ({robots}: the names as a JSON list). A `per: robot` node's `fleet:` arguments may
# name {peers}, the other robots (a JSON list), and its keys {peer}: each other robot's key.
# One robot: every node once, by its own name.
# The split routers' ACL is generated from these declarations (services/launch/acl.py): a
# user may put only what its node produces, subscribe to its inputs, answer what it answers,
# query what it queries and watch what it watches; an undeclared key is denied.

# Keys with more than one producer, on purpose (every other key has exactly one).
shared:
  # the planner's plan of a goal (and its re-plan on a new map); the navigator's re-plans
  kinbot/{robot}/path: [planner, navigator]
  # the obstacle watch's pause goes straight to the gateway, not through the navigator
  kinbot/{robot}/motor/cmd: [navigator, obstacle_watch]
  # people set goals, re-localise and stop the robot with their tools or from the console's page
  kinbot/{robot}/pose/global: [console, operator]
  kinbot/{robot}/stop: [console, operator]
  # a prebuilt map's localiser and map store, or, while exploring, the mapper (never both in
  # one profile: deploy/launch/explore.yaml runs the mapper instead)
  kinbot/{robot}/pose: [localiser, mapper]
  kinbot/site/{site}/map: [map_store, mapper]
  kinbot/site/{site}/map/version: [map_store, mapper]
  kinbot/site/{site}/map/patch: [map_store, mapper]
  # the explorer's frontier goals
  kinbot/{robot}/goal: [console, operator, explorer]

nodes:
  router:
    cmd: [-m, common.router, --listen, "{router}"]
    ready: listening
    stop_s: 3

  recorder:
    cmd: [-m, services.recorder, record, --out, "{recording}"]
    needs: [router]
    subscribes: {"kinbot/**": "*"}
    drops: ["kinbot/sim/{robot}/depth"]
    thins: {"kinbot/*/depth": 10}
    nice: 2
    stop_s: 12
    stops_last: true

  sim:
    cmd: [-m, services.sim, run, --world, "{world}", --set, "map_frame={map}"]
    fleet: [--set, "robots={robots}"]
    needs: [router]
    publishes:
      kinbot/sim/{robot}/depth: DepthFrame
      kinbot/sim/{robot}/truth: Truth
      kinbot/sim/{robot}/serial: SerialPort
    events:
      kinbot/sim/{robot}/collision: Collision
    answers:
      kinbot/sim/{robot}/serial: SerialPort
    subscribes:
      kinbot/sim/{robot}/control: SimControl

  map_store:
    cmd: [-m, services.map_store, serve, --map, "{map}", --state, "{state}/map", --set, "site={site}"]
    # a fleet's: follows every robot's pose, so that no patch lands on a robot
    fleet: [--set, "robots={robots}"]
    needs: [router]
    publishes:
      kinbot/site/{site}/map/version: MapVersion
    answers:
      kinbot/site/{site}/map: Map
      kinbot/site/{site}/map/patch: PatchReply
    subscribes:
      kinbot/{robot}/pose: PoseEstimate
    input_hz: {"kinbot/{robot}/pose": 5}

  depth_capture:
    per: robot
    cmd: [-m, services.depth_capture, --set, driver=sim]
    needs: [sim]
    subscribes:
      kinbot/sim/{robot}/depth: DepthFrame
      # at rest (no goal, wheels still) it passes on idle_rate_hz frames, not every one
      kinbot/{robot}/nav/state: NavState
      kinbot/{robot}/motor/state: MotorState
    publishes:
      kinbot/{robot}/depth: DepthFrame
      kinbot/{robot}/scan: RangeScan

  motor_gateway:
    per: robot
    cmd: [-m, services.motor_gateway]
    needs: [sim]
    subscribes:
      kinbot/{robot}/motor/cmd: MotionCommand
      kinbot/{robot}/stop: OperatorStop
      # the navigator's heartbeat: silent for navigator_silence_s while moving → stop
      kinbot/{robot}/nav/state: NavState
    queries:
      kinbot/sim/{robot}/serial: SerialPort
    publishes:
      kinbot/{robot}/motor/state: MotorState
      kinbot/{robot}/odom: Odometry
    answers:
      kinbot/{robot}/motor/state: MotorState
    watches: ["kinbot/{robot}/health/navigator"]

  localiser:
    # resumes from its last pose after a crash (state_dir)
    per: robot
    cmd: [-m, services.localiser, serve, --set, "site={site}", --set, "state_dir={state}/localiser"]
    # a fleet's: leaves out the beams that end on another robot (not in the map it matches)
    fleet: [--set, "peers={peers}"]
    needs: [map_store]
    queries:
      kinbot/site/{site}/map: Map
    subscribes:
      kinbot/site/{site}/map/version: MapVersion
      kinbot/{robot}/odom: Odometry
      kinbot/{robot}/scan: RangeScan
      kinbot/{robot}/pose/hint: PoseHint
      kinbot/{robot}/pose/global: LocaliseGlobal
      kinbot/{peer}/pose: PoseEstimate
    input_hz: {"kinbot/{peer}/pose": 5}
    publishes:
      kinbot/{robot}/pose: PoseEstimate
    answers:
      kinbot/{robot}/pose: PoseEstimate

  planner:
    cmd: [-m, services.planner, serve, --set, "site={site}"]
    fleet: [--set, "robots={robots}"]
    needs: [map_store]
    queries:
      kinbot/site/{site}/map: Map
      kinbot/{robot}/pose: PoseEstimate
    subscribes:
      kinbot/site/{site}/map/version: MapVersion
      kinbot/{robot}/goal: Goal
      kinbot/{robot}/pose: PoseEstimate
      # a fleet's give-way rule: which robots drive, and the paths they drive
      kinbot/{robot}/nav/state: NavState
      kinbot/{robot}/path: Path
    input_hz: {"kinbot/{robot}/pose": 5}
    publishes:
      kinbot/{robot}/path: Path
    answers:
      kinbot/site/{site}/plan: Path

  obstacle_watch:
    per: robot
    cmd: [-m, services.obstacle_watch, --set, "site={site}"]
    needs: [depth_capture]
    subscribes:
      kinbot/{robot}/depth: DepthFrame
      kinbot/{robot}/path: Path
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/odom: Odometry
      kinbot/{robot}/motor/state: MotorState
      kinbot/{robot}/motor/cmd: MotionCommand
    publishes:
      kinbot/{robot}/obstacle: ObstacleEvent
    events:
      kinbot/{robot}/motor/cmd: MotionCommand
    queries:
      kinbot/site/{site}/map/patch: PatchReply

  navigator:
    # resumes its goal after a crash (state_dir)
    per: robot
    cmd: [-m, services.navigator, --set, "site={site}", --set, "state_dir={state}/navigator"]
    needs: [planner, localiser, motor_gateway, obstacle_watch]
    subscribes:
      kinbot/{robot}/goal: Goal
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/path: Path
      kinbot/{robot}/obstacle: ObstacleEvent
      kinbot/{robot}/motor/state: MotorState
      kinbot/site/{site}/map/version: MapVersion
    queries:
      kinbot/site/{site}/plan: Path
    publishes:
      kinbot/{robot}/motor/cmd: MotionCommand
      kinbot/{robot}/nav/state: NavState
      kinbot/{robot}/path: Path
    answers:
      kinbot/{robot}/nav/state: NavState

  mapper:
    # online SLAM (services/mapper): the corrected pose and the growing map on the site's keys
    per: robot
    cmd: [-m, services.mapper, serve, --set, "site={site}"]
    needs: [depth_capture, motor_gateway]
    subscribes:
      kinbot/{robot}/scan: RangeScan
      kinbot/{robot}/odom: Odometry
    publishes:
      kinbot/{robot}/pose: PoseEstimate
      kinbot/site/{site}/map/version: MapVersion
    answers:
      kinbot/{robot}/pose: PoseEstimate
      kinbot/site/{site}/map: Map
      kinbot/site/{site}/map/patch: PatchReply

  explorer:
    # goals to the nearest reachable frontier until none is left (services/explorer)
    per: robot
    cmd: [-m, services.explorer, --set, "site={site}"]
    needs: [navigator, mapper]
    queries:
      kinbot/site/{site}/map: Map
    subscribes:
      kinbot/site/{site}/map/version: MapVersion
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/nav/state: NavState
    input_hz: {"kinbot/{robot}/pose": 5}
    publishes:
      kinbot/{robot}/explore/state: ExploreState
    events:
      kinbot/{robot}/goal: Goal
    answers:
      kinbot/{robot}/explore/state: ExploreState

  console:
    # the web page of the robot (services/console); its buttons send what an operator sends
    cmd: [-m, services.console, --set, "site={site}"]
    # a fleet's: a page per robot (/?robot=r2), each drawing the others where they are
    fleet: [--set, "robots={robots}"]
    needs: [router]
    nice: 5
    queries:
      kinbot/site/{site}/map: Map
      kinbot/{robot}/*/stats: "*"
    subscribes:
      kinbot/site/{site}/map/version: MapVersion
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/path: Path
      kinbot/{robot}/nav/state: NavState
      kinbot/{robot}/obstacle: ObstacleEvent
    input_hz: {"kinbot/{robot}/pose": 5, "kinbot/{robot}/obstacle": 5}
    events:
      kinbot/{robot}/goal: Goal
      kinbot/{robot}/pose/global: LocaliseGlobal
      kinbot/{robot}/stop: OperatorStop
    watches: ["kinbot/{robot}/health/*"]

  # the Foxglove app's WebSocket server on 127.0.0.1:8765 (optional: make up FOXGLOVE=1)
  foxglove_bridge:
    cmd: [-m, services.foxglove_bridge, serve, --set, "site={site}"]
    needs: [router]
    nice: 5
    subscribes:
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/odom: Odometry
      kinbot/{robot}/path: Path
      kinbot/{robot}/depth: DepthFrame
      kinbot/{robot}/obstacle: ObstacleEvent
      kinbot/{robot}/nav/state: NavState
      kinbot/site/{site}/map/version: MapVersion
    queries:
      kinbot/site/{site}/map: Map

  # people and their tools (the zenoh CLI, `make goal`, the demo's orchestrator, the launcher's
  # readiness checks): not started. They read everything, ask the read-only queryables, and
  # put only these events
  operator:
    external: true
    subscribes: {"kinbot/**": "*"}
    watches: ["kinbot/**"]
    queries:
      kinbot/{robot}/*/stats: "*"
      kinbot/site/{site}/map: Map
      kinbot/site/{site}/plan: Path
      kinbot/{robot}/pose: PoseEstimate
      kinbot/{robot}/motor/state: MotorState
      kinbot/{robot}/nav/state: NavState
    events:
      kinbot/{robot}/goal: Goal
      kinbot/{robot}/pose/hint: PoseHint
      kinbot/{robot}/pose/global: LocaliseGlobal
      kinbot/{robot}/stop: OperatorStop
      kinbot/sim/{robot}/control: SimControl
