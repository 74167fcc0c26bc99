"""PlatformIO dynamic build flag (platformio.ini `!python firmware/pio_build_id.py`): the build id.

Prints -DPENTABOT_BUILD_ID=0x<short commit>UL, as firmware/avr.mk and native.mk pass it, so an
image built by PlatformIO reports the same build id in identify_reply (0 outside a git checkout).
"""

import os
import subprocess

here = os.path.dirname(os.path.abspath(__file__))
try:
    rev = subprocess.run(["git", "-C", here, "rev-parse", "--short=8", "HEAD"], capture_output=True, text=True,
                         check=True).stdout.strip()
except (OSError, subprocess.CalledProcessError):
    rev = "0"
print(f"-DPENTABOT_BUILD_ID=0x{rev or '0'}UL")
