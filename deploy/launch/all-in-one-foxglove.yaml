# `make up FOXGLOVE=1`: the all-in-one profile and the Foxglove bridge (ws://127.0.0.1:8765).
nodes: [router, recorder, sim, map_store, depth_capture, motor_gateway, localiser, planner,
        obstacle_watch, navigator, console, foxglove_bridge]
