"""Hostile bags: FIFOs, devices and directories where a bag file belongs, bags that yield no
message, damage that rosbags' reader stumbles on, ROS 1 bags cut short at any point."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from robot_logs import line, write_log
from ros_harness import executable
from rosbags.rosbag2 import StoragePlugin, Writer

from fusion_mapper.bag_replay import BagError, typestore
from fusion_mapper.bag_to_map import replay

pytestmark = pytest.mark.nodes            # starts the installed executables

JAZZY = typestore()

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'fusion_mapper.bag_to_map', *args], capture_output=True,
                          text=True, timeout=60)


def one_line_error(res: subprocess.CompletedProcess, *words: str) -> str:
    line = res.stderr.strip().splitlines()[-1] if res.stderr.strip() else ''
    assert res.returncode == 2 and 'Traceback' not in res.stderr, res.stderr
    assert line.startswith(('bag_to_map: ', 'bag_player: ')) and all(w in line for w in words), res.stderr
    return line


def small_log(out: Path, **kw):
    """40 scans of 8 sonars driving past posts, odometry at 20 Hz."""
    traj = line((0.0, 0.0), (8.0, 0.0), 10.0)
    return write_log(out, np.arange(0.0, 10.0, 0.25), np.arange(0.0, 10.0, 0.05), traj, **kw)


def test_fifos_devices_and_directories_given_as_bag_files_are_refused_at_once(tmp_path):
    os.mkfifo(tmp_path / 'pipe.mcap')
    inside = tmp_path / 'bag_with_pipe'
    shutil.copytree(ROOT / 'bags' / 'lab', inside)
    (inside / 'lab.mcap').unlink()
    os.mkfifo(inside / 'lab.mcap')
    dirs = tmp_path / 'bag_with_dir'
    shutil.copytree(ROOT / 'bags' / 'lab', dirs)
    (dirs / 'lab.mcap').unlink()
    (dirs / 'lab.mcap').mkdir()
    meta = tmp_path / 'bag_with_pipe_meta'
    shutil.copytree(ROOT / 'bags' / 'lab', meta)
    (meta / 'metadata.yaml').unlink()
    os.mkfifo(meta / 'metadata.yaml')
    os.mkfifo(tmp_path / 'pipe.bag')
    for path, kind in ((tmp_path / 'pipe.mcap', 'a FIFO'), (inside, 'a FIFO'), (dirs, 'a directory'),
                       (meta, 'a FIFO'), (tmp_path / 'pipe.bag', 'a FIFO'), (Path('/dev/zero'), 'a device')):
        with pytest.raises(BagError, match=f'{kind}.*, not a bag file'):
            replay(path)
    # as a user runs them (a FIFO blocked both for good)
    one_line_error(run_cli('--bag', str(inside), '--out', str(tmp_path / 'o')), 'lab.mcap', 'a FIFO (named pipe)')
    player = subprocess.run([str(executable('sonar_sim', 'bag_player')), '--bag', str(tmp_path / 'pipe.mcap')],
                            capture_output=True, text=True, timeout=60)
    one_line_error(player, 'pipe.mcap', 'a FIFO (named pipe)')


def test_a_bag_that_yields_no_message_exits_2_not_an_empty_map(tmp_path):
    flipped = tmp_path / 'flipped'
    shutil.copytree(ROOT / 'bags' / 'lab', flipped)
    data = bytearray((flipped / 'lab.mcap').read_bytes())
    for i in range(43, 53):                                 # ten bits of the first chunk's record header
        data[i] ^= 0x01
    (flipped / 'lab.mcap').write_bytes(bytes(data))
    res = run_cli('--bag', str(flipped), '--out', str(tmp_path / 'o'))
    one_line_error(res, 'flipped', 'not one message')
    assert not (tmp_path / 'o.yaml').exists()
    empty = tmp_path / 'no_readings'                         # the topics, not one reading on them
    with Writer(empty, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection('/sonar/range_0', 'sensor_msgs/msg/Range', typestore=JAZZY)
        writer.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=JAZZY)
    for bulk in (True, False):
        with pytest.raises(BagError, match='not one message of its Range or LaserScan topics'):
            replay(empty, bulk=bulk)


def test_a_damaged_message_definition_is_salvaged_not_a_traceback(tmp_path):
    """rosbags cannot open an MCAP file whose summary holds a damaged schema; bag_to_map read the
    bag's /tf_static through it and ended with its traceback. Now: what is readable, warned."""
    log = small_log(tmp_path / 'tf', tf=True)
    path = log.path / 'tf.mcap'
    data = bytearray(path.read_bytes())
    last = [m.start() for m in re.finditer(b'=' * 80, bytes(data))][-1]    # a definition in the summary
    data[last + 40] = ord('-')
    path.write_bytes(bytes(data))
    res = run_cli('--bag', str(log.path), '--out', str(tmp_path / 'o'))
    assert res.returncode == 0 and 'Traceback' not in res.stderr, res.stderr
    assert 'warning:' in res.stderr and 'reading what is readable' in res.stderr
    assert f'{log.readings} readings fused of {log.readings}' in res.stdout


@pytest.mark.parametrize('compression', [None, 'bz2', 'lz4'])
def test_a_ros1_bag_cut_short_anywhere_is_used_up_to_its_last_readable_message(tmp_path, compression, capsys):
    log = small_log(tmp_path / 'drive', ros1=True, ros1_chunk_bytes=6000, ros1_compression=compression)
    data = log.path.read_bytes()
    whole = replay(log.path, ring=str(log.ring_yaml)).counters.summary()
    assert whole['received'] == whole['fused'] == log.readings
    cut = tmp_path / 'cut.bag'
    previous, salvaged = 0, []
    for end in np.linspace(0, len(data) - 1, 21 if compression is None else 9).astype(int).tolist():
        cut.write_bytes(data[:end])
        try:
            c = replay(cut, ring=str(log.ring_yaml)).counters.summary()
        except BagError as exc:      # cut before the first reading or pose: nothing to map, in one line
            assert previous == 0 and '\n' not in str(exc), (end, exc)
            continue
        assert previous <= c['received'] <= log.readings and c['handled'] == c['received'], (end, c)
        assert c['fused'] >= c['received'] - 8, (end, c)      # only the last readings may lack a later pose
        previous = c['received']
        salvaged.append(end)
    assert len(salvaged) >= (14 if compression is None else 4) and previous > 0.9 * log.readings
    err = capsys.readouterr().err
    assert 'reading its records in order' in err and re.search(r'stopped at .* cut short at byte \d+; used the \d+ '
                                                               r'messages before it', err)
    if compression is None:                       # as a user runs it
        cut.write_bytes(data[:len(data) // 2])
        res = run_cli('--bag', str(cut), '--ring', str(log.ring_yaml), '--out', str(tmp_path / 'o'))
        assert res.returncode == 0 and 'Traceback' not in res.stderr, res.stderr
        n = int(re.search(r'used the (\d+) messages before it', res.stderr).group(1))
        assert 0 < n < len(data) and ' readings fused of ' in res.stdout
