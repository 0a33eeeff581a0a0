"""`python -m evaluation.obstacle_check DEPTH ...`: what the obstacle watch sees in one depth frame
of a real camera (PNG, PCD or a recording), with the camera mount fitted from the floor."""
