"""pentabot.firmware: Python tooling around the C++ firmware in the repository's firmware/:
finding and building its sources, the emulator process, the simavr harness, VCD traces."""
