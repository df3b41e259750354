# The live graph in simulation, real time at 1 kHz, like `teleop experiment thesis-6.2.5-2`:
# 300 ms each way, local force feedback from the estimated environment, medium sponge.
# Format: teleop_bringup/graph.py (processes, params files, start nodes, expected topology).
description: "thesis 6.2.5-2 live: 300 ms each way, local force feedback, medium sponge, 1 kHz"
time: real
params: [default.params.yaml]
# The 1 kHz chain runs under SCHED_FIFO where the user may (root, or an rtprio limit): the
# simulated devices first, then the channel, then the controllers; the estimator, whose output
# is decimated, yields the CPU instead (nice). Without the permission: normal scheduling.
realtime: true
processes:
  - {name: master_sim, executable: teleop_sim_node, node: /master/sim, priority: 30}
  - {name: slave_sim, executable: teleop_sim_node, node: /slave/sim, priority: 30}
  - {name: master, executable: teleop_master_node, node: /master/controller, priority: 25}
  - {name: slave, executable: teleop_slave_node, node: /slave/controller, priority: 25}
  - {name: estimator, executable: teleop_estimator_node, node: /slave/estimator, nice: 5}
  - {name: channel, executable: teleop_channel_node, node: /channel, priority: 28}
# Scenario time 0 (`epoch`) is set on these once the graph is connected.
start: [/master/sim, /slave/sim]
# topic: [publishers, subscribers] (at least) before the graph counts as connected
expect:
  /master/device/state: [1, 1]
  /master/device/command: [1, 1]
  /slave/device/state: [1, 1]
  /slave/device/command: [1, 1]
  /master/slave_command: [1, 1]
  /slave/remote/slave_command: [1, 1]
  /slave/state: [1, 2]
  /master/remote/slave_state: [1, 1]
  /slave/environment: [1, 1]
  /master/remote/environment: [1, 1]
# what `--record` records
record:
  - /master/device/state
  - /master/device/command
  - /master/state
  - /master/slave_command
  - /master/slave_prediction
  - /master/remote/slave_state
  - /master/remote/environment
  - /master/sim/operator_force
  - /slave/device/state
  - /slave/device/command
  - /slave/state
  - /slave/remote/slave_command
  - /slave/environment
  - /slave/sim/environment_force
  - /channel/statistics
  - /diagnostics
