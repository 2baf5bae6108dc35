#include "services/common/vlm/markdown_fence.h"

#include "absl/strings/ascii.h"

namespace clasp::vlm {

absl::string_view StripMarkdownFence(absl::string_view reply) {
  absl::string_view text = absl::StripAsciiWhitespace(reply);
  const size_t open = text.find("```");
  if (open == absl::string_view::npos) return text;
  // Skip the fence and its info string ("json") up to the end of that line.
  size_t body = text.find('\n', open + 3);
  if (body == absl::string_view::npos) return absl::string_view();
  ++body;
  const size_t close = text.find("```", body);
  const absl::string_view inner =
      text.substr(body, close == absl::string_view::npos ? absl::string_view::npos : close - body);
  return absl::StripAsciiWhitespace(inner);
}

}  // namespace clasp::vlm
