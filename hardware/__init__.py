"""The hardware bridge: GRBL controller and emulator, frame sources, depth models and `CncRig`.

Imports the contract from `explore`; never imports `sim`.
"""

import serial

# Make ``fake://`` (hardware.protocol_fake) known to ``serial.serial_for_url``.
if "hardware" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("hardware")

from hardware.rig import CncRig

__all__ = ["CncRig"]
