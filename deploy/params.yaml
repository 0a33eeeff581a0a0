# Parameters of every service, one block each; units in the names. A service refuses unknown
# keys. Override one key on the command line with `--set key=value`.

recorder:
  keys: "kinbot/**"
  flush_interval_s: 1.0
  chunk_size_bytes: 4194304
  compression: zstd
  stop_drain_s: 2.0
  max_queued_bytes: 268435456
  max_keys: 4096
  exclude: []  # key expressions not recorded; the launcher passes the graph's `drops`
  pack_depth: true  # depth images stored losslessly compressed (common/depthpack.py)
  # key expression -> most samples/s kept per key. Depth at 30 Hz costs ~0.6 MB/s however it is
  # coded losslessly (the sensor's noise; `make bench` gives the floor); {"kinbot/*/depth": 10}
  # keeps every third frame and the recording under 0.3 MB/s
  rate_limits: {}

localiser:
  site: lab
  seed: 0
  pose_rate_hz: 12.0
  idle_after_s: 1.0
  rest_pose_rate_hz: 2.0  # wheels still for rest_after_s: the (unchanged) pose this often
  rest_after_s: 1.0
  odom_max_gap_s: 0.25
  odom_wait_s: 0.1
  stale_scan_s: 0.5
  odom_jump_m: 0.5
  blind_after_s: 3.0
  map_timeout_s: 2.0
  map_retry_s: 1.0
  state_dir: ""
  save_rate_hz: 2.0
  resume_max_age_s: 60.0
  resume_std_xy_m: 0.1
  resume_std_deg: 3.0
  filter:
    max_range_m: 5.5
    robot_radius_m: 0.27
    # no random particles while tracking: an unmapped box filling the narrow view must not
    # pull the estimate to a wall elsewhere; recovery runs only once the robot is lost
    random_inject_max: 0.0

obstacle_watch:
  site: lab
  robot_width_m: 0.40
  width_margin_m: 0.03
  robot_height_m: 0.28
  height_margin_m: 0.05
  floor_margin_m: 0.02
  floor_noise_per_m2: 0.0015
  floor_residual_sigmas: 3.0
  floor_refit: true
  floor_refit_period_s: 0.2
  floor_refit_tolerance_m: 0.005
  persist_frames: 3
  range_m: 5.5
  no_path_lookahead_m: 1.0
  stop_distance_m: 0.8
  min_points: 20
  depth_window_m: 0.3
  static_after_s: 3.0
  clear_after_s: 0.3
  dynamic_hold_s: 0.5
  stale_after_s: 0.5
  pause_repeat_s: 0.25
  pixel_stride: 1
  cluster_tolerance_m: 0.05
  cluster_max_extent_m: 1.5
  patch_margin_m: 0.05
  patch_depth_m: 0.3
  event_rate_hz: 10.0
  patch_timeout_s: 5.0

map_store:
  site: lab
  robot_radius_m: 0.27
  snapshot_every: 64
  max_patch_area_m2: 4.0
  max_patch_points: 200000
  announce_period_s: 1.0

planner:
  site: lab
  # the map's navigable layer for 0.30 m: half the 0.40 m width plus 0.10 m for lateral drift
  robot_radius_m: 0.30
  turn_radius_m: 0.361
  clearance_weight: 1.0
  clearance_range_m: 0.5
  heuristic: octile
  smoother: los
  start_snap_tolerance_m: 0.25
  goal_snap_from_tolerance: true
  map_timeout_s: 1.0
  map_retry_s: 1.0
  query_timeout_s: 5.0
  map_wait_s: 2.0
  pose_query_timeout_s: 0.3
  # a fleet's give-way rule (services/planner/yielding.py)
  give_way_pass_m: 0.5
  give_way_clear_m: 0.7
  give_way_margin_m: 1.0
  give_way_check_s: 0.5

navigator:
  site: lab
  heading_tolerance_deg: 2.0
  max_turns_per_segment: 2
  min_forward_cm: 2
  max_drive_m: 2.0
  max_offpath_m: 0.30
  pose_settle_s: 0.3
  pose_wait_s: 2.0
  localise_wait_s: 3.0
  localise_turn_deg: 360
  localise_drive_cm: 30
  localise_attempts: 3
  plan_timeout_s: 10.0
  plan_retry_s: 0.5
  plan_retry_max_s: 4.0
  goal_timeout_s: 600.0
  pose_timeout_s: 1.5
  watch_timeout_s: 1.0
  robot_radius_m: 0.30
  start_snap_tolerance_m: 0.25
  map_wait_s: 5.0
  pause_timeout_s: 30.0
  link_wait_s: 5.0
  ack_timeout_s: 3.0
  goal_corrections: 2
  max_replans: 5
  yield_poll_s: 2.0
  yield_near_m: 0.15
  state_rate_hz: 4.0
  tick_s: 0.05
  plan_query_timeout_s: 8.0
  state_dir: ""

depth_capture:
  driver: sim
  publish_scan: true
  scan_band_m: 0.06
  sim_queue_frames: 4
  stale_after_s: 1.0 # no frame for this long: the health token is withdrawn until one comes
  # standing still with no goal (navigator idle/arrived/failed, wheels not moving): frames/s
  # passed on; every frame again at a goal or a motion. 0: every frame always. Keep it above
  # 1 / obstacle_watch.stale_after_s
  idle_rate_hz: 4.0
  idle_state_timeout_s: 1.0

motor_gateway:
  # auto: the simulator's pty, asked for on kinbot/sim/<robot>/serial until a simulator answers
  # (never a fall-back device). On hardware name the device here or with --set port=/dev/ttyUSB0
  port: auto
  lookup_period_s: 1.0
  navigator_silence_s: 1.0  # no NavState this long while a motion moves: stop it

console:
  host: 127.0.0.1  # loopback unless configured otherwise
  port: 8080
  site: lab
  update_rate_hz: 10.0
  stats_period_s: 2.0
  stats_timeout_s: 1.0
  track_step_m: 0.05
  track_points: 2000

foxglove_bridge:
  site: lab
  host: 127.0.0.1 # loopback: the Foxglove server has no login
  port: 8765
  depth_rate_hz: 2.0 # depth image and cloud at most this often (0 = every frame)
  depth_stride: 2 # every n-th depth pixel in the image
  track_step_m: 0.05 # the track keeps a pose this far from the last kept one (sent when it grows)
  map_timeout_s: 2.0
