// The plain-language instruction parsers: perception's (target and destination) and the
// coordinator's (task kind).
#include <cstddef>
#include <cstdint>
#include <string>

#include "services/coordinator/instruction.h"
#include "services/perception/instruction.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  (void)clasp::perception::ParseInstruction(text);
  (void)clasp::coordinator::ParseInstruction(text);
  return 0;
}
