"""The kernel's compiled entry points: a grid compiles (or loads) only its own rule's band, the
first time it fuses; the neighbour-safe decisions only for scans of several readings; wide cones
and attenuation a band of their own (any cone); several rules fused together theirs. And every
entry point is one a grid reaches, so the tests that hold the grids to the reference bit for bit
hold each compiled path."""
from __future__ import annotations

import json
import subprocess
import sys

from fusion_mapper import kernel
from fusion_mapper.rules import RULES

BANDS = tuple(f'{rule}_band{any_cone}' for rule in (*RULES, 'every_rule') for any_cone in ('', '_any'))
ENTRIES = ('beam_geometry', 'neighbour_needs', *BANDS)

# a fresh process: what each step has compiled or loaded from the cache (warm or cold alike)
PROBE = """
import json
import numpy as np
from fusion_mapper import kernel
from fusion_mapper.grids import fuse_together, make_grid
from fusion_mapper.laser import laser_model, scan_readings
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import GridGeometry
from fusion_mapper.sensor_model import SonarModel
from sonar_fusion_common.readings import Readings
ENTRIES = %r
loaded = lambda: sorted(n for n in ENTRIES if getattr(kernel, n).signatures)
g = GridGeometry(width=40, height=40, resolution=0.1)
steps = {'imported': loaded()}
beams = scan_readings(np.array([[2.0, 2.0, 0.0]]), -0.5, 0.01, np.full(101, 1.5), 0.05, 5.0)
make_grid('bayes', g).fuse(beams, laser_model(), neighbour_safe=False)
steps['laser'] = loaded()
ring = Readings.build([2.0] * 4, [2.0] * 4, [0.0, 0.4, 0.8, 1.2], [1.0, 1.5, np.inf, 0.8], 0.5, 0.05, 3.0, [0] * 4)
make_grid('bayes', g).fuse(ring)
steps['ring'] = loaded()
for rule in RULES:
    make_grid(rule, g).fuse(ring)
steps['each rule'] = loaded()
fuse_together([make_grid(rule, g) for rule in RULES], ring)
steps['together'] = loaded()
wide = Readings.build([2.0] * 2, [2.0] * 2, [0.0, 1.5], [1.0, 1.5], np.radians(100.0), 0.05, 3.0, [0, 0])
for rule in RULES:
    make_grid(rule, g).fuse(wide)
    make_grid(rule, g, SonarModel(visibility_range=2.0)).fuse(ring)
fuse_together([make_grid(rule, g) for rule in RULES], wide)
steps['any cone'] = loaded()
print(json.dumps(steps))
"""


def test_each_configuration_compiles_only_its_own_parts_and_every_part_is_reached():
    assert set(BANDS) == {f.__name__ for f in kernel.BANDS.values()}
    res = subprocess.run([sys.executable, '-c', PROBE % (ENTRIES,)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    steps = json.loads(res.stdout)
    assert steps['imported'] == []                                      # nothing compiles on import
    assert steps['laser'] == ['bayes_band', 'beam_geometry']            # no neighbour passes for a laser
    assert steps['ring'] == ['bayes_band', 'beam_geometry', 'neighbour_needs']
    narrow = {'beam_geometry', 'neighbour_needs', *(f'{rule}_band' for rule in RULES)}
    assert steps['each rule'] == sorted(narrow)
    assert steps['together'] == sorted(narrow | {'every_rule_band'})
    assert steps['any cone'] == sorted(ENTRIES)                         # every entry point reached
