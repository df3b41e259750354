"""Bring-up: the teleop CLI, offline closed-loop runner and scenarios, launch-free graph harness,
parameter files, bag record/replay.
"""
