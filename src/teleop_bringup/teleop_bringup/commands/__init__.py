"""Subcommands of `teleop`: each module has `add_arguments(parser)` that sets `run`.

Modules import their heavy dependencies inside `run`, so building the parser stays cheap.
"""
