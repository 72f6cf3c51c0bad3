"""The device table: every controllable device of a home, in action order (see :mod:`.base`).

Adding a device is one module here (its row: a :class:`~local_flex.system.devices.base.Device` subclass), one
entry in :data:`DEVICE_TYPES`, its parameters in :mod:`local_flex.scenario.params`, its docs and its tests; the
environment, the optimiser, the baselines, the demonstrations and the tabular aggregate read it from the table.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from local_flex.system.devices.base import KINDS, ActionDim, CvxPart, Device, Realised
from local_flex.system.devices.battery import BatteryDevice
from local_flex.system.devices.ev import EVDevice
from local_flex.system.devices.flex import FlexDevice
from local_flex.system.devices.heating import HeatingDevice

DEVICE_TYPES: tuple[Device, ...] = (EVDevice(), HeatingDevice(), FlexDevice(), BatteryDevice())
"""Every device type, in the order of the action vector."""


def active_devices(homes: Mapping[str, torch.Tensor]) -> tuple[Device, ...]:
    """The devices at least one home has (per-home parameters ``homes``), in table order.

    A device no home has is left out of the action, so a fleet without home batteries (the default) has the
    paper's three actions (battery, heating, flexible load).
    """
    return tuple(d for d in DEVICE_TYPES if bool(d.members(homes).any()))


def device(name: str) -> Device:
    """The device type called ``name``."""
    for d in DEVICE_TYPES:
        if d.name == name:
            return d
    raise KeyError(f"unknown device {name!r}; valid: {[d.name for d in DEVICE_TYPES]}")


__all__ = [
    "DEVICE_TYPES",
    "KINDS",
    "ActionDim",
    "BatteryDevice",
    "CvxPart",
    "Device",
    "EVDevice",
    "FlexDevice",
    "HeatingDevice",
    "Realised",
    "active_devices",
    "device",
]
