"""rclpy nodes of the distributed twin: thin adapters around the model blocks.

- :mod:`.block_node`: one generic adapter (``BlockNode``) that runs any model block over ROS,
  wiring the ROS-free window discipline (:mod:`.sequencing`) and the message codec
  (:mod:`.window_codec`) to topics; ``sensor_node``, ``controller_node``, ``actuator_node``
  hold only its ``main()``, ``process_node`` adds the driven FiO2;
- :mod:`.checkpoint`: the block checkpoints a restarted block continues from;
- :mod:`.clock_node`: the coordinator (start-up handshake, ``/clock`` in lockstep or real time,
  deadlines, end of run);
- :mod:`.recorder_node`: raw recording of every twin topic into a rosbag2 MCAP file;
- :mod:`.viz_node`: the live Rerun view; :mod:`.observer_node`: predictions, residuals and
  alerts beside measurement streams; :mod:`.drive_node`: measured inputs in place of simulated
  ones; :mod:`.fit_node`: refits and retunes the running twin; :mod:`.replay_node` and
  :mod:`.replay_command`: ``copd-twin replay``; :mod:`.stream_codec`: measurement values to
  and from messages;
- :mod:`.protocol`: QoS, topic names, the status handshake, diagnostics and ``run_node``;
- :mod:`.parameters`: ROS parameters <-> model parameters.

The protocol (topics, QoS, handshake, deadlines) is described in :mod:`.protocol`.
"""
