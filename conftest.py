"""Test-run environment: safe ROS defaults and a ROS_DOMAIN_ID distinct per test run.

Applied before any test module imports rclpy (pytest imports this file first).
"""
from lct_ff.env import apply_safe_defaults, domain_id_for_run

apply_safe_defaults(domain_id=domain_id_for_run())
