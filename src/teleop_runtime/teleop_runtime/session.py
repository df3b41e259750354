"""One rclpy session: a private context, its nodes on one EventsExecutor, one teardown.

Every process of the project starts, spins and stops through `Session`: the node processes
(`run`, one node or a composed site of several), `teleop bag record|play` and the graph
harness's probe. The order is always the same:

1. `rclpy.init` on a private `Context` with rclpy's signal handlers off (the process's own
   SIGINT/SIGTERM handler, `run`, only sets the stop flag); `environment` (discovery range,
   DDS profile), which rcl reads from the process environment at init, is applied around the
   init only and restored after;
2. nodes are built on that context and added to one `EventsExecutor` (on simulated time
   their clocks share one /clock input, `teleop_runtime.clock`); `spin_once(timeout)`
   first runs the nodes' paced work (`Wake` callbacks: a device period, a channel delivery,
   the estimator's batch) and then waits until the earliest moment any of them asks for,
   each wait counted from that wake's return;
3. `close`: each node is removed from the executor, the executor shut down, each node
   destroyed, the context shut down — bounded: if it does not finish in `TEARDOWN_LIMIT_S`,
   the process prints that the teardown stalled and exits with `EXIT_TEARDOWN_STALLED`; if
   even that cannot run (a stall holding the GIL), faulthandler dumps every thread's stack
   and exits with status 1 after `HANG_LIMIT_S`.

EventsExecutor quirks on these machines (DESIGN §7), handled here once:

- `EventsExecutor.spin()` hangs at 100 % CPU and ignores SIGINT: only `spin_once(timeout_sec)`
  is ever called.
- A KeyboardInterrupt raised inside a callback reaches the executor as "RuntimeError: Unable
  to convert call argument": signals therefore only set a flag, checked between spins.
- `destroy_node` waits, holding the GIL, while the executor still uses the node's handles:
  nodes are removed from the executor before anything is destroyed.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Self

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from teleop_core.errors import StopRequested, TeleopError

from teleop_runtime.clock import SimulatedClock
from teleop_runtime.launch import STARTUP_STOP

if TYPE_CHECKING:
    from teleop_runtime.recording import ProcessRecorder

EXIT_CONFIG = 2
"""Exit status of a process whose configuration (parameters, arguments) was rejected."""
EXIT_TEARDOWN_STALLED = 4
"""Exit status of a process whose teardown did not finish within `TEARDOWN_LIMIT_S`."""
TEARDOWN_LIMIT_S = 3.0
"""Longest a stop may take (s): the current callback, the nodes' and executor's destruction
and the middleware teardown. Fast DDS can stall there after a peer was killed."""
HANG_LIMIT_S = 4.5
"""A stall that even the teardown bound cannot interrupt (one holding the GIL) ends this long
after the stop began: faulthandler dumps every thread's Python stack and exits (status 1)."""
STACK_DUMP_SIGNAL = signal.SIGUSR1
"""Dumps every thread's Python stack to stderr, whatever the process is doing (faulthandler);
the graph harness sends it to a process that ignored SIGINT and SIGTERM before killing it."""
RECORD_VARIABLE = "TELEOP_RECORD_BAG"
"""When set, `run` records every message the process's nodes publish into a bag at this path
(`teleop_runtime.recording`: the composed recorder); the graph harness sets it per process."""
IDLE_TIMEOUT_S = 0.1
"""Longest wait in `spin_once` when no paced work asks for less (s): how soon a stop flag set
outside a callback is seen."""

Wake = Callable[[], float]
"""Does the paced work that is due and returns the longest the loop may now sleep (s)."""


