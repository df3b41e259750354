# The `default` graph with both simulated device nodes replaced by the CAN path
# (docs/hardware.md, "Full graph through CAN"), with the structure of `default` (DESIGN §2,
# "Nodes and processes"): per site one process composing the `teleop_hardware_node` (CANopen
# master, CST, autostart) with the site controller (and, at the slave, the estimator), the
# hardware node serving its controller in-process each drive cycle through the same interface
# as the sim node (teleop_runtime.composition); the channel is its own process. The emulated
# CiA 402 drives (`teleop_emulated_drive`: the same LM2070 plant simulator and the same
# operator / material as the default config's sim nodes) are the drives' own hardware: one
# process each, on its own udp_multicast bus, with their options as args. Everything runs at
# 1 kHz like `default` (can.params.yaml). udp_multicast buses are separated by UDP port, not
# by group: one port per site.
# The drives are ROS nodes named like the sim nodes (/master/sim, /slave/sim): they take the
# scenario `epoch` and publish the ground-truth forces, so `start`, `expect` and `record` are
# those of `default`. Everything else (controllers, estimator, channel, params) is `default`.
# `teleop graph --config can --layout per-node` runs every node in its own process (the hardware
# node on the drive's PC); its device links are then `expect_split`'s DDS topics.
description: "the default graph through CANopen: emulated CiA 402 drives on udp_multicast"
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
      - {executable: teleop_hardware_node, node: /slave/hardware}
      - {executable: teleop_slave_node, node: /slave/controller, priority: 25}
      - {executable: teleop_estimator_node, node: /slave/estimator, priority: 0, nice: 5}
  - {name: channel, executable: teleop_channel_node, node: /channel, priority: 28}
