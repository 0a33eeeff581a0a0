"""Fixtures with a known answer: `site_map` (a raw scan of a room and its true grid) and
`depth_scene` (exact depth frames of a floor and boxes)."""
