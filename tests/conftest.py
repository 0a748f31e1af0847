"""Test-wide settings: property tests draw the same examples on every run, so CI does not depend
on luck; `HYPOTHESIS_PROFILE=explore pytest` draws fresh random examples instead."""
import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def pytest_collection_modifyitems(session, config, items):
    """The tests against a real roscore run last: rospy.init_node changes process-wide state that
    its shutdown does not undo (a 60 s default socket timeout, its threads), and the loopback-TCP
    tests of the bridges and HIL after it then saw spurious reconnects."""
    ros = [item for item in items if item.nodeid.startswith("tests/deploy/test_ros.py::")]
    items[:] = [item for item in items if item not in ros] + ros
