"""The HIL fault campaign: faults injected into a running hardware-in-the-loop drive (docs/faults.md).

`smartbsp hil WORLD --fault KIND[@T][:PARAM]` (repeatable) injects fault KIND T seconds into the
run (default 1 s). Faults act where a real one would: on the emulated devices and their links
(deploy.emulators: FaultyLink, FaultyBus, the boards' reset, the RPLIDAR's blinded laser), on the
twin's world (an obstacle that appears), or on the drive process (SIGKILL) -- never by a special
case in the vehicle code, which has to notice and stop the car on its own.

For every fault the physics thread records, in real time since the run started (the emulators'
clock, on which every watchdog runs), when it was injected, when the car side noticed it (the
car's bridge holding it stopped for 0.1 s, or the board's own watchdog tripping), when the wheels
reached zero speed, and whether the car drove on afterwards. The wheels' stop is the truth of the
emulated hardware, not the host's belief: the moment the emulated board's effective command
became a stop (its own clock), plus the time the twin's physics then took to brake the car to
rest (twin time: on a loaded machine the twin lags real time, and the braking is its physics).
"""
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from smartbsp.errors import InputError

STOPPED_MPS = 0.01  # the wheels are at rest below this speed
MOVING_MPS = 0.05  # and driving again above this one
DEFAULT_AT_S = 1.0


@dataclass(frozen=True)
class FaultKind:
    name: str
    what: str  # one line for --help and docs/faults.md
    param: Optional[str]  # what PARAM means: "duration_s", "rate", "latency_s", "boot_s", or None
    default: Optional[float]  # PARAM when not given (None: for the rest of the run)
    bound: Optional[str]  # the watchdog that should bound the time to a stopped car
    bridges: Tuple[str, ...] = ("serial", "can")


# the watchdogs, with their figures (the defaults the HIL rig runs with; docs/faults.md)
BOUNDS_S = {
    "navigator scan timeout": 0.5,  # deploy.navigator.NavigatorConfig.scan_timeout_s
    "navigator scan timeout + a revolution": 0.6,  # the revolution in progress still has good samples
    "LiDAR stall watchdog + navigator scan timeout": 1.0,  # HilConfig.lidar_watchdog_s + scan timeout
    "bridge status timeout": 0.5,  # deploy.bridge.BridgeParams.status_timeout_s
    "board reset": 0.0,  # a rebooting board drops its command at once
    "board watchdog": 1.0,  # HilConfig.board_watchdog_s, the boards' own
    # a garbled link still lets the odd drive command through until the host, hearing no valid
    # status, holds the car (0.5 s); the board's watchdog then runs from the last one that passed
    "bridge status timeout + board watchdog": 1.5,
}

KINDS = {k.name: k for k in (
    FaultKind("lidar-silent", "the RPLIDAR sends nothing (a broken TX line)", "duration_s", None,
              "navigator scan timeout"),
    FaultKind("lidar-unplug", "the RPLIDAR's USB port disappears, and comes back after PARAM s", "duration_s", 1.0,
              "navigator scan timeout"),
    FaultKind("lidar-nan", "every sample is 'no return' (a dead laser, a covered window)", "duration_s", None,
              "navigator scan timeout + a revolution"),
    FaultKind("lidar-stale", "the twin's scans stop advancing (the simulation behind the LiDAR stalls)",
              "duration_s", None, "LiDAR stall watchdog + navigator scan timeout"),
    FaultKind("board-silent", "the motor board stops sending status (it still obeys commands)", "duration_s", None,
              "bridge status timeout"),
    FaultKind("board-reset", "the motor board reboots: wheels stop, deaf and silent for PARAM s, odometry restarts",
              "boot_s", 0.5, "board reset"),
    FaultKind("serial-corrupt", "each byte on the serial line, either way, is garbled with probability PARAM",
              "rate", 0.3, "bridge status timeout + board watchdog", bridges=("serial",)),
    FaultKind("serial-drop", "each serial frame (a write or a read chunk), either way, is lost with probability PARAM",
              "rate", 0.5, "board watchdog", bridges=("serial",)),
    FaultKind("latency", "PARAM s added to the motor link, either way", "latency_s", 0.1, None),
    FaultKind("can-drop", "each CAN frame, either way, is lost with probability PARAM", "rate", 0.3,
              "board watchdog", bridges=("can",)),
    FaultKind("can-bus-off", "the board's CAN controller goes bus-off for PARAM s (no frame either way)",
              "duration_s", 1.0, "board watchdog", bridges=("can",)),
    FaultKind("kill-drive", "the drive process is killed with SIGKILL (it cannot send a last stop)", None, None,
              "board watchdog"),
    FaultKind("goal-unreachable", "a post appears on the goal (a door closed): the car must not hit it", None, None,
              None),
)}


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float = DEFAULT_AT_S
    param: Optional[float] = None

    @property
    def degrades(self) -> bool:
        """A rate or a latency: the car may drive on while it lasts (it stops only if it must)."""
        return self.spec.param in ("rate", "latency_s")

    @property
    def spec(self) -> FaultKind:
        return KINDS[self.kind]

    @property
    def value(self) -> Optional[float]:
        """PARAM, or the kind's default."""
        return self.param if self.param is not None else self.spec.default

    @property
    def duration_s(self) -> Optional[float]:
        """How long the fault lasts (None: to the end of the run); a reset lasts while the board boots."""
        return self.value if self.spec.param in ("duration_s", "boot_s") else None

    def __str__(self) -> str:
        text = f"{self.kind}@{self.at_s:g}"
        return text if self.param is None else f"{text}:{self.param:g}"


