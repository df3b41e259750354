"""A one-way network path: items go in with a send time and come out when their delay has passed.

Used by the offline closed-loop runner (samples at 5 kHz) and by the channel node (serialized
messages); time is always passed in (s). Deliveries leave in (due time, scheduling order). While
every new delivery is due no earlier than the last one scheduled (constant delay, a preserved
order, loss) they sit in a FIFO, O(1) per push and pop; a delivery due earlier (jitter,
duplicates) turns the pending ones into a heap, O(log n), until it drains. Without
``preserve_order`` items leave in due-time order, so jitter reorders them; with it the path is
FIFO: a delivery is held until every earlier-sent one has gone (its delivered delay then exceeds
the requested one by the hold-back).
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import MutableSequence
from functools import partial
from itertools import count
from typing import Any, Generic, TypeAlias, TypeVar

import numpy as np

from teleop_channel.delay_models import ConstantDelay, DelayModel
from teleop_channel.statistics import ChannelStatistics

T = TypeVar("T")

_Delivery: TypeAlias = tuple[float, int, float, float, T]
"""(due time, scheduling order, send time, requested delay, item), s."""

_NOTHING: list[Any] = []
"""Shared empty result of `pop_due` (callers only iterate it)."""

DUE_TOLERANCE_S = 1e-9
"""An item due up to this much after ``now`` is delivered, so that clocks built from sample
ticks (k·dt) do not miss a delivery by one tick through float rounding (s)."""


class DelayLine(Generic[T]):
    """Delays items of type ``T`` by a :class:`DelayModel`, recording :class:`ChannelStatistics`.

    ``measure_pop_time`` selects what is recorded as the delivered delay: the scheduled delivery
    time − send time (default, offline: delay error 0 up to rounding, or the FIFO hold-back), or
    ``now`` at pop − send time (a node popping on a real clock, so the error is its lateness).
    """

    def __init__(
        self,
        model: DelayModel,
        rng: np.random.Generator,
        *,
        preserve_order: bool = False,
        measure_pop_time: bool = False,
    ) -> None:
        self._rng = rng
        self._preserve_order = preserve_order
        self.set_model(model)
        self._measure_pop_time = measure_pop_time
        self._fifo: deque[_Delivery[T]] = deque()
        self._heap: list[_Delivery[T]] = []
        """Pending deliveries: in `_fifo` (sorted) or in `_heap`, never both at once."""
        self._seq = count()
        self._last_due = float("-inf")
        self.statistics = ChannelStatistics()
        """What the path has done so far; reset it at will."""

    @property
    def model(self) -> DelayModel:
        """The model applied to the next push."""
        return self._model

    def set_model(self, model: DelayModel) -> None:
        """Change the delay at run time: affects subsequent pushes, not items already in flight."""
        self._model = model
        self._constant_delay = (
            model.delay if type(model) is ConstantDelay and not self._preserve_order else None
        )
        """The delay of a plain `ConstantDelay` (no rng, one delivery): `push`'s fast path."""

    @property
    def pending(self) -> int:
        """Scheduled deliveries not yet popped."""
        return len(self._fifo) + len(self._heap)

    def push(self, item: T, send_time: float) -> int:
        """Send ``item`` at ``send_time`` (s); returns the number of deliveries scheduled."""
        delay = self._constant_delay
        if delay is not None and not self._heap:  # fast path: constant delay, sent in order
            due = send_time + delay
            fifo = self._fifo
            if not fifo or fifo[-1][0] <= due:
                self.statistics.record_sent(1)
                fifo.append((due, next(self._seq), send_time, delay, item))
                return 1
        delays = self._model.deliveries(send_time, self._rng)
        self.statistics.record_sent(len(delays))
        fifo, heap = self._fifo, self._heap
        for delay in sorted(delays) if self._preserve_order else delays:
            due = send_time + delay
            if self._preserve_order:
                due = self._last_due = max(due, self._last_due)
            entry = (due, next(self._seq), send_time, delay, item)
            if heap:
                heapq.heappush(heap, entry)
            elif not fifo or fifo[-1][0] <= due:
                fifo.append(entry)
            else:  # due before the latest: a sorted list is a heap already
                heap.extend(fifo)
                fifo.clear()
                heapq.heappush(heap, entry)
        return len(delays)

    def pop_due(self, now: float, early: float = 0.0) -> list[T]:
        """Items due by ``now`` + ``early`` (s), in delivery-time order, each once per scheduled
        delivery. With ``measure_pop_time`` the delivered delay is taken at ``now``: an item
        delivered ``early`` before it is due records a negative delay error."""
        limit = now + early + DUE_TOLERANCE_S
        fifo = self._fifo
        pending: MutableSequence[_Delivery[T]]
        if fifo:
            if fifo[0][0] > limit:
                return _NOTHING
            pending, take = fifo, fifo.popleft
        else:
            heap = self._heap
            if not heap or heap[0][0] > limit:
                return _NOTHING
            pending, take = heap, partial(heapq.heappop, heap)
        out: list[T] = []
        statistics = self.statistics
        at_pop = self._measure_pop_time
        while pending and pending[0][0] <= limit:
            due, _, send_time, delay, item = take()
            statistics.record_delivery(send_time, delay, (now if at_pop else due) - send_time)
            out.append(item)
        return out

    def next_due(self) -> float | None:
        """Due time (s) of the earliest scheduled delivery, None when nothing is pending."""
        pending = self._fifo or self._heap
        return pending[0][0] if pending else None
