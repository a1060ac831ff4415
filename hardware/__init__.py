"""The hardware bridge: GRBL controller and emulator, frame sources, depth models and `CncRig`.

Imports the contract from `explore`; never imports `sim`.
"""
