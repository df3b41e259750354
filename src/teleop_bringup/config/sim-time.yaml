# The default graph on simulated time: the master-site simulator publishes /clock and runs
# `time_scale` times faster than real time; the slave-site simulator steps on /clock, every
# other node runs with use_sim_time. At 2x the device rate is 250 Hz (500 periods per real
# second: the graph then takes about what the default graph takes at 1 kHz, docs/nodes.md);
# the 300 ms delays and all timeouts are in simulated time.
description: "the default graph on simulated time: /clock at 2x real time, 250 Hz devices"
extends: default
time: sim
params: [sim-time.params.yaml]
# /clock: one subscription per process that takes it (teleop_runtime.clock): the slave site
# with the channel (the master site drives its clock itself).
expect:
  /clock: [1, 1]