@contextmanager
def scoped_environment(environment: Mapping[str, str]) -> Iterator[None]:
    """`os.environ` with `environment` applied inside the block and restored after it."""
    saved = {k: os.environ.get(k) for k in environment}
    os.environ.update(environment)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Session:
    """A private rclpy context with its nodes on one EventsExecutor (see the module doc)."""

    def __init__(
        self,
        program: str,
        args: Sequence[str] | None = None,
        *,
        domain_id: int | None = None,
        environment: Mapping[str, str] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        """Initialise rclpy on a new context; `args` are the process's ROS arguments
        (`--ros-args ...`: params files and remaps apply to every node of the session)."""
        self.program = program
        self.stop = stop if stop is not None else threading.Event()
        self.context = Context()
        with scoped_environment(environment or {}):
            rclpy.init(args=list(args) if args is not None else [], context=self.context,
                       domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = EventsExecutor(context=self.context)
        self.clock = SimulatedClock()
        """The simulated time of the session's nodes that use it (one /clock input)."""
        self.nodes: list[Node] = []
        self._wakes: list[Wake] = []
        self._closed = False

    def add(self, node: Node, wake: Wake | None = None) -> None:
        """Spin `node` (built on `self.context`); `wake` does its paced work (see `Wake`)."""
        self.clock.attach(node)
        self.executor.add_node(node)
        self.nodes.append(node)
        if wake is not None:
            self._wakes.append(wake)

    def add_wake(self, wake: Wake) -> None:
        """Run `wake` with the nodes' paced work, after theirs (a recorder's writes)."""
        self._wakes.append(wake)

    def ok(self) -> bool:
        """True until the stop flag is set or the context shuts down."""
        return self.context.ok() and not self.stop.is_set()

    def spin_once(self, timeout: float = IDLE_TIMEOUT_S) -> None:
        """Run the paced work that is due, then process callbacks until the earliest moment
        any of it (or `timeout`) asks to run again. Each wake's wait counts from its own
        return: the wakes after it take time too (a relay woken first would otherwise sleep
        past its due delivery by the sim step that follows it)."""
        clock = time.monotonic
        deadline = clock() + timeout
        for wake in self._wakes:
            wait = wake()
            deadline = min(deadline, clock() + wait)
        self.executor.spin_once(timeout_sec=max(0.0, deadline - clock()))

    def spin_for(self, seconds: float) -> None:
        """Spin for `seconds` of wall time; StopRequested when the stop flag is set."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0.0:
                return
            self.spin_once(min(left, IDLE_TIMEOUT_S))
            if not self.ok():
                raise StopRequested(f"{self.program}: stopped")

    def spin(self) -> None:
        """Spin until the stop flag is set or the context shuts down (looked at every
        `IDLE_TIMEOUT_S`: `Context.ok` takes a lock, too dear for every period)."""
        stop, context = self.stop, self.context
        next_check = 0.0
        try:
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_check:
                    if not context.ok():
                        return
                    next_check = now + IDLE_TIMEOUT_S
                self.spin_once()
        except ExternalShutdownException:
            pass

    def close(self) -> None:
        """Tear down in the documented order, bounded by `TEARDOWN_LIMIT_S`. Idempotent."""
        if self._closed:
            return
        self._closed = True
        with teardown_bound(self.program):
            for node in self.nodes:
                self.executor.remove_node(node)
            self.executor.shutdown()
            for node in self.nodes:
                node.destroy_node()
            self.nodes.clear()
            try_shutdown(context=self.context)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@contextmanager
def teardown_bound(program: str) -> Iterator[None]:
    """Exit the process with `EXIT_TEARDOWN_STALLED` (and a message saying so) if the block
    takes longer than `TEARDOWN_LIMIT_S`; the C-level hang watchdog backs it up."""
    timer = threading.Timer(TEARDOWN_LIMIT_S, _stalled, args=(program,))
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(HANG_LIMIT_S, exit=True)
    try:
        yield
    finally:
        timer.cancel()
        faulthandler.cancel_dump_traceback_later()


def _stalled(program: str) -> None:
    print(f"{program}: teardown stalled for {TEARDOWN_LIMIT_S:g} s (middleware teardown); "
          f"exiting with status {EXIT_TEARDOWN_STALLED}", file=sys.stderr, flush=True)
    os._exit(EXIT_TEARDOWN_STALLED)


class _StopOnSignal:
    """SIGINT/SIGTERM handler: sets the stop flag (once) and arms the optional bound."""

    def __init__(self, stop: threading.Event, bound_s: float | None) -> None:
        self.stop = stop
        self.bound_s = bound_s

    def __call__(self, signum: int, frame: object) -> None:
        if self.stop.is_set():
            return
        self.stop.set()
        if self.bound_s is not None:
            faulthandler.dump_traceback_later(self.bound_s, exit=True)


def stop_on_signals(
    stop: threading.Event | None = None, *, bound_s: float | None = None
) -> threading.Event:
    """Make SIGINT and SIGTERM set (and return) a stop flag instead of raising; with
    `bound_s`, a process still alive that long after the first signal dumps its stacks and
    exits (status 1), whatever it is stuck in."""
    flag = stop if stop is not None else threading.Event()
    handler = _StopOnSignal(flag, bound_s)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, handler)
    return flag


Component = tuple[Node, Wake | None]
"""A node and its paced work, as a factory builds it for a session."""
Build = Callable[[Session], Sequence[Component]]
"""Builds a process's nodes on the session's context (ConfigError on bad parameters)."""


def run(program: str, build: Build, argv: Sequence[str] | None = None) -> int:
    """Process body: session, nodes (exit 2 on bad parameters), spin until stopped, close."""
    faulthandler.enable()  # a crash in the middleware prints the Python stacks too
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    # The spin loop sees the flag within IDLE_TIMEOUT_S, then `close` bounds the teardown;
    # should the loop itself be stuck, the signal's own bound ends the process. A stop asked
    # for while the console script was still importing (`teleop_runtime.launch`) is the same
    # flag: seen here, or at the first spin.
    stop = stop_on_signals(STARTUP_STOP, bound_s=HANG_LIMIT_S + TEARDOWN_LIMIT_S)
    if stop.is_set():
        return 0
    session = Session(program, list(argv) if argv is not None else sys.argv, stop=stop)
    try:
        try:
            for node, wake in build(session):
                session.add(node, wake)
        except TeleopError as exc:
            print(f"{program}: error: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        recorder = _recorder(session)
        gc.freeze()  # start-up objects never need collecting: keeps GC passes short
        try:
            session.spin()
        finally:
            if recorder is not None:
                recorder.close()
    finally:
        session.close()
    return 0


def _recorder(session: Session) -> ProcessRecorder | None:
    """The composed recorder, when `RECORD_VARIABLE` asks for one."""
    path = os.environ.get(RECORD_VARIABLE)
    if not path or not session.nodes:
        return None
    from teleop_runtime.recording import ProcessRecorder  # noqa: PLC0415 - only when asked

    clock = session.nodes[0].get_clock()
    use_sim_time = bool(session.nodes[0].get_parameter("use_sim_time").value)
    recorder = ProcessRecorder(
        Path(path), (lambda: int(clock.now().nanoseconds)) if use_sim_time else time.time_ns)
    recorder.attach(session)
    return recorder
