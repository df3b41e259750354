# Overrides of default.params.yaml for the `can` graph (applied after it): the CANopen masters
# of the two sites. Each site is its own bus = its own udp_multicast port (the drive's --port
# in can.yaml); the group is the default one. The watchdog (50 periods = 50 ms) and the
# 1 kHz SYNC rate (from /** rate_hz) match the sim nodes' command_timeout and rate.
/master/hardware:
  ros__parameters:
    role: master
    autostart: true
    can.interface: udp_multicast
    can.port: 43121
    node_id: 1
    watchdog_periods: 50
/slave/hardware:
  ros__parameters:
    role: slave
    autostart: true
    can.interface: udp_multicast
    can.port: 43122
    node_id: 1
    watchdog_periods: 50
