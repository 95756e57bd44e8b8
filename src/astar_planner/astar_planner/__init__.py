"""A* path planning on fused occupancy-probability grids."""
import sonar_fusion_common  # noqa: F401  (numba's cache folder, set before numba loads)
