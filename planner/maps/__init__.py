"""Maps: the occupancy grid, map files, generated maps, the clearance field, free-space checks."""
