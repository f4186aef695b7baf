"""A node's hot path outside rclpy's executor: a few raw subscriptions served by a wait set
of the node's own, the executor visited for everything else every HOUSEKEEPING_S.

Why: rclpy's Python executor rebuilds its wait set over all of a node's entities (services,
parameter services, timers, event handlers) at every wake-up and dispatches through tasks;
that cost ~280 us of CPU per message received in each process of a lockstep loop, against
~125 us for a wait on one persistent rcl wait set and a raw take (benchmarks/bench_stack.py,
docs/benchmarks.md). The lockstep glide is a chain of such receptions (the simulator takes
the command, the controller takes the state), so they set its pace.

Semantics kept: the same guarded callbacks are called with the same raw messages in the
order they are taken; services, parameters and timers still run in the executor, at most
EXECUTOR_VISIT_S late (one callback per visit; a node whose hot loop is active does its
periodic work in ``housekeeping``, every ``housekeeping_s``, instead of a fast timer; a loop
with no hot subscriptions, e.g. the recorder's, only sleeps between the two). A stop signal
(rclpy's handlers shut the context down) is noticed within EXECUTOR_VISIT_S.
"""
from __future__ import annotations

import time

from rclpy.callback_groups import CallbackGroup

#: Wall time between two calls of the node's ``housekeeping`` while the hot loop is active,
#: s (the lockstep simulator's watchdog and repeats: cheap, its own Python).
HOUSEKEEPING_S = 5e-3
#: Wall time between two visits of the executor (services, parameters, timers) while the hot
#: loop is active, s: each visit rebuilds the executor's wait set over all the node's
#: entities (the simulator's: ~0.5-0.9 ms of CPU; at every 5 ms that was a quarter of a
#: lockstep controller's CPU, at every 20 ms still 7 % of the lockstep simulator's, py-spy).
#: A service call or parameter change waits at most this long.
EXECUTOR_VISIT_S = 100e-3
#: Most messages taken from one subscription per wake-up (then the others get their turn).
TAKE_LIMIT = 16


class HotGroup(CallbackGroup):
    """The callback group of the hot subscriptions: the executor waits on and runs them only
    while the loop is not ``active`` (e.g. a simulator paced by its timer)."""

    def __init__(self):
        super().__init__()
        self.active = False

    def can_execute(self, entity):
        return not self.active

    def beginning_execution(self, entity):
        return not self.active

    def ending_execution(self, entity):
        pass


class HotLoop:
    """Serve ``node``'s raw subscriptions of ``group`` (each created with
    ``callback_group=loop.group``) while ``group.active``.

    Parameters
    ----------
    node : rclpy.node.Node
    housekeeping : callable, optional
        Called every ``housekeeping_s`` of wall time while active (the work of a fast timer).
    housekeeping_s : float, optional
        Wall time between two calls of ``housekeeping``, s (default HOUSEKEEPING_S). A loop
        with no subscriptions sleeps in between: a node that takes its messages in batches
        (the recorder, the markers node) then costs one wake-up per batch, not the rebuild
        of the executor's wait set that a timer of the executor costs.
    """

    def __init__(self, node, housekeeping=None, housekeeping_s=HOUSEKEEPING_S):
        self.node = node
        self.group = HotGroup()
        self.housekeeping = housekeeping
        self.housekeeping_s = float(housekeeping_s)
        self._subs = []   # (subscription, callback)
        self._wait_set = None

    def add(self, sub, callback):
        """Serve ``sub`` (raw, in ``self.group``) with ``callback(raw_bytes)``."""
        self._subs.append((sub, callback))
        self._wait_set = None

    @property
    def active(self):
        return self.group.active

    @active.setter
    def active(self, value):
        self.group.active = bool(value)

    def spin(self, executor):
        """Until the context shuts down: the hot loop while active, else the executor."""
        from rclpy.executors import ExternalShutdownException

        context = self.node.context
        next_house = next_visit = 0.0
        while context.ok():
            if not self.group.active:
                executor.spin_once(timeout_sec=0.1)
                continue
            now = time.monotonic()
            if self.housekeeping is not None and now >= next_house:
                next_house = now + self.housekeeping_s
                self.housekeeping()
                continue
            if now >= next_visit:
                next_visit = now + EXECUTOR_VISIT_S
                executor.spin_once(timeout_sec=0)
                continue
            until = min(next_house, next_visit) if self.housekeeping is not None else next_visit
            if self._subs:
                self._serve(max(0, int((until - now) * 1e9)))
            else:
                # (nothing to wait on: a stop signal shuts the context down, seen within
                # one housekeeping_s)
                time.sleep(max(0.0, until - now))
        raise ExternalShutdownException()

    def _serve(self, timeout_ns):
        """Wait at most ``timeout_ns`` for the hot subscriptions; hand on what they hold."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                            self.node.context.handle)
        ws = self._wait_set
        ws.clear_entities()
        for sub, _ in self._subs:
            with sub.handle:
                ws.add_subscription(sub.handle)
        ws.wait(timeout_ns)
        if not ws.get_ready_entities("subscription"):
            return
        for sub, callback in self._subs:
            for _ in range(TAKE_LIMIT):
                if not self.group.active:
                    return  # (a callback switched the loop off: the executor takes over)
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                callback(got[0])
