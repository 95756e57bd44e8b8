"""The bounding box of a beam's cone: which cells a reading can touch.

One function, compiled: the simulator and the fusion kernels call it from their own loops."""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline='always')
def edge_bounds(x0, y0, ca0, sa0, ca1, sa1, a0, a1, inner, outer):
    """Axis-aligned bounding box (xmin, xmax, ymin, ymax) of the part between two radii of a cone
    from (x0, y0) whose edges point at angles a0 <= a1, with cosines and sines (ca0, sa0) and
    (ca1, sa1) (given, so that a caller with them at hand makes no trigonometric call)."""
    xmin = min(x0 + inner * ca0, x0 + inner * ca1, x0 + outer * ca0, x0 + outer * ca1)
    xmax = max(x0 + inner * ca0, x0 + inner * ca1, x0 + outer * ca0, x0 + outer * ca1)
    ymin = min(y0 + inner * sa0, y0 + inner * sa1, y0 + outer * sa0, y0 + outer * sa1)
    ymax = max(y0 + inner * sa0, y0 + inner * sa1, y0 + outer * sa0, y0 + outer * sa1)
    # the outer arc's extreme points where it crosses a multiple of pi/2
    k = math.ceil(a0 / (0.5 * math.pi))
    while k * 0.5 * math.pi <= a1:
        q = int(k) % 4
        if q == 0:
            xmax = x0 + outer
        elif q == 1:
            ymax = y0 + outer
        elif q == 2:
            xmin = x0 - outer
        else:
            ymin = y0 - outer
        k += 1
    return xmin, xmax, ymin, ymax


@njit(cache=True)
def annulus_bounds(x0, y0, theta, half_fov, inner, outer):
    """Axis-aligned bounding box (xmin, xmax, ymin, ymax) of the part of a cone between two radii.

    With inner = 0 this is the whole circular sector, apex included.
    """
    a0 = theta - half_fov
    a1 = theta + half_fov
    return edge_bounds(x0, y0, math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1), a0, a1, inner, outer)
