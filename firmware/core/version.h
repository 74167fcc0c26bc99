// Firmware version and build id reported in identify_reply (build id may be -D defined by the build).
#pragma once

#define PENTABOT_FW_MAJOR 0
#define PENTABOT_FW_MINOR 1
#define PENTABOT_FW_PATCH 0

#ifndef PENTABOT_BUILD_ID
#define PENTABOT_BUILD_ID 0UL  // the makefiles pass e.g. -DPENTABOT_BUILD_ID=0x$(git short hash)
#endif
