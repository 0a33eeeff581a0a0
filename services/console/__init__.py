"""The console: a web page showing the robot live (map, pose, path, obstacles, health) and
sending goals, a stop that holds the wheels, and re-localisation over the bus."""
