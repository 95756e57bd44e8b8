"""The neighbour-safe passes, compiled: which beams of a scan need them, and what they do.

Within one scan (readings with one scan id), first each echo's occupied band [r - dr, r + dr] is
marked, cell by cell, with the reading that marked it (-1 when two did: :func:`mark_cells`); then
every reading of the scan is fused with no emptiness where another reading marked
(:func:`protect_cells`). Both passes are left out for a beam whose occupied band (or cone) cannot
share a cell with another beam of its scan: their boxes apart, or the convex hulls of the cones
apart (:func:`neighbour_needs`; a ring of radial sonars whose cones do not overlap needs none).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .raster import edge_directions

FUSE, MARK, FUSE_SAFE = range(3)    # what a pass over a beam does
_HULL_LIMIT = math.radians(60.0)    # cones up to 120 degrees get a polygon hull; wider ones their box alone
_HULL_MARGIN = 1e-6                 # metres a hull is widened by: far beyond the rounding of a cell's tests
_PAIRWISE = 64                      # scans of more readings get both passes everywhere


@njit(cache=True, inline='always')
def _overlap(boxes, j, a, k, b):
    """Do boxes (r0, r1, c0, c1) boxes[j, a:a + 4] and boxes[k, b:b + 4] share a cell?"""
    return boxes[j, a] <= boxes[k, b + 1] and boxes[k, b] <= boxes[j, a + 1] and \
        boxes[j, a + 2] <= boxes[k, b + 3] and boxes[k, b + 2] <= boxes[j, a + 3]


@njit(cache=True, inline='always')
def _hull(sx, sy, c, s, hf, inner, outer, poly):
    """Into ``poly`` (10, 2): a convex pentagon (points 0:5) holding the part of a cone (apex
    (sx, sy), axis (c, s), half-angle hf <= _HULL_LIMIT) between radii inner and outer (the edges'
    points at both radii and the meeting point of the outer arc's end tangents; the inner points
    coincide at the apex when inner = 0), then its edges' unit normals (5:10; zero for the apex's
    zero edge)."""
    ch = math.cos(hf)
    c0, s0, c1, s1 = edge_directions(c, s, ch, math.sin(hf))
    tip = outer / ch
    poly[0, 0], poly[0, 1] = sx + inner * c0, sy + inner * s0
    poly[1, 0], poly[1, 1] = sx + outer * c0, sy + outer * s0
    poly[2, 0], poly[2, 1] = sx + tip * c, sy + tip * s
    poly[3, 0], poly[3, 1] = sx + outer * c1, sy + outer * s1
    poly[4, 0], poly[4, 1] = sx + inner * c1, sy + inner * s1
    for e in range(5):
        nx = poly[(e + 1) % 5, 1] - poly[e, 1]
        ny = poly[e, 0] - poly[(e + 1) % 5, 0]
        norm = math.sqrt(nx * nx + ny * ny)
        poly[5 + e, 0] = nx / norm if norm > 1e-12 else 0.0
        poly[5 + e, 1] = ny / norm if norm > 1e-12 else 0.0


@njit(cache=True, inline='always')
def _apart(p, q):
    """Do the convex pentagons of :func:`_hull` lie more than _HULL_MARGIN apart along one of
    their edges' normals (separating axes)?"""
    for a in range(2):
        axes = p if a == 0 else q
        for e in range(5, 10):
            nx = axes[e, 0]
            ny = axes[e, 1]
            p_lo = p_hi = p[0, 0] * nx + p[0, 1] * ny
            q_lo = q_hi = q[0, 0] * nx + q[0, 1] * ny
            for k in range(1, 5):
                u = p[k, 0] * nx + p[k, 1] * ny
                w = q[k, 0] * nx + q[k, 1] * ny
                p_lo, p_hi = min(p_lo, u), max(p_hi, u)
                q_lo, q_hi = min(q_lo, w), max(q_hi, w)
            if p_hi + _HULL_MARGIN < q_lo or q_hi + _HULL_MARGIN < p_lo:
                return True
    return False


