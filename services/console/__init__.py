"""The console: a web page showing the robot live (map, pose, path, obstacles, health) and
sending goals, pause/resume and re-localisation over the bus."""
