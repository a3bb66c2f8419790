"""Test session set-up: DDS traffic stays on this machine, in a domain of this run's own, so
parallel runs and other ROS graphs on the machine do not see each other."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("JAX_PLATFORMS", "cpu")
