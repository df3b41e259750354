# The live graph in simulation, real time at 1 kHz, like `teleop experiment thesis-6.2.5-2`:
# 300 ms each way, local force feedback from the estimated environment, medium sponge.
# Format: teleop_bringup/graph_config.py. Two processes: the master site (device +
# controller) and the slave site (device + controller + estimator) with the channel, the
# emulated network, at the slave's end of the link (as on two hosts, test/graph/test_two_hosts.py);
# each composed on one executor, the device and controller wired in-process. A departure from
# DESIGN §2 ("the channel is always its own process"), measured in docs/nodes.md: the graph
# takes ~30 % of the machine less than with the channel apart. `teleop graph --apart /channel`
# runs DESIGN §2's three processes; `--layout per-node` one process per node.
# A process runs its nodes' paced work in the order listed: the channel first in the slave
# site, so that a delivery due at the slave's tick goes out before the tick's sim step and
# control period rather than after them (docs/nodes.md, session 11).
description: "thesis 6.2.5-2 live: 300 ms each way, local force feedback, medium sponge, 1 kHz"
time: real
params: [default.params.yaml]
# Under SCHED_FIFO where the user may (root, or an rtprio limit): the sites, then the channel.
# Without the permission: normal scheduling, which the default graph is sized for.
realtime: true
processes:
  - name: master
    priority: 30
    nodes:
      - {executable: teleop_sim_node, node: /master/sim}
      - {executable: teleop_master_node, node: /master/controller, priority: 25}
  - name: slave
    priority: 30
    nodes:
      - {executable: teleop_channel_node, node: /channel, priority: 28}
      - {executable: teleop_sim_node, node: /slave/sim}
      - {executable: teleop_slave_node, node: /slave/controller, priority: 25}
      - {executable: teleop_estimator_node, node: /slave/estimator, priority: 0, nice: 5}
# Scenario time 0 (`epoch`) is set on these once the graph is connected.
start: [/master/sim, /slave/sim]
# topic: [publishers, subscribers] (at least) before the graph counts as connected
expect:
  /master/slave_command: [1, 1]
  /slave/remote/slave_command: [1, 1]
  /slave/state: [1, 1]
  /master/remote/slave_state: [1, 1]
  /slave/environment: [1, 1]
  /master/remote/environment: [1, 1]
# ... and, one process per node, the links the sites wire in-process
expect_split:
  /master/device/state: [1, 1]
  /master/device/command: [1, 1]
  /slave/device/state: [1, 1]
  /slave/device/command: [1, 1]
  /slave/state: [1, 2]
