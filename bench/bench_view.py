"""The live view's cost: bag_to_map's readings/s (in process, warm, best of ``--repeats``) without a
view and with each kind of view.

    python bench/bench_view.py [--bag bags/lab] [--repeats 5]

Cases: no view (batches of 65,536 readings); ``--view`` with no client (nothing sent, the same
batches); ``--view`` with a client subscribed to every channel (batches of 2,000 while it is),
sent at most 4 Hz (the default) and every batch; ``--view-mcap`` (every batch of 2,000 written).
The client is a websockets client in a thread that reads everything it is sent. Every case's map
is checked equal to the plain one.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from functools import partial
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from fusion_mapper.bag_feed import BATCH
from fusion_mapper.bag_to_map import replay, true_map
from fusion_mapper.view import View

ROOT = Path(__file__).resolve().parents[1]


class Client(threading.Thread):
    """Subscribes to every channel of a view and reads what it is sent until closed."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.ws = connect(url, subprotocols=['foxglove.websocket.v1', 'foxglove.sdk.v1'], max_size=None, proxy=None)
        self.received = 0
        self.subscribed = threading.Event()

    def run(self) -> None:
        try:
            for data in self.ws:
                if isinstance(data, str):
                    msg = json.loads(data)
                    if msg['op'] == 'advertise':
                        subs = [{'id': c['id'], 'channelId': c['id']} for c in msg['channels']]
                        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                else:
                    self.received += 1
        except Exception:  # noqa: BLE001 -- closed at the end of the case
            pass


def run(bag: Path, case: str, truth) -> tuple[float, float, int, np.ndarray]:
    """(wall s, CPU s of every thread, messages the client got, map) of one replay of ``case``."""
    view, client = None, None
    extra: dict = {}
    tmp = tempfile.TemporaryDirectory()
    if case != 'no view':
        view = View(port=0 if case.startswith('--view,') else None, truth=truth is not None,
                    mcap=Path(tmp.name) / 'v.mcap' if case == '--view-mcap' else None,
                    rate=1e9 if 'every' in case else 4.0)
        if 'client' in case and 'no client' not in case:
            assert view.url is not None
            client = Client(view.url)
            client.start()
            view.wait_for_client(60)
        extra = {'batch': partial(batch, view), 'on_batch': partial(show, view)}
    t0, c0 = time.perf_counter(), time.process_time()
    live = replay(bag, **extra)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    got = 0
    if view is not None:
        view.close()
    if client is not None:
        client.ws.close()
        client.join(10)
        got = client.received
    tmp.cleanup()
    return dt, cpu, got, live.occupancy()


def batch(view: View) -> int:
    """bag_to_map's batch with a view: 2000 readings while it is watched."""
    return 2000 if view.watched() else BATCH


def show(view: View, intake, t: int) -> None:
    view.mapper(intake.live, t, intake.pose_frame or 'odom')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag', type=Path, default=ROOT / 'bags' / 'lab')
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    plain = replay(args.bag)                            # warm: numba's kernels compiled or loaded
    n = plain.counters.summary()['received']
    truth = true_map(args.bag)
    cases = ['no view', '--view, no client', '--view, client at 4 Hz', '--view, client every batch', '--view-mcap']
    times: dict[str, list[tuple[float, float, int]]] = {c: [] for c in cases}
    for _ in range(args.repeats):                       # the cases interleaved: the machine's load hits all alike
        for case in cases:
            dt, cpu, got, occupancy = run(args.bag, case, truth)
            assert np.array_equal(occupancy, plain.occupancy()), f'{case}: the map differs'
            times[case].append((dt, cpu, got))
    print(f'{args.bag.name}, {n:,} readings: median (best) of {args.repeats}, interleaved')
    print('| case | readings/s | CPU s (all threads) | messages to the client |\n|---|---|---|---|')
    for case in cases:
        dts, cpus, got = zip(*times[case], strict=True)
        sent = f'{int(statistics.median(got))}' if 'client' in case and 'no client' not in case else '-'
        print(f'| {case} | {n / statistics.median(dts):,.0f} ({n / min(dts):,.0f}) | {statistics.median(cpus):.2f} '
              f'| {sent} |', flush=True)


if __name__ == '__main__':
    main()
