"""recording: rosbag2 bags written and read with rosbags (no ROS needed), and the bag_recorder
node (bag_recorder_node.py, the only module here that imports rclpy). recording.recover rescues
the bag of a killed recorder."""
from recording.reader import BagInfo, BagMessage, BagReader, NotABagError, TopicInfo
from recording.topics import DEFAULT_TOPICS, TopicFilter
from recording.writer import MACHINE_TOPIC, BagWriter

__all__ = ["BagInfo", "BagMessage", "BagReader", "BagWriter", "DEFAULT_TOPICS", "MACHINE_TOPIC",
           "NotABagError", "TopicFilter", "TopicInfo"]
