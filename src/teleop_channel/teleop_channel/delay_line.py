"""A one-way network path: items go in with a send time and come out when their delay has passed.

Used by the offline closed-loop runner (samples at 5 kHz) and by the channel node (serialized
messages); time is always passed in (s). Each scheduled delivery sits in a heap keyed by its due
time, so push and pop cost O(log n). Without ``preserve_order`` items leave in due-time order,
so jitter reorders them; with it the path is FIFO: a delivery is held until every earlier-sent
one has gone (its delivered delay then exceeds the requested one by the hold-back).
"""

from __future__ import annotations

import heapq
from itertools import count
from typing import Generic, TypeVar

import numpy as np

from teleop_channel.delay_models import DelayModel
from teleop_channel.statistics import ChannelStatistics

T = TypeVar("T")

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
        self._model = model
        self._rng = rng
        self._preserve_order = preserve_order
        self._measure_pop_time = measure_pop_time
        self._heap: list[tuple[float, int, float, float, T]] = []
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

    @property
    def pending(self) -> int:
        """Scheduled deliveries not yet popped."""
        return len(self._heap)

    def push(self, item: T, send_time: float) -> int:
        """Send ``item`` at ``send_time`` (s); returns the number of deliveries scheduled."""
        delays = self._model.deliveries(send_time, self._rng)
        self.statistics.record_sent(len(delays))
        for delay in sorted(delays) if self._preserve_order else delays:
            due = send_time + delay
            if self._preserve_order:
                due = self._last_due = max(due, self._last_due)
            heapq.heappush(self._heap, (due, next(self._seq), send_time, delay, item))
        return len(delays)

    def pop_due(self, now: float) -> list[T]:
        """Items due by ``now`` (s), in delivery-time order, each once per scheduled delivery."""
        heap = self._heap
        limit = now + DUE_TOLERANCE_S
        out: list[T] = []
        record = self.statistics.record_delivery
        while heap and heap[0][0] <= limit:
            due, _, send_time, delay, item = heapq.heappop(heap)
            record(send_time, delay, (now if self._measure_pop_time else due) - send_time)
            out.append(item)
        return out

    def next_due(self) -> float | None:
        """Due time (s) of the earliest scheduled delivery, None when nothing is pending."""
        return self._heap[0][0] if self._heap else None
