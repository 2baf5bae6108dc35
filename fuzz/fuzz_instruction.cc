// The language front end: the full parse (perception grounds it) and the task intent the
// coordinator reads from it.
#include <cstddef>
#include <cstdint>
#include <string>

#include "services/common/language/instruction.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const auto parsed = clasp::language::ParseInstruction(text);
  if (parsed.ok()) (void)parsed->Describe();
  (void)clasp::language::ReadTaskIntent(text);
  return 0;
}
