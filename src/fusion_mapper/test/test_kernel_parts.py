"""The kernel's compiled entry points: a grid compiles (or loads) only its own rule's band, the
first time it fuses; the neighbour-safe decisions only for scans of several readings; several
rules fused together their own band. And every entry point is one a grid reaches, so the tests
that hold the grids to the reference bit for bit hold each compiled path."""
from __future__ import annotations

import json
import subprocess
import sys

from fusion_mapper import kernel
from fusion_mapper.rules import RULES

ENTRIES = ('beam_geometry', 'neighbour_needs', *(f'{rule}_band' for rule in RULES), 'every_rule_band')

# a fresh process: what each step has compiled or loaded from the cache (warm or cold alike)
PROBE = """
import json
import numpy as np
from fusion_mapper import kernel
from fusion_mapper.grids import fuse_together, make_grid
from fusion_mapper.laser import laser_model, scan_readings
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import GridGeometry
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
print(json.dumps(steps))
"""


def test_each_configuration_compiles_only_its_own_parts_and_every_part_is_reached():
    assert {f'{rule}_band' for rule in RULES} == {f.__name__ for f in kernel.BANDS.values()}
    res = subprocess.run([sys.executable, '-c', PROBE % (ENTRIES,)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    steps = json.loads(res.stdout)
    assert steps['imported'] == []                                      # nothing compiles on import
    assert steps['laser'] == ['bayes_band', 'beam_geometry']            # no neighbour passes for a laser
    assert steps['ring'] == ['bayes_band', 'beam_geometry', 'neighbour_needs']
    assert steps['each rule'] == sorted(set(ENTRIES) - {'every_rule_band'})
    assert steps['together'] == sorted(ENTRIES)                         # every entry point reached
