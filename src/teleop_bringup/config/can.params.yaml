# Overrides of default.params.yaml for the `can` graph (applied after it): the CANopen masters
# of the two sites. Each site is its own bus = its own udp_multicast port (the drive's --port
# in can.yaml); the group is the default one.
# The whole graph runs at 500 Hz, not 1 kHz: on a 2-core machine the 1 kHz CAN graph (two
# CANopen masters at ~37 % of a core each, two drives at ~26 %, plus the controllers, channel
# and estimator) needs more than the two cores and the controllers starve; at 500 Hz it takes
# ~110 % (docs/hardware.md, "Full graph through CAN"). 500 divides the drives' 5 kHz plant.
# The command watchdog is 125 periods (0.25 s), not the sim nodes' 50 ms: the hardware trip
# latches (the sim node's timeout does not), and on two shared cores a controller stall of
# more than 50 ms happens, which would end the run with a dead site. The heartbeat timeout is
# 1 s instead of 0.3 s: while the eight processes start on two cores, a drive's heartbeat can
# be late by more than 0.3 s, and the trip latches.
/**:
  ros__parameters:
    rate_hz: 500.0
/master/hardware:
  ros__parameters:
    role: master
    autostart: true
    can.interface: udp_multicast
    can.port: 43121
    node_id: 1
    watchdog_periods: 125
    heartbeat_timeout_s: 1.0
/slave/hardware:
  ros__parameters:
    role: slave
    autostart: true
    can.interface: udp_multicast
    can.port: 43122
    node_id: 1
    watchdog_periods: 125
    heartbeat_timeout_s: 1.0
