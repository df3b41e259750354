# Overrides of default.params.yaml for the `can` graph (applied after it): the CANopen masters
# of the two sites. Each site is its own bus = its own udp_loopback port (the drive's --port
# in can.yaml); the group is the default one.
# The whole graph runs at 500 Hz. At 1 kHz on a 2-core machine it takes 112-150 % of the
# 200 % under normal scheduling (sessions 13-14, 18 runs), the two emulated drives alone
# 28-36 %, the added latency p99 is 2.3-12.3 ms and the channel's delay error p99
# 1.0-6.0 ms (the targets are 2 and 1 ms; docs/hardware.md); its tracking matches the sim
# nodes' there since session 14. On the real rig the drives are their own hardware on
# socketcan. 500 divides the drives' 5 kHz plant.
# The command watchdog is 125 periods (0.25 s), not the sim nodes' 50 ms: the hardware trip
# latches (the sim node's timeout does not), and a controller stall of more than 50 ms would
# end the run with a dead site. The heartbeat timeout is 1 s instead of 0.3 s: while the
# processes start, a drive's heartbeat can be late by more than 0.3 s, and the trip latches.
/**:
  ros__parameters:
    rate_hz: 500.0
/master/hardware:
  ros__parameters:
    role: master
    autostart: true
    can.interface: udp_loopback
    can.port: 43121
    node_id: 1
    watchdog_periods: 125
    heartbeat_timeout_s: 1.0
/slave/hardware:
  ros__parameters:
    role: slave
    autostart: true
    can.interface: udp_loopback
    can.port: 43122
    node_id: 1
    watchdog_periods: 125
    heartbeat_timeout_s: 1.0
