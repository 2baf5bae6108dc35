// The reasoner's JSON contract: a VLM's reply (any text, fenced or not) parsed into a grasp
// decision.
#include <cstddef>
#include <cstdint>
#include "absl/strings/string_view.h"

#include "services/common/vlm/markdown_fence.h"
#include "services/reasoner/decision_json.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view reply(reinterpret_cast<const char*>(data), size);
  (void)clasp::vlm::StripMarkdownFence(reply);
  (void)clasp::reasoner::DecisionFromJson(reply);
  return 0;
}
