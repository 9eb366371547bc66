"""Test-run environment, applied before any test module imports rclpy.

Tests always run on LOCALHOST discovery and on a ROS_DOMAIN_ID of their own (derived from the
pytest process id), whatever the calling shell has set, so concurrent test runs never see each
other's participants and nothing reaches the machine's network.
"""
import os

from lct_ff.env import apply_safe_defaults, domain_id_for_run

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(domain_id_for_run())
# the test process observes the graph it starts (its probes count what arrives); the nodes it
# starts take the chain's profile from their own apply_safe_defaults
apply_safe_defaults(observer=True)
