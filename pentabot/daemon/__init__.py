"""`pentabot daemon`: the long-running host service (board + camera owner, local API,
dashboard). Layer 3: its simulated rig (`--camera sim`) uses pentabot.sil; the rig-facing
parts (rig.py, service.py, api.py) import nothing of the simulator."""
