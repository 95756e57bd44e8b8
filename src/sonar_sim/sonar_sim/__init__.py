"""sonar_sim: the paper's worlds drawn (``world_designs``; the files and their loader live in
sonar_fusion_common), a sonar-ring robot in them and noisy ray tracing; bag recording and playback.

The modules here import no ROS, except ``sonar_sim.nodes`` (the thin rclpy wrappers).
"""
import sonar_fusion_common  # noqa: F401  (numba's cache folder, set before numba loads)