@njit(cache=True, inline='always')
def _reaches(boxes, hulls, half_fov, j, k, i):
    """Can echo j's occupied band [r - dr, r + dr] share a cell with beam k's cone? Their boxes
    first, then, for cones up to _HULL_LIMIT, their hulls (``hulls[j - i]``: no cell's centre lies
    in both when the hulls are apart, so leaving the passes out changes nothing)."""
    if not _overlap(boxes, j, 4, k, 0):
        return False
    if half_fov[j] > _HULL_LIMIT or half_fov[k] > _HULL_LIMIT:
        return True
    return not _apart(hulls[j - i, 0], hulls[k - i, 1])


@njit(cache=True, inline='always')
def _scan_hulls(batch, geom, dr, i, end, hulls):
    """The two hulls (:func:`_hull`) of beams i <= j < end: hulls[j - i, 0] the occupied band
    (echoes), hulls[j - i, 1] the cone (none for cones wider than _HULL_LIMIT: never read)."""
    for j in range(i, end):
        hf = batch.half_fov[j]
        rj = batch.r[j]
        echo = batch.echo[j]
        reach = rj + dr if echo else rj
        for h in range(0 if echo else 1, 2 if hf <= _HULL_LIMIT else 0):
            _hull(batch.x[j], batch.y[j], geom[j, 0], geom[j, 1], hf, max(rj - dr, 0.0) if h == 0 else 0.0, reach,
                  hulls[j - i, h])


@njit(cache=True, nogil=True)
def neighbour_needs(batch, geom, boxes, dr, needs, hulls, j0, j1):
    """Into needs[j] for the beams j0 <= j < j1 (whole scans): whether beam j's marks can reach
    another beam of its scan (needs[j, 0], its marking pass), and whether another beam's marks can
    reach beam j (needs[j, 1], its protected fusion), by :func:`_reaches`. ``boxes[j]``: the beam's
    box, then its occupied band's box (the cells a MARK pass visits). A pass is left out only
    where no cell could differ; scans of more than _PAIRWISE readings get both passes everywhere.
    ``hulls``: scratch (:func:`new_hulls`)."""
    scan, echo = batch.scan, batch.echo
    i = j0
    while i < j1:
        end = i + 1
        while end < j1 and scan[end] == scan[i]:
            end += 1
        if end - i > _PAIRWISE:
            for j in range(i, end):
                needs[j, 0] = echo[j]
                needs[j, 1] = True
        elif end - i > 1:
            _scan_hulls(batch, geom, dr, i, end, hulls)
            for j in range(i, end):
                if echo[j]:
                    for k in range(i, end):
                        if k != j and _reaches(boxes, hulls, batch.half_fov, j, k, i):
                            needs[j, 0] = True
                            needs[k, 1] = True
        i = end


def new_hulls() -> np.ndarray:
    """Scratch for :func:`neighbour_needs`: the two hulls of each beam of a scan."""
    return np.empty((_PAIRWISE, 2, 10, 2))


@njit(cache=True, inline='always')
def mark_cells(mark_scan, mark_owner, cell, m_o, n, j, scan_id):
    """The marking pass over n listed cells of echo j: each occupied one (m_O > 0) is marked with
    the scan and its reading, or -1 when another reading of the scan marked it too."""
    for k in range(n):
        if m_o[k] > 0.0:
            i = cell[k]
            if mark_scan[i] != scan_id:
                mark_scan[i] = scan_id
                mark_owner[i] = j
            elif mark_owner[i] != j:
                mark_owner[i] = -1


@njit(cache=True, inline='always')
def protect_cells(mark_scan, mark_owner, cell, m_e, n, j, scan_id):
    """The protected fusion of beam j: no emptiness in listed cells another reading of the scan
    marked occupied."""
    for k in range(n):
        i = cell[k]
        if mark_scan[i] == scan_id and mark_owner[i] != j:
            m_e[k] = 0.0
