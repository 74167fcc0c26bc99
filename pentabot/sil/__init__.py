"""pentabot.sil: software in the loop: the simulated rig (ball world, rendered camera) closed
through the host's real control loop and the firmware (emulator or simavr): `pentabot demo`."""
