"""Shared by the Crazyflie tests: the firmware bindings, or a skip that says what is missing."""

import pytest

from psta.crazyflie.firmware import FirmwareUnavailableError, bindings


def firmware_bindings():
    """The ``cffirmware`` module; skips (with the reason) without the tree or its tools.

    A build that fails with the tools present is an error, not a skip.
    """
    try:
        return bindings()
    except FirmwareUnavailableError as exc:
        pytest.skip(str(exc))
