"""Scenarios, exact truth and sensor models: pure numpy/scipy, no ROS import."""
