"""fusion_mapper: the inverse sonar model and the paper's four fusion rules.

``rules`` holds the equations as pure numpy functions, ``grids`` the per-rule evidence grids,
``sensor_model`` the fuzzy sonar model. None of these import ROS; ``nodes`` wraps them.
"""
import time as _time

import sonar_fusion_common  # noqa: F401  (numba's cache folder, set before numba loads)

IMPORTED = _time.perf_counter()     # when the package was first imported (tools' rates count from it)
