"""The parametrised linear 7-DOF full-car model (physics only; depends on nothing of ours)."""

from fullcar.model import (
    INPUT_NAMES,
    N_INPUTS,
    N_STATES,
    STATE_NAMES,
    WARP_ROW,
    StateSpace,
    body_acceleration_output,
    continuous_model,
    corner_matrix,
    discretize_zoh,
    imu_output,
    linear_imu_model,
    warp_free,
    warp_right_vector,
)
from fullcar.params import ACTUATOR_RATE_LIMIT, FullCarParams, check_params, param_names

__all__ = [
    "ACTUATOR_RATE_LIMIT",
    "INPUT_NAMES",
    "N_INPUTS",
    "N_STATES",
    "STATE_NAMES",
    "WARP_ROW",
    "FullCarParams",
    "StateSpace",
    "body_acceleration_output",
    "check_params",
    "continuous_model",
    "corner_matrix",
    "discretize_zoh",
    "imu_output",
    "linear_imu_model",
    "param_names",
    "warp_free",
    "warp_right_vector",
]
