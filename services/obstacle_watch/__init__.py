"""Obstacle watch: robot corridor along the path in each depth frame; static/dynamic; patches."""
