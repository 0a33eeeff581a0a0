name: t
floor: [
