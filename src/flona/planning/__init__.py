"""Planning on occupancy grids: A*, free space, paths."""
