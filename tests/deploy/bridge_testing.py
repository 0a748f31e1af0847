"""Helpers shared by the bridge and LiDAR tests: poll for a condition, command like a drive loop."""
import time


def wait_until(predicate, timeout=3.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting for " + what)
        time.sleep(0.005)


def drive(bridge, speed, steer, duration):
    """A drive loop's worth of commands: fresh every 20 ms for ``duration``."""
    end = time.monotonic() + duration
    while time.monotonic() < end:
        bridge.send_command(speed, steer)
        time.sleep(0.02)
