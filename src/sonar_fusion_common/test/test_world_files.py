"""World files: map_server YAML + PGM semantics and round trips."""
from __future__ import annotations

import os

import numpy as np
import pytest

from sonar_fusion_common.errors import MapFileError, UnknownWorldError
from sonar_fusion_common.geometry import GridGeometry
from sonar_fusion_common.mapio import load_map, save_map, write_pgm
from sonar_fusion_common.world import BUNDLED_WORLDS, World, load_world, save_world


def test_bundled_worlds_are_the_paper_rooms():
    for name in BUNDLED_WORLDS:
        world = load_world(name)
        assert world.geometry.shape == (150, 200)          # 15 m x 20 m at 0.1 m
        assert world.geometry.resolution == pytest.approx(0.1)
        occ = world.occupied
        # 4 walls on the perimeter, 2 cells thick
        assert occ[:2].all() and occ[-2:].all() and occ[:, :2].all() and occ[:, -2:].all()
        assert not occ[2:-2, 2:-2].all()
        assert 0.05 < occ.mean() < 0.3


def test_world_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    occ = rng.random((17, 23)) < 0.3
    known = rng.random((17, 23)) < 0.9
    geometry = GridGeometry(width=23, height=17, resolution=0.05, origin_x=-1.5, origin_y=2.25)
    pairs = np.array([[[0.1, 0.2], [0.3, 0.4]], [[1.0, 2.0], [0.5, 0.25]]])
    world = World('w', geometry, occ | ~known, known, pairs=pairs)
    path = save_world(world, tmp_path / 'w.yaml')
    back = load_world(path)
    assert back.geometry == geometry
    assert np.array_equal(back.occupied, world.occupied)
    assert np.array_equal(back.known, known)
    assert np.allclose(back.pairs, pairs)


def test_map_server_semantics(tmp_path):
    # one row of pixels: 0 black, 100, 205 unknown grey, 254 white, 255
    pixels = np.array([[0, 100, 205, 254, 255]], dtype=np.uint8)
    write_pgm(tmp_path / 'm.pgm', pixels)
    base = 'image: m.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\n'
    (tmp_path / 'tri.yaml').write_text(base + 'negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n')
    # with free_thresh 0.25, grey 205 (occ 0.196) would read as free: the reason trinary files say 0.196
    m = load_map(tmp_path / 'tri.yaml')
    # occ = (255 - p)/255 = 1.0, 0.608, 0.196, 0.0039, 0.0  -> 100, unknown, unknown (not < 0.196), 0, 0
    assert m.data.tolist() == [[100, -1, -1, 0, 0]]
    assert (m.geometry.origin_x, m.geometry.origin_y, m.geometry.resolution) == (1.0, 2.0, 0.5)
    (tmp_path / 'neg.yaml').write_text(base + 'negate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.25\n')
    # negate: occ = p/255 = 0, 0.39, 0.80, 0.996, 1.0 -> 0, -1, 100, 100, 100
    assert load_map(tmp_path / 'neg.yaml').data.tolist() == [[0, -1, 100, 100, 100]]
    (tmp_path / 'raw.yaml').write_text(base + 'mode: raw\n')
    assert load_map(tmp_path / 'raw.yaml').data.tolist() == [[0, 100, -1, -1, -1]]
    (tmp_path / 'scale.yaml').write_text(base + 'mode: scale\noccupied_thresh: 0.65\nfree_thresh: 0.25\n')
    # scale: pixel 100 -> occ 155/255 = 0.6078 -> rint((0.6078 - 0.25) / 0.4 * 100) = rint(89.46) = 89
    assert load_map(tmp_path / 'scale.yaml').data.tolist() == [[100, 89, 0, 0, 0]]


