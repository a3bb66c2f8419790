"""ROS 2 node support shared by the stack's nodes: validated parameters, QoS, diagnostics, spin."""