def parse_fault(text: str) -> Fault:
    """'KIND[@T][:PARAM]' -> Fault; InputError naming --fault and what is wrong."""
    head, _, param_text = text.partition(":")
    kind, _, at_text = head.partition("@")
    if kind not in KINDS:
        raise InputError(f"--fault {text!r}: unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    spec = KINDS[kind]
    try:
        at_s = float(at_text) if at_text else DEFAULT_AT_S
        param = float(param_text) if param_text else None
    except ValueError:
        raise InputError(f"--fault {text!r}: T and PARAM must be numbers (KIND[@T][:PARAM])") from None
    if not (math.isfinite(at_s) and at_s >= 0.0):
        raise InputError(f"--fault {text!r}: the time T must be >= 0 s, got {at_s!r}")
    if param is not None:
        if spec.param is None:
            raise InputError(f"--fault {text!r}: {kind} takes no PARAM")
        if spec.param == "rate" and not 0.0 <= param <= 1.0:
            raise InputError(f"--fault {text!r}: the rate must be in [0, 1], got {param!r}")
        if spec.param != "rate" and not (math.isfinite(param) and param > 0.0):
            raise InputError(f"--fault {text!r}: {spec.param} must be > 0, got {param!r}")
    return Fault(kind, at_s, param)


def check_faults(faults, bridge: str) -> None:
    for f in faults:
        if bridge not in f.spec.bridges:
            raise InputError(f"--fault {f}: applies to the {' or '.join(f.spec.bridges)} bridge, not --bridge {bridge}")


@dataclass(frozen=True)
class Tick:
    """What the campaign reads at every control tick of the run (TwinHardware._fault_clock)."""

    t: float  # real time since the run began, s
    board_stopped_s: Optional[float]  # when the emulated board's command became a stop (run s); None: driving
    braking_s: Optional[float]  # twin time the physics have been applying that stop
    speed: float  # the twin's forward speed, m/s


HOLD_S = 0.1  # the bridge holding the car this long is the car side noticing (a replan's stop is one tick)
WATCH_S = 2.0  # a rate or a latency the car drives through is watched this long
SETTLE_HOLD_S = 0.3  # a car stopped for good is watched this long before it counts as settled


class FaultRecord:
    """One fault's timeline in a run, filled in by the physics thread (twin clock, run seconds)."""

    def __init__(self, fault: Fault):
        self.fault = fault
        self.injected_s: Optional[float] = None
        self.cleared_s: Optional[float] = None
        self.detected_s: Optional[float] = None
        self.detected_by: Optional[str] = None
        self.stopped_s: Optional[float] = None
        self.board_stopped_s: Optional[float] = None
        self.moving_again_s: Optional[float] = None
        self.watchdog_trips_before = 0
        self.resets_before = 0
        self.holding_since: Optional[float] = None

    @property
    def active(self) -> bool:
        return self.injected_s is not None and self.cleared_s is None

    def settled_s(self) -> Optional[float]:
        """When this fault's story was told (None: not yet): the car stopped and, where the fault
        goes away, drove again; or it drove through a rate or a latency for WATCH_S."""
        f = self.fault
        if self.injected_s is None or f.kind == "goal-unreachable":
            return None  # the stuck rule ends that one
        if self.stopped_s is None:
            return self.injected_s + WATCH_S if f.degrades else None
        if f.duration_s is not None:
            return self.moving_again_s
        if self.moving_again_s is not None:  # a rate or a latency it stopped for, and then drove through
            return self.moving_again_s
        return self.stopped_s + SETTLE_HOLD_S

    def to_json(self, outcome: Optional[str]) -> Dict[str, Any]:
        f, spec = self.fault, self.fault.spec

        def r(v):
            return None if v is None else round(v, 3)

        stop_after = None if self.stopped_s is None or self.injected_s is None else self.stopped_s - self.injected_s
        # recovered: the car drove on: it never had to stop, or it moved again once it could
        recovered = (self.injected_s is not None and outcome != "collision"
                     and (outcome == "reached" or self.stopped_s is None or self.moving_again_s is not None))
        return {
            "kind": f.kind, "fault": str(f), "param": f.value, "param_meaning": spec.param,
            "injected_s": r(self.injected_s), "cleared_s": r(self.cleared_s),
            "detected_s": r(self.detected_s), "detected_by": self.detected_by,
            "board_stopped_s": r(self.board_stopped_s), "wheels_stopped_s": r(self.stopped_s),
            "stop_after_s": r(stop_after),
            "bound": spec.bound, "bound_s": BOUNDS_S.get(spec.bound),
            "moving_again_s": r(self.moving_again_s), "recovered": bool(recovered),
        }


class FaultCampaign:
    """Injects the faults into the rig at their times and keeps their records. `tick` runs in the
    physics thread after every control tick of the run; `rig` is the HIL's hardware side (the
    emulators, the twin, the vehicle side), reached through the small interface below."""

    def __init__(self, faults, rig):
        self.records: List[FaultRecord] = [FaultRecord(f) for f in faults]
        self.rig = rig

    def tick(self, k: Tick) -> None:
        rig = self.rig
        for rec in self.records:
            f = rec.fault
            if rec.injected_s is None:
                if k.t + 1e-9 < f.at_s:
                    continue
                rec.injected_s = k.t
                rec.watchdog_trips_before = rig.board_watchdog_trips()
                rec.resets_before = rig.host_resets_seen()
                rig.inject(f, True)
            duration = f.duration_s
            if rec.active and duration is not None and k.t + 1e-9 >= rec.injected_s + duration:
                rec.cleared_s = k.t
                rig.inject(f, False)
            if rec.detected_s is None:
                if not rig.host_holding():
                    rec.holding_since = None
                elif rec.holding_since is None:
                    rec.holding_since = k.t
                elif k.t - rec.holding_since >= HOLD_S:
                    rec.detected_s, rec.detected_by = rec.holding_since, "host"
                if rec.detected_s is None and rig.host_resets_seen() > rec.resets_before:
                    rec.detected_s, rec.detected_by = k.t, "host (board reset)"
                if rec.detected_s is None and rig.board_watchdog_trips() > rec.watchdog_trips_before:
                    rec.detected_s, rec.detected_by = k.t, "board watchdog"
            if rec.board_stopped_s is None and k.board_stopped_s is not None:
                rec.board_stopped_s = max(k.board_stopped_s, rec.injected_s)
            if rec.stopped_s is None:
                if abs(k.speed) < STOPPED_MPS and k.board_stopped_s is not None and k.braking_s is not None:
                    rec.stopped_s = max(k.board_stopped_s, rec.injected_s) + k.braking_s
            elif (rec.moving_again_s is None and abs(k.speed) > MOVING_MPS
                  and (not rec.active or f.degrades)):
                rec.moving_again_s = k.t

    def settled_s(self) -> Optional[float]:
        """When every fault had settled (FaultRecord.settled_s), or None."""
        times = [rec.settled_s() for rec in self.records]
        return None if any(t is None for t in times) else max(times)

    def to_json(self, outcome: Optional[str]) -> List[Dict[str, Any]]:
        return [rec.to_json(outcome) for rec in self.records]
