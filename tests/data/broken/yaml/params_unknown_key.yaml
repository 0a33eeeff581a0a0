map_store:
  colour: 1
