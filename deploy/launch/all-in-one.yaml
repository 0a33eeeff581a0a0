# `make up` (python -m services.launch [--profile all-in-one]): one machine runs everything over
# one plain router (loopback). The nodes are declared in deploy/graph.yaml; the launcher starts
# each once the nodes it needs are ready.
nodes: [router, recorder, sim, map_store, depth_capture, motor_gateway, localiser, planner,
        obstacle_watch, navigator, console]
