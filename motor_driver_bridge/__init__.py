"""Motor driver bridge: the host/driver serial protocol (ROS-free) and, on top of it, the
simulated driver and the bridge node.

framing.py (COBS + CRC-16 frames), protocol.py (messages), link.py (host end: sequencing,
retransmission, heartbeat, statistics), device_side.py (the driver's end, for the simulated
firmware). The specification is docs/driver-protocol.md.
"""
