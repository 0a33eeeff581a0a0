map_store:
  snapshot_every: -5
