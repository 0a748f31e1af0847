"""A car's board calibration: the parameters (0x12) and steering coefficients (0x13) the serial
bridge sends to the JetRacer board at every start and reconnect, as the vendor's driver does.

The owner sets them per car in a JSON file (``smartbsp drive --board-calibration FILE``); every
key is optional and defaults to the published driver's value::

    {"kp": 350, "ki": 120, "kd": 0, "linear_correction": 1.0, "servo_bias": 0,
     "a": -0.016073, "b": 0.176183, "c": -23.428084, "d": 1500}

The integer fields keep the published driver's ranges (its dynamic_reconfigure bounds): kp, ki,
kd 0..2000, servo_bias -500..500. docs/protocols.md describes the frames.
"""
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Union

from smartbsp.errors import InputError

from .jetracer_protocol import BoardParams, SteeringCoefficients, encode_coefficients, encode_params

INT_RANGES = {"kp": (0, 2000), "ki": (0, 2000), "kd": (0, 2000), "servo_bias": (-500, 500)}


@dataclass(frozen=True)
class BoardCalibration:
    params: BoardParams = field(default_factory=BoardParams)
    coefficients: SteeringCoefficients = field(default_factory=SteeringCoefficients)

    def frames(self) -> bytes:
        """The start-up frames in the vendor driver's order: parameters, then coefficients."""
        return encode_params(self.params) + encode_coefficients(self.coefficients)


def check_board_params(params: BoardParams) -> None:
    """ValueError naming the field if a parameter is outside the published driver's range."""
    for name, (low, high) in INT_RANGES.items():
        value = getattr(params, name)
        if not low <= value <= high:
            raise ValueError(f"{name} = {value} not in {low}..{high}")
    if not (math.isfinite(params.linear_correction) and params.linear_correction > 0):
        raise ValueError(f"linear_correction = {params.linear_correction!r} must be a finite number > 0")


def load_board_calibration(path: Union[str, Path]) -> BoardCalibration:
    """Read a calibration file; InputError naming the file and the field at fault."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"board calibration {path}: cannot read: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"board calibration {path}: not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise InputError(f"board calibration {path}: expected a JSON object of fields")
    names = {f.name: BoardParams for f in fields(BoardParams)}
    names.update({f.name: SteeringCoefficients for f in fields(SteeringCoefficients)})
    unknown = sorted(set(doc) - set(names))
    if unknown:
        raise InputError(f"board calibration {path}: unknown field {unknown[0]!r} (known: {', '.join(names)})")
    for key, value in doc.items():
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if key in INT_RANGES and not is_int:
            raise InputError(f"board calibration {path}: {key} must be an integer, got {value!r}")
        if not is_int and not isinstance(value, float):
            raise InputError(f"board calibration {path}: {key} must be a number, got {value!r}")
    params = BoardParams(**{k: v for k, v in doc.items() if names[k] is BoardParams})
    coefficients = SteeringCoefficients(**{k: float(v) for k, v in doc.items() if names[k] is SteeringCoefficients})
    calibration = BoardCalibration(params, coefficients)
    try:
        check_board_params(params)
        calibration.frames()  # every value must fit its wire field
    except ValueError as exc:
        raise InputError(f"board calibration {path}: {exc}") from None
    return calibration
