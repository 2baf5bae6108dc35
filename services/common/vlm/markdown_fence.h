#pragma once
// Chat models often wrap a requested JSON reply in a Markdown code fence; the reply parsers
// of the reasoner and the judger read the text inside it.

#include "absl/strings/string_view.h"

namespace clasp::vlm {

// The body of the first ``` fence in `reply` (its info string, e.g. "json", dropped; an
// unclosed fence runs to the end), or the whole reply when there is none; surrounding
// whitespace stripped. A fence with nothing after its opening line gives "".
absl::string_view StripMarkdownFence(absl::string_view reply);

}  // namespace clasp::vlm
