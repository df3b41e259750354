"""The rclpy layer around the ROS-free core: one session, parameters, diagnostics, QoS.

- `session`: start, spin and tear down a process's nodes (one or a composed site) in one
  documented order; the EventsExecutor quirks are handled there once.
- `parameters`: a `teleop_core.parameters` table declared on a node with descriptors.
- `diagnostics`: `/diagnostics`, safe-state transitions, evaluation-only publishers.
- `contract`: the QoS of every topic, the node's clock.

Every node, `teleop bag record|play` and the graph harness's probe use these; nothing else in
the project imports rclpy's executors or initialises a context.
"""
