# The `default` graph with both simulated device nodes replaced by the CAN path
# (docs/hardware.md, "Full graph through CAN"): per site an emulated CiA 402 drive
# (`teleop_emulated_drive`: the same LM2070 plant simulator and the same operator / material as
# the default config's sim nodes) on its own udp_loopback bus, and a `teleop_hardware_node`
# (CANopen master, CST, autostart) publishing the same device topics, composed with its
# site's controller as the sim node is in `default`: the controller's period runs on each
# drive sample in-process (teleop_runtime.composition), and the slave site also hosts the
# estimator and the channel (listed first, as in `default`). At 500 Hz (can.params.yaml says
# why not 1 kHz).
# The drives stay processes of their own: they stand for the drives' own hardware.
# One bus per site, each on a UDP port of its own.
# The drives are ROS nodes named like the sim nodes (/master/sim, /slave/sim): they take the
# scenario `epoch` and publish the ground-truth forces, so `start`, `expect` and `record` are
# those of `default`. Everything else (controllers, estimator, channel, params) is `default`.
description: "the default graph through CANopen: emulated CiA 402 drives on udp_loopback"
extends: default
params: [can.params.yaml]
processes:
  - name: master_drive
    executable: teleop_emulated_drive
    node: /master/sim
    args: [--node-id, "1", --port, "43121", --operator, --reference, cosine,
           --motion-start, "1.0", --seed, "1"]
    priority: 30
  - name: slave_drive
    executable: teleop_emulated_drive
    node: /slave/sim
    args: [--node-id, "1", --port, "43122", --material, medium_sponge,
           --contact-position, "0.01", --seed, "2"]
    priority: 30
  - name: master
    priority: 30
    nodes:
      - {executable: teleop_hardware_node, node: /master/hardware}
      - {executable: teleop_master_node, node: /master/controller, priority: 25}
  - name: slave
    priority: 30
    nodes:
      - {executable: teleop_channel_node, node: /channel, priority: 28}
      - {executable: teleop_hardware_node, node: /slave/hardware}
      - {executable: teleop_slave_node, node: /slave/controller, priority: 25}
      - {executable: teleop_estimator_node, node: /slave/estimator, priority: 0, nice: 5}
