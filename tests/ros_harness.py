"""Start the installed ROS 2 executables as separate processes and talk to them from rclpy.

Every test gets its own ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a temporary
ROS_HOME; every process started is ended (SIGINT to its process group, then SIGKILL).
Waiting is always for an event (a message, a service, a predicate), never a fixed sleep.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros2_ws' / 'install'
# how long a node may take to log its ready line: a mapper with an empty numba cache compiles its
# rule's kernel first (about 15 s idle, several times that on a loaded 2-core machine); waited for as
# an event, so a warm start costs no more than it takes
START_TIMEOUT = 300.0
READY_LINES = {'fusion_mapper_node': 'ready (kernel loaded'}
_domains = itertools.count()


def executable(package: str, name: str) -> Path:
    """Where ``ros2 run <package> <name>`` finds the executable: install/<pkg>/lib/<pkg>/<name>."""
    path = INSTALL / package / 'lib' / package / name
    if not path.exists():
        raise FileNotFoundError(f'{path} is missing: build the workspace (bash scripts/setup_env.sh)')
    return path


def next_domain() -> int:
    """A ROS_DOMAIN_ID (1..100) no other test of this run uses at the same time."""
    return 1 + (os.getpid() * 13 + next(_domains)) % 100


class RosProcesses:
    """Processes of one test, all on one domain."""

    def __init__(self, domain: int, home: Path):
        self.domain = domain
        self.home = home
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                        ROS_HOME=str(home), RCUTILS_LOGGING_BUFFERED_STREAM='0', PYTHONUNBUFFERED='1')
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, package: str, name: str, *args: str, params: dict | None = None,
              ros_args: tuple[str, ...] = ()) -> subprocess.Popen:
        """Start an installed executable with ``--ros-args -p k:=v ...``."""
        cmd = [str(executable(package, name)), *args, '--ros-args']
        for key, value in (params or {}).items():
            if isinstance(value, bool):
                value = 'true' if value else 'false'
            elif isinstance(value, list):
                value = '[' + ','.join(f"'{v}'" if isinstance(v, str) else str(v) for v in value) + ']'
            cmd += ['-p', f'{key}:={value}']
        cmd += list(ros_args)
        log = self.home / f'{name}-{len(self.procs)}.log'
        proc = subprocess.Popen(cmd, env=self.env, stdout=log.open('w'), stderr=subprocess.STDOUT,
                                start_new_session=True, cwd=self.home)
        self.procs.append((proc, log))
        return proc

    def start_script(self, script: Path, *args: str) -> subprocess.Popen:
        """Start a Python script of the tests (a stand-in driver) on this domain, ended with the rest."""
        log = self.home / f'{script.stem}-{len(self.procs)}.log'
        proc = subprocess.Popen([sys.executable, str(script), *args], env=self.env, stdout=log.open('w'),
                                stderr=subprocess.STDOUT, start_new_session=True, cwd=self.home)
        self.procs.append((proc, log))
        return proc

    def wait_ready(self, client: Client, timeout: float = START_TIMEOUT) -> None:
        """Spin ``client`` until every node started so far that has a ready line (READY_LINES) has
        logged it, or has exited (the test's own checks then say why)."""
        for proc, log in self.procs:
            line = READY_LINES.get(log.name.rsplit('-', 1)[0])
            if line is not None:
                client.spin_until(lambda proc=proc, log=log, line=line: line in log.read_text() or
                                  proc.poll() is not None, timeout,
                                  lambda log=log: f'{log.name} to be ready\n' + self.logs())

    def logs(self) -> str:
        """Everything the processes printed (for failure messages)."""
        return '\n'.join(f'--- {log.name}\n{log.read_text()[-3000:]}' for _, log in self.procs)

    def stop(self) -> None:
        """SIGINT every process group, wait, then SIGKILL what is left."""
        for proc, _ in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        deadline = time.monotonic() + 10
        for proc, _ in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


class Client:
    """An rclpy node of the test's own, on the test's domain."""

    def __init__(self, domain: int, name: str = 'test_client'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], bool], timeout: float,
                   what: str | Callable[[], str] = 'condition') -> None:
        """Spin until predicate() is true; AssertionError after ``timeout`` seconds (``what`` may
        be a callable, so that the message shows the state at the time out)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what() if callable(what) else what}')
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float = 30.0, resend: float = 5.0):
        """Call a service (waiting for it to appear) and return the response.

        A request sent while the server's reader has not yet matched our writer is lost (DDS
        discovery is not symmetric: wait_for_service can return first), so an unanswered request
        is sent again every ``resend`` seconds; the first response to any of them is returned
        (every service called here is idempotent)."""
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {client.srv_name} did not appear')
        deadline = time.monotonic() + timeout
        futures = []
        while True:
            futures.append(client.call_async(request))
            until = min(deadline, time.monotonic() + resend)
            while not any(f.done() for f in futures) and time.monotonic() < until:
                self.executor.spin_once(timeout_sec=0.05)
            done = [f for f in futures if f.done()]
            if done:
                return done[0].result()
            if time.monotonic() >= deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for a response from {client.srv_name}')

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def mapper_counters(client: Client) -> dict:
    """Subscribe to /diagnostics; the returned dict always holds the mapper's latest counters, and
    under ``'_reports'`` how many reports have come (to await the next one)."""
    from diagnostic_msgs.msg import DiagnosticArray
    latest: dict = {}

    def on_diag(msg) -> None:
        for status in msg.status:
            if status.hardware_id == 'fusion_mapper':
                reports = latest.get('_reports', 0) + 1
                latest.clear()
                latest.update({kv.key: kv.value for kv in status.values})
                latest['_reports'] = reports
    client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    return latest


def pose_stamped(x: float, y: float, frame: str = 'odom'):
    """geometry_msgs/PoseStamped at (x, y), no rotation."""
    from geometry_msgs.msg import PoseStamped
    p = PoseStamped()
    p.header.frame_id = frame
    p.pose.position.x, p.pose.position.y = x, y
    p.pose.orientation.w = 1.0
    return p


def processes_in(folder: Path) -> list[int]:
    """PIDs of the processes whose working directory is ``folder`` (what a tool started there)."""
    found = []
    for proc in Path('/proc').iterdir():
        if proc.name.isdigit():
            try:
                if Path(os.readlink(proc / 'cwd')) == Path(folder).resolve():
                    found.append(int(proc.name))
            except OSError:           # gone meanwhile, or not ours to read
                continue
    return found

