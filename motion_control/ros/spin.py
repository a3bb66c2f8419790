"""Run a node until SIGINT or SIGTERM, then shut down cleanly (exit code 0).

The signal handlers only set a flag and the executor polls it, so a signal never cuts a callback
short (rclpy's own SIGINT handling raises KeyboardInterrupt wherever it lands, which could leave
a half-written record), and SIGTERM works on a node whose executor would otherwise block.

The executor is rclpy's EventsExecutor where it exists (Jazzy's rclpy 7.1.4 on): its wait and
dispatch are C++, and a Python node's executor costs less than a quarter of the CPU the
SingleThreadedExecutor's wait-set rebuild takes per wake-up (measured 143 vs 633 us per timer
callback); eight nodes of one graph share a two-core machine with a real-time simulator.

Every node watches its parent: when the process that started it (`motion-control run`, a launch
file, a shell) dies, its parent pid changes and the node shuts down as on SIGTERM, so no node
drives the machine unsupervised; one still busy (compiling, closing) is ended ORPHAN_GRACE_S later
by a kernel timer. The watch is a thread that calls getppid() 10 times a second: about 0.04% of a core
(benchmarks/bench_parent_watch.py).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import SingleThreadedExecutor

try:
    from rclpy.experimental import EventsExecutor
except ImportError:       # rclpy before 7.1.4
    EventsExecutor = None
from rclpy.signals import SignalHandlerOptions

from motion_control.jax_cache import enable_compilation_cache
from motion_control.ros.parameters import ParameterError

POLL_S = 0.1
PARENT_POLL_S = 0.1        # a look at getppid() 10 times a second
ORPHAN_GRACE_S = 0.3       # within the 1 s an orphan may live: its exit takes the rest under load


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


class ParentWatch:
    """Shuts the node down when this process's parent has gone (it was re-parented): sets stop,
    and arms a kernel timer whose SIGALRM (default action: terminate) ends the process
    grace_s later if it is still busy (compiling at start-up, stuck closing). The timer needs
    no GIL: a thread of ours could wait for it behind a long C call."""

    def __init__(self, stop: threading.Event, grace_s: float = ORPHAN_GRACE_S):
        self.stop, self.grace_s, self.parent = stop, grace_s, os.getppid()
        self.armed = threading.Lock()
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        threading.Thread(target=self._watch, name="parent_watch", daemon=True).start()

    def orphaned(self) -> bool:
        return os.getppid() != self.parent

    def _watch(self) -> None:
        while not self.orphaned():
            time.sleep(PARENT_POLL_S)
        self.shut_down()

    def shut_down(self) -> None:
        if self.armed.acquire(blocking=False):
            signal.setitimer(signal.ITIMER_REAL, self.grace_s)
            print(f"parent process {self.parent} is gone: shutting down", file=sys.stderr, flush=True)
            self.stop.set()


def stop_on_signals_or_orphan() -> threading.Event:
    """stop_on_signals and a ParentWatch; the SIGTERM of the parent-death signal (graph.py)
    arms the watch's timer at once, before the watch's next look."""
    stop = stop_on_signals()
    watch = ParentWatch(stop)

    def on_term(*_):
        if watch.orphaned():
            watch.shut_down()
        stop.set()
    signal.signal(signal.SIGTERM, on_term)
    return stop


def spin_until(node, done: Callable[[], bool], poll_s: float = POLL_S) -> None:
    """Spin node until done() is true, polling so that signal handlers get to run."""
    executor = (EventsExecutor or SingleThreadedExecutor)(context=node.context)
    executor.add_node(node)
    try:
        while not done() and node.context.ok():
            executor.spin_once(timeout_sec=poll_s)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def run(node_factory, args=None) -> int:
    """Create the node, spin it until a signal, then close() it (if it has one) and exit.

    A refused start-up parameter exits with code 2 and the reason on stderr."""
    stop = stop_on_signals_or_orphan()
    enable_compilation_cache()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = node_factory()
        spin_until(node, stop.is_set)
    except (ParameterError, InvalidParameterTypeException) as error:
        print(f"refused parameter: {error}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
