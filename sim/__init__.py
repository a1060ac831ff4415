"""The MuJoCo testbed: plate, bead configurations, scene, sensor model, `SimRig` and gym env.

Imports the contract from `explore`; never imports `hardware`.
"""
