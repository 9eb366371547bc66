"""The paper's mathematics: pure numpy/scipy, no ROS import (enforced by test_layering)."""
