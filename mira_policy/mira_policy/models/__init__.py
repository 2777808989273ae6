"""Networks of the policy: the shared FCN backbone, pick action values and Transport placing."""

from mira_policy.models.fcn import FCN, FCNConfig, parameter_count
from mira_policy.models.pick import PickConfig, PickNet
from mira_policy.models.transport import PlaceChoice, TransportConfig, TransportNet, fft_correlate, rotated_crops

__all__ = [
    "FCN",
    "FCNConfig",
    "PickConfig",
    "PickNet",
    "PlaceChoice",
    "TransportConfig",
    "TransportNet",
    "fft_correlate",
    "parameter_count",
    "rotated_crops",
]
