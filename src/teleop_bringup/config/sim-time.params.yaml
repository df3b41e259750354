# Overrides of default.params.yaml for the `sim-time` graph (applied after it). Watchdogs are
# in simulated time: at 2x, 0.1 s is 50 ms of real time.
/**:
  ros__parameters:
    rate_hz: 250.0
    stale_timeout: 0.1
/master/sim:
  ros__parameters:
    publish_clock: true
    time_scale: 2.0
    command_timeout: 0.1
/slave/sim:
  ros__parameters:
    command_timeout: 0.1
