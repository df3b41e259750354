"""What the live-graph tests share."""

STARVES = (
    "starves on two cores when the whole suite runs: the composed default graph takes ~150 % "
    "of the 200 % CPU and the test's own probe another ~40 % (issue #11 open, docs/nodes.md "
    "'Measured'); passes when run on its own"
)
"""Reason of the live tests marked xfail(strict=False): they run, and report, in every suite."""
