"""The rclpy nodes of the HIL loop: pantograph_sim, catenary, quality_monitor, recorder.

The topic, message, time and QoS contract is in docs/hil_protocol.md; the parameters
of every node (ranges, read-only at run time) are the tables of :mod:`panto_ros.nodes.params`.
"""
