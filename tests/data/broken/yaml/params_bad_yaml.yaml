map_store:
  site: [lab
