"""Helpers shared by the bridge and LiDAR tests: poll for a condition, command like a drive loop,
and step a bridge's injected clock."""
import time


def wait_until(predicate, timeout=3.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting for " + what)
        time.sleep(0.005)


def drive_until(bridge, speed, steer, predicate, timeout=5.0, what="condition"):
    """Commands fresh every 20 ms, as a drive loop sends them, until ``predicate()`` holds."""
    deadline = time.monotonic() + timeout
    while True:
        bridge.send_command(speed, steer)
        if predicate():
            return
        if time.monotonic() > deadline:
            raise AssertionError("timed out driving until " + what)
        time.sleep(0.02)


class FakeClock:
    """A bridge's ``clock=``: time stands still until the test moves it (:func:`tick`), so the
    bridge's watchdog, status timeout and steering rate limit see exactly the time the test says.
    Start at an exact binary value and step by one (params ``command_period_s = 1 / 64``): the I/O
    thread's schedule (a sum of periods) then meets the clock exactly."""

    def __init__(self, t=64.0):
        self.t = t

    def __call__(self):
        return self.t


def tick(bridge, clock, periods=1, status=True, timeout=5.0):
    """Move ``clock`` on by ``periods`` command periods and wait (real time, generously) for the
    bridge's I/O thread to send its frame for the new time; returns that frame (a SentCommand).

    ``status``: first wait for the board's status to have been read at the current time, so the
    frame sees a status ``periods`` periods old at most (False while the board is silent)."""
    if status:
        t = clock.t
        wait_until(lambda: bridge.odometry is not None and bridge.odometry.timestamp >= t, timeout,
                   f"the board's status at t = {t:.4f}")
    clock.t += periods * bridge.params.command_period_s
    t = clock.t
    wait_until(lambda: bridge.last_sent is not None and bridge.last_sent.timestamp >= t, timeout,
               f"the bridge's frame at t = {t:.4f}")
    return bridge.last_sent


def tick_until(bridge, clock, predicate, status=True, max_ticks=1000, what="condition"):
    """Tick one period at a time until ``predicate(frame)`` holds for the frame sent; returns it."""
    for _ in range(max_ticks):
        sent = tick(bridge, clock, status=status)
        if predicate(sent):
            return sent
    raise AssertionError(f"{what}: not after {max_ticks} command periods")


def ready(bridge, clock):
    """The fake-clock `wait_ready`: tick until the bridge, having seen the board's status, holds
    the car for want of a command (every frame before that is a stop or a no-status hold)."""
    return tick_until(bridge, clock, lambda s: s.reason == "watchdog", what="the board's status")
