"""Slave site: DOB acceleration control, RFOB, convergence terms, applies the master's delayed
command.
"""
