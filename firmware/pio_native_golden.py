"""PlatformIO pre-script of [env:native]: protocol/golden.json -> golden_frames.inc for the unit tests (test_core)."""

import os
import subprocess

Import("env")  # noqa: F821 - provided by PlatformIO's SCons environment

project = env.subst("$PROJECT_DIR")  # noqa: F821
build = env.subst("$BUILD_DIR")  # noqa: F821
os.makedirs(build, exist_ok=True)
subprocess.check_call([
    env.subst("$PYTHONEXE"),  # noqa: F821
    os.path.join(project, "firmware", "tests", "golden_to_inc.py"),
    os.path.join(project, "protocol", "golden.json"),
    os.path.join(build, "golden_frames.inc"),
])
env.Append(CPPPATH=[build])  # noqa: F821
env.Append(LINKFLAGS=["-fsanitize=address,undefined"])  # noqa: F821
