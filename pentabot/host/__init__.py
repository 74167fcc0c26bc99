"""pentabot.host: the rig's runtime: serial link to the board, camera, vision, calibration,
state estimation, the control loop with its safety stops, and the telemetry log. It depends
on pentabot.model and pentabot.protocol only, never on the simulator."""
