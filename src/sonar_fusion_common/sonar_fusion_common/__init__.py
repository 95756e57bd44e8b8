"""sonar_fusion_common: what the simulator, the mapper and the planner share.

Grid geometry, map_server map I/O and the bundled worlds, the sensor ring and its one YAML
parser, readings, beam bounds and stamps import no ROS; ``ros_messages``, ``params`` and
``runner`` are the rclpy helpers every node uses. It depends on no other package of the suite.
"""
from .numba_cache import use_user_cache as _use_user_cache

_use_user_cache()       # numba's cache in the user's cache folder, set before any module imports numba
