// The Dynamixel Protocol 2.0 packet parser, fed what a noisy serial line could deliver: the
// input arrives in chunks whose sizes come from the input itself; every complete packet is
// taken out and its status fields read. Also the byte-unstuffing on its own.
#include <cstddef>
#include <cstdint>
#include <span>

#include "services/controller/dynamixel/dxl_packet.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace clasp::dynamixel;
  const std::span<const uint8_t> bytes(data, size);
  (void)UnstuffBytes(bytes);
  PacketParser parser;
  size_t at = 0;
  while (at < size) {
    // Chunks of 1..16 bytes, the first byte of each chunk choosing its length.
    const size_t chunk = std::min<size_t>(size - at, 1 + data[at] % 16);
    parser.Feed(bytes.subspan(at, chunk));
    at += chunk;
    while (auto packet = parser.Next()) {
      if (!packet->ok()) continue;
      (void)StatusPacketError(**packet);
      (void)StatusPacketData(**packet);
      (void)EncodePacket(**packet);
    }
  }
  return 0;
}
