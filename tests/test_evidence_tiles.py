"""A robot's evidence as sonar_fusion_msgs/EvidenceTiles: what changed is found and sent, a
receiver holds the sender's state bitwise (through CDR), a grid that grows keeps its tiles, and a
merger's feed finds gaps, re-applies what came while it asked, and refuses another rule."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from small_worlds import small_world
from sonar_fusion_msgs.msg import EvidenceTiles

from fusion_mapper.evidence_tiles import Snapshot, TileLayout, changed_tiles
from fusion_mapper.grids import make_grid
from fusion_mapper.merge import MergeError, evidence_of, merge
from fusion_mapper.nodes.evidence_wire import Header, apply, to_message
from fusion_mapper.nodes.merger_feed import RobotFeed
from fusion_mapper.rules import RULES
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.readings import Readings
from sonar_fusion_common.world import load_world
from sonar_sim.simulate import simulate

TILE = 16


def scans(n: int, seed: int):
    return Readings.from_scans(simulate(load_world('lab'), num_points=n, seed=seed))


def message(layout, snap, old, robot='/r1', session=7, sequence=1, full=False, compress=False):
    """The EvidenceTiles of what changed from ``old`` to ``snap``, as a receiver gets it (CDR)."""
    rows, cols = changed_tiles(layout, snap, old)
    msg = to_message(EvidenceTiles(), layout, snap, rows, cols, Header(robot, session, sequence, full), compress)
    return deserialize_message(serialize_message(msg), EvidenceTiles)


def same(a: Snapshot, b: Snapshot) -> bool:
    return a.geometry == b.geometry and a.state.tobytes() == b.state.tobytes() and \
        np.array_equal(a.count, b.count) and np.array_equal(a.visits, b.visits)


@pytest.mark.parametrize('compress', [False, True])
@pytest.mark.parametrize('rule', RULES)
def test_changed_tiles_carry_the_grid_to_a_receiver_bitwise(rule, compress):
    world = load_world('lab')
    grid = make_grid(rule, world.geometry)
    layout = TileLayout(grid.geometry, (grid.geometry.origin_x, grid.geometry.origin_y), TILE)
    empty = Snapshot.empty(rule, 0.0 if rule != 'fuzzy_dombi' else grid.lam, grid.geometry)
    grid.fuse(scans(20, 1))
    first = Snapshot.of_grid(grid)
    msg1 = message(layout, first, empty, full=True, compress=compress)
    assert (len(msg1.packed) > 0) == compress and (len(msg1.state) > 0) != compress
    held, _ = apply(msg1, None)
    assert same(held, first)
    n_tiles = len(msg1.tile_rows)
    total = layout.tile_range()[2] * layout.tile_range()[3]
    assert 0 < n_tiles < total                       # only the tiles the readings reached
    grid.fuse(scans(3, 2))
    second = Snapshot.of_grid(grid)
    msg2 = message(layout, second, first, sequence=2, compress=compress)
    assert 0 < len(msg2.tile_rows) < n_tiles + 10    # a few scans change a few tiles
    held, _ = apply(msg2, held)
    assert same(held, second)
    # what the receiver holds merges as the grid itself does (the offline merge of the same evidence)
    mine = merge([held.evidence('r1')])
    theirs = merge([evidence_of(grid)])
    assert mine.state.tobytes() == theirs.state.tobytes() and np.array_equal(mine.count, theirs.count)
    # nothing changed: no tile to send
    assert len(changed_tiles(layout, Snapshot.of_grid(grid), second)[0]) == 0


def test_a_grown_grid_keeps_its_tiles_and_the_lattice():
    world = small_world()
    g = world.geometry
    grid = make_grid('bayes', g)
    grid.fuse(Readings.from_scans(simulate(world, num_points=10, seed=3)))
    before = Snapshot.of_grid(grid)
    layout = TileLayout(g, (g.origin_x, g.origin_y), TILE)
    held, _ = apply(message(layout, before, Snapshot.empty('bayes', 0.0, g), full=True), None)
    # the grid grows by 5 cells to the left and 40 up (not whole tiles): the tiles stay where they were
    bigger = GridGeometry(width=g.width + 5, height=g.height + 40, resolution=g.resolution,
                          origin_x=g.origin_x - 5 * g.resolution, origin_y=g.origin_y)
    grown = before.embedded(bigger)
    assert np.array_equal(grown.count[:g.height, 5:], before.count)
    lay2 = TileLayout(bigger, layout.lattice, TILE)
    assert lay2.first() == (0, -5)
    grown.count[g.height + 30, 2] = 9
    msg = message(lay2, grown, before.embedded(bigger), sequence=2)
    assert len(msg.tile_rows) == 1 and msg.tile_cols[0] == -1     # one tile, left of the lattice's origin
    held, _ = apply(msg, held)
    assert same(held, grown)
    with pytest.raises(MergeError, match='not on the lattice'):
        TileLayout(bigger, (g.origin_x + 0.25 * g.resolution, g.origin_y), TILE).first()


def test_packed_tiles_that_do_not_hold_their_cells_are_refused():
    g = load_world('lab').geometry
    snap = Snapshot.empty('bayes', 0.0, g)
    snap.count[3, 3] = 1
    layout = TileLayout(g, (g.origin_x, g.origin_y), TILE)
    msg = message(layout, snap, Snapshot.empty('bayes', 0.0, g), full=True, compress=True)
    raw_size = len(msg.tile_rows) * TILE * TILE * 16
    assert 0 < len(msg.packed) < raw_size / 10          # a tile of one reading deflates well
    good = bytes(msg.packed)
    msg.packed = good[:-3]
    with pytest.raises(MergeError, match='packed tiles'):
        apply(msg, None)
    import zlib
    msg.packed = zlib.compress(bytes(raw_size * 2))     # more than the tiles hold: not inflated past them
    with pytest.raises(MergeError, match='not the 4096 bytes of 256 cells'):
        apply(msg, None)
    msg.packed, msg.encoding = good, 7
    with pytest.raises(MergeError, match='unknown encoding 7'):
        apply(msg, None)


def test_a_message_that_does_not_fit_is_refused():
    g = load_world('lab').geometry
    snap = Snapshot.empty('bayes', 0.0, g)
    snap.count[3, 3] = 1
    layout = TileLayout(g, (g.origin_x, g.origin_y), TILE)
    msg = message(layout, snap, Snapshot.empty('bayes', 0.0, g), full=True)
    msg.state = msg.state[:-1]
    with pytest.raises(MergeError, match='state values'):
        apply(msg, None)
    msg = message(layout, snap, Snapshot.empty('bayes', 0.0, g), full=True)
    msg.width = msg.height = 200_000
    with pytest.raises(MergeError, match='larger than max_extent_cells'):
        apply(msg, None)
    msg = message(layout, snap, Snapshot.empty('bayes', 0.0, g), full=True)
    with pytest.raises(MergeError, match=r'tiles of 16 x 16 cells: more than max_cells \(255\)'):
        apply(msg, None, max_cells=255)
    assert apply(msg, None, max_cells=256)[0].count[3, 3] == 1
    msg = message(layout, snap, Snapshot.empty('bayes', 0.0, g), full=True)
    msg.layers = 2
    with pytest.raises(MergeError, match='2 evidence layers for bayes'):
        apply(msg, None)


def robot_messages(n: int):
    """A robot's first n messages (a full state, then what changed), and its final snapshot."""
    g = load_world('lab').geometry
    grid = make_grid('bayes', g)
    layout = TileLayout(g, (g.origin_x, g.origin_y), TILE)
    old = Snapshot.empty('bayes', 0.0, g)
    out = []
    for k in range(1, n + 1):
        grid.fuse(scans(1, 10 + k))
        snap = Snapshot.of_grid(grid)
        out.append(message(layout, snap, old, sequence=k, full=k == 1))
        old = snap
    full = message(layout, old, Snapshot.empty('bayes', 0.0, g), sequence=n, full=True)
    return out, old, full, layout


