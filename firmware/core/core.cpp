// The native instantiation of the portable core (Core = BasicCore<Hal>, virtual HAL calls) and
// the default Hal::tx_frame.
#include "core_impl.h"

namespace pentabot {

bool Hal::tx_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len) {
  uint8_t buf[proto::kMaxFrameBytes];
  const uint8_t n = encode_frame(id, seq, payload, len, buf, sizeof buf);
  if (n == 0 || tx_free() < n) return false;
  return tx_write(buf, n) == n;  // a partial frame (never, after the room check) dies at the CRC
}

template class BasicCore<Hal>;

}  // namespace pentabot
