"""map_store: builds the global map from a raw 3D scan, loads map_server maps, and keeps the
durable record of static-obstacle patches.

Algorithm modules (`cloud_io`, `floor`, `pipeline`, `mapfolder`, `journal`, `store`)
import nothing from the bus; `build_cli` is the `build` command and `main` the bus service.
See README.md.
"""
