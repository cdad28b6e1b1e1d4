"""The cooperative cell in simulation: servos with the Fanuc's stops, the sensor, the run loop and its log."""

from .log import Metrics, SimLog
from .servo import WRIST_ZONE, Fault, JointServo, SerialController, nearest_ik
from .simulator import (
                        DPM_MAX_CORRECTION,
                        DPM_MAX_STEP,
                        SimOptions,
                        SimResult,
                        Truth,
                        default_sensor,
                        perturbed_robot,
                        simulate,
)

__all__ = [
           "DPM_MAX_CORRECTION",
           "DPM_MAX_STEP",
           "WRIST_ZONE",
           "Fault",
           "JointServo",
           "Metrics",
           "SerialController",
           "SimLog",
           "SimOptions",
           "SimResult",
           "Truth",
           "default_sensor",
           "nearest_ik",
           "perturbed_robot",
           "simulate",
]