def test_a_feed_finds_a_gap_and_the_full_state_with_what_came_after_repairs_it():
    msgs, final, _, layout = robot_messages(6)
    feed = RobotFeed('/r1')
    assert feed.receive(msgs[0], None, 0.0) is None and feed.receive(msgs[1], None, 0.0) is None
    # message 3 is lost: 4 shows the gap
    assert feed.receive(msgs[3], 'bayes', 0.0) == 'message 4 came after 2 (a gap)' and feed.gaps == 1
    feed.asking = True
    # the robot answers as of message 4; message 5 and 6 came before the answer did
    g = final.geometry
    grid_at_4 = _replay(msgs[:4], g)
    answer = message(layout, grid_at_4, Snapshot.empty('bayes', 0.0, g), sequence=4, full=True)
    assert feed.receive(msgs[4], 'bayes', 0.0) is None and feed.receive(msgs[5], 'bayes', 0.0) is None
    lost = set(zip(msgs[2].tile_rows, msgs[2].tile_cols, strict=True)) - {
        t for m in msgs[3:] for t in zip(m.tile_rows, m.tile_cols, strict=True)}
    assert lost and not same(feed.snap, final)         # tiles only message 3 had are still missing
    assert feed.answered(answer, 'bayes') is False
    assert same(feed.snap, final) and feed.expected == 7 and feed.gaps == 1


def test_a_feed_asks_again_when_a_message_after_the_full_state_was_lost_too():
    msgs, final, _, layout = robot_messages(6)
    feed = RobotFeed('/r1')
    feed.receive(msgs[0], None, 0.0)
    assert feed.receive(msgs[2], 'bayes', 0.0) == 'message 3 came after 1 (a gap)'
    feed.asking = True
    answer = message(layout, _replay(msgs[:3], final.geometry), Snapshot.empty('bayes', 0.0, final.geometry),
                     sequence=3, full=True)
    feed.receive(msgs[3], 'bayes', 0.0)
    feed.receive(msgs[5], 'bayes', 0.0)                # 5 lost while asking
    assert feed.answered(answer, 'bayes') is True


def test_a_feed_refuses_another_rule_and_a_first_message_asks_for_the_full_state():
    msgs, _, _, _ = robot_messages(2)
    feed = RobotFeed('/r2')
    with pytest.raises(MergeError, match='/r2: its evidence is bayes, the fleet map is fuzzy_max'):
        feed.receive(msgs[0], 'fuzzy_max', 0.0)
    late = RobotFeed('/r3')
    assert late.receive(msgs[1], 'bayes', 0.0) == 'message 2 is the first heard of its session 7'


def _replay(msgs, g) -> Snapshot:
    held = None
    for m in msgs:
        held, _ = apply(m, held)
    assert held is not None and held.geometry == g
    return held
