# Overrides of default.params.yaml for the `sim-time` graph (applied after it). Watchdogs are
# in simulated time: at 3x, 0.15 s is the 50 ms of real time of the default graph.
/**:
  ros__parameters:
    rate_hz: 250.0
    stale_timeout: 0.15
/master/sim:
  ros__parameters:
    publish_clock: true
    time_scale: 3.0
    command_timeout: 0.15
/slave/sim:
  ros__parameters:
    command_timeout: 0.15