def test_colour_and_alpha_pixels_read_as_nav2_map_server_reads_them(tmp_path):
    """nav2's map_io averages R, G and B (Pillow's 'L' weights them: pure green would be 0.41,
    unknown); in trinary mode it averages the opacity in too; in scale mode a pixel that is not
    opaque is unknown."""
    from PIL import Image
    rgba = np.array([[[0, 255, 0, 255],          # pure green: shade 1/3, occ 0.667 -> occupied
                      [255, 0, 255, 255],        # magenta: shade 2/3, occ 0.333 -> unknown
                      [255, 255, 255, 0],        # transparent white: trinary mean 0.75 -> occ 0.25, not free
                      [255, 255, 255, 255],      # opaque white: free
                      [40, 40, 40, 128]]], dtype=np.uint8)   # half-transparent dark grey
    Image.fromarray(rgba[..., :3], 'RGB').save(tmp_path / 'rgb.png')
    Image.fromarray(rgba, 'RGBA').save(tmp_path / 'rgba.png')
    base = 'resolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n'
    (tmp_path / 'rgb.yaml').write_text('image: rgb.png\n' + base)
    assert load_map(tmp_path / 'rgb.yaml').data.tolist() == [[100, -1, 0, 0, 100]]
    (tmp_path / 'rgba.yaml').write_text('image: rgba.png\n' + base)
    # with the opacity: green (0+255+0+255)/4 = 0.5 -> -1; grey (40*3+128)/4/255 = 0.243 -> occ 0.757 -> 100
    assert load_map(tmp_path / 'rgba.yaml').data.tolist() == [[-1, -1, -1, 0, 100]]
    (tmp_path / 'scale.yaml').write_text('image: rgba.png\nmode: scale\n' + base)
    # scale: colours only; the two pixels that are not opaque are unknown
    assert load_map(tmp_path / 'scale.yaml').data.tolist() == [[100, 21, -1, 0, -1]]


def test_pgm_files_are_plain_binary_p5(tmp_path):
    """map_server's reader and ours take the bytes Pillow writes: a P5 header, then the rows."""
    pixels = (np.arange(7 * 5) * 7 % 256).astype(np.uint8).reshape(5, 7)
    write_pgm(tmp_path / 'p.pgm', pixels)
    assert (tmp_path / 'p.pgm').read_bytes() == b'P5\n7 5\n255\n' + pixels.tobytes()


def test_save_map_trinary_and_raw(tmp_path):
    g = GridGeometry(width=4, height=2, resolution=0.1)
    data = np.array([[-1, 0, 25, 26], [64, 65, 100, 50]], dtype=np.int8)
    tri = load_map(save_map(data, g, tmp_path / 't.yaml'))
    # map_saver: >= 65 occupied, <= 25 free, the rest unknown
    assert tri.data.tolist() == [[-1, 0, 0, -1], [-1, 100, 100, -1]]
    raw = load_map(save_map(data, g, tmp_path / 'r.yaml', mode='raw'))
    assert np.array_equal(raw.data, data)
    # as the umask allows (a map_server run by another user reads them), not mkstemp's 0600
    old = os.umask(0o022)
    try:
        save_map(data, g, tmp_path / 'u.yaml')
        assert {(tmp_path / f).stat().st_mode & 0o777 for f in ('u.yaml', 'u.pgm')} == {0o644}
        os.umask(0o077)
        save_map(data, g, tmp_path / 'p.yaml')
        assert (tmp_path / 'p.yaml').stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(MapFileError, match='missing.yaml'):
        load_map(tmp_path / 'missing.yaml')
    (tmp_path / 'nokey.yaml').write_text('resolution: 0.1\norigin: [0, 0, 0]\n')
    with pytest.raises(MapFileError, match='"image"'):
        load_map(tmp_path / 'nokey.yaml')
    (tmp_path / 'noimg.yaml').write_text('image: nothere.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n')
    with pytest.raises(MapFileError, match='nothere.pgm'):
        load_map(tmp_path / 'noimg.yaml')
    with pytest.raises(UnknownWorldError, match='bundled worlds are lab, hospital'):
        load_world('office')
