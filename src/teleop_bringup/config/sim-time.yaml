# The default graph on simulated time: the master-site simulator publishes /clock and runs
# `time_scale` times faster than real time; the slave-site simulator steps on /clock, every
# other node runs with use_sim_time. At 3x the device rate is 250 Hz (750 periods per real
# second, what two cores carry); the 300 ms delays and all timeouts are in simulated time.
description: "the default graph on simulated time: /clock at 3x real time, 250 Hz devices"
extends: default
time: sim
params: [sim-time.params.yaml]
expect:
  /clock: [1, 6]
