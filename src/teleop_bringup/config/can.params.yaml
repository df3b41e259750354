# Overrides of default.params.yaml for the `can` graph (applied after it): the CANopen masters
# of the two sites. Each site is its own bus = its own udp_multicast port (the drive's --port
# in can.yaml); the group is the default one.
# Rates: the whole graph runs at default.params.yaml's 1 kHz (`/**` rate_hz 1000): the
# hardware node's rate_hz is its SYNC rate, which it writes into the drive's 0x1006 (the
# emulated drive integrates its plant over that period, and 1000 divides its 5 kHz plant
# rate), and the controllers are discretised for the same rate. The composed sites (can.yaml)
# are what makes 1 kHz fit the two cores (docs/hardware.md, "Full graph through CAN"); with
# one process per node (8 processes) it did not, and the graph ran at 500 Hz.
# The command watchdog is 250 periods (0.25 s), not the sim nodes' 50 ms: the hardware trip
# latches (the sim node's timeout does not), and on two shared cores a stall of the site
# process of more than 50 ms happens, which would end the run with a dead site. The heartbeat
# timeout is 1 s instead of 0.3 s: while the processes start on two cores, a drive's heartbeat
# can be late by more than 0.3 s, and the trip latches.
/master/hardware:
  ros__parameters:
    role: master
    autostart: true
    can.interface: udp_multicast
    can.port: 43121
    node_id: 1
    watchdog_periods: 250
    heartbeat_timeout_s: 1.0
/slave/hardware:
  ros__parameters:
    role: slave
    autostart: true
    can.interface: udp_multicast
    can.port: 43122
    node_id: 1
    watchdog_periods: 250
    heartbeat_timeout_s: 1.0
