"""rclpy nodes of the distributed twin: thin adapters around the model blocks.

- :mod:`.block_node`: one generic adapter (``BlockNode``) that runs any model block over ROS;
  ``sensor_node``, ``controller_node``, ``actuator_node`` and ``process_node`` only hold its
  ``main()``;
- :mod:`.clock_node`: the coordinator (start-up handshake, ``/clock`` in lockstep or real time,
  deadlines, end of run);
- :mod:`.recorder_node`: raw recording of every twin topic into a rosbag2 MCAP file;
- :mod:`.common`: QoS, topic names, the status handshake, diagnostics and ``run_node``;
- :mod:`.parameters`: ROS parameters <-> model parameters.

The protocol (topics, QoS, handshake, deadlines) is described in :mod:`.common`.
"""
