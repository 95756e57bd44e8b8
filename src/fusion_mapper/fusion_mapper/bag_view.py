"""bag_to_map's live view: the bag's true map, the hooks that show the map as it grows, and the
wait at the end while a client watches (:mod:`.view` holds the server and the MCAP writer)."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from sonar_fusion_common.geometry import GridGeometry, from_float32

from .bag_feed import BATCH
from .bag_replay import GRID, inspect_bag, messages
from .intake import Intake
from .live import LiveMapper


def true_map(bag: str | Path) -> tuple[np.ndarray, GridGeometry, int, str] | None:
    """A bag's first OccupancyGrid (the simulator's ground truth): its cells (rows from the
    origin's), geometry, log time and frame; None if it has none."""
    stream = inspect_bag(bag)
    try:
        topic = next((t for t, ty in stream.topics.items() if ty == GRID), None)
        if topic is None:               # (an empty set of topics would read them all)
            return None
        for _, t, msg in messages(stream, {topic}):
            m = msg.info
            g = GridGeometry(width=int(m.width), height=int(m.height), resolution=from_float32(m.resolution),
                             origin_x=float(m.origin.position.x), origin_y=float(m.origin.position.y))
            cells = np.asarray(msg.data, dtype=np.int8).reshape(g.height, g.width)
            return cells, g, int(t), str(msg.header.frame_id) or 'odom'
        return None
    finally:
        stream.close()


def start_view(args: argparse.Namespace, truth: tuple[np.ndarray, GridGeometry, int, str] | None):
    """The live view the flags ask for (a WebSocket server, an MCAP file, both), the true map on it."""
    from .view import View
    if args.view_mcap is not None:
        args.view_mcap.parent.mkdir(parents=True, exist_ok=True)
    view = View(port=args.view_port if args.view else None, mcap=args.view_mcap, truth=truth is not None,
                rate=args.view_rate)
    if truth is not None:
        cells, g, t, frame = truth
        view.grid('/ground_truth_map', cells, g, t, frame)
    if view.url:
        print(f'view: {view.url} (Foxglove: Open connection; layout '
              'sonar_fusion_experiments/config/sonar_fusion_view.foxglove.json)', flush=True)
    return view


def view_hooks(view, args: argparse.Namespace) -> dict[str, Any]:
    """replay's ``batch`` and ``on_batch`` for a live view (waiting for a client first if asked)."""
    if args.view and args.view_wait_client > 0:
        view.wait_for_client(args.view_wait_client)

    def show(intake: Intake, t: int, final: bool = False) -> None:
        view.mapper(intake.live, t, intake.pose_frame or 'odom', force=final)

    def batch() -> int:          # small batches only while someone watches: they cost CPU
        return args.view_batch if view.watched() else BATCH
    return {'batch': batch, 'on_batch': show}


def close_view(view) -> None:
    if view is not None:
        view.close()


def linger(view, live: LiveMapper) -> None:
    """The final map to the view; then, while a client is connected, serve it until Ctrl-C."""
    try:
        view.mapper(live, view.last_time, view.frame, force=True)
        if view.clients():
            print('view: mapping done; serving the final map while a client is connected (Ctrl-C to stop)',
                  flush=True)
            view.linger()
    except KeyboardInterrupt:
        pass
    finally:
        view.close()
