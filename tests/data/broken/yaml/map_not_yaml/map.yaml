image: [map.pgm
