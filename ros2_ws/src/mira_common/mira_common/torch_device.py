"""The torch device a node or a command runs on: ``auto`` (CUDA when present), ``cpu`` or ``cuda[:N]``."""

from __future__ import annotations

DEVICE_CHOICES = "auto | cpu | cuda[:N]"


def torch_device(name: str | None):
    """The ``torch.device`` for ``name`` (None: ``auto``); ValueError with the reason for a device
    that is not there (CUDA asked for on a machine without it) or a name that is none."""
    import torch  # only the processes that compute pay for the import

    name = name or "auto"
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"device {name!r} is not one of {DEVICE_CHOICES}") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} asked for, but torch sees no CUDA device on this machine")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"device {name!r} asked for, but there are {torch.cuda.device_count()} CUDA devices")
    elif device.type != "cpu":
        raise ValueError(f"device {name!r} is not one of {DEVICE_CHOICES}")
    return device
