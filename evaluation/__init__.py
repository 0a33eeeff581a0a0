"""What measures the services, never runs on the robot: the demo mission and its score, the
localiser's offline and simulator evaluations, the obstacle check on recorded depth, and the
synthetic fixtures with known answers.

Imports flow one way: evaluation -> services -> common (tests/unit/test_layers.py checks it).
"""
