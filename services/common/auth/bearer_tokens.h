#pragma once
// Bearer tokens for CLASP's RPC edge, without gRPC: the token file format, the
// "Bearer <token>" header value, and a constant-time check against the accepted set.
//
// Token file: one token per line. Leading and trailing spaces and tabs are trimmed; blank
// lines and lines whose first non-space character is '#' are ignored. A token is 16 to
// 4096 printable ASCII characters without spaces ('!' .. '~'), so that it fits the
// authorization header unchanged. At least one token must be present.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace clasp::auth {

// Shortest token accepted: 16 characters (about 96 bits when base64 random, e.g.
// `openssl rand -base64 24` gives 32 characters).
inline constexpr size_t kMinTokenLength = 16;
// Longest token accepted (a header line must stay small).
inline constexpr size_t kMaxTokenLength = 4096;

// The tokens in `contents` (a token file's text; format above), in file order.
// INVALID_ARGUMENT naming `source` and the line number when a line is not a valid token or
// when the file holds none. Never quotes the offending line: it may be a secret.
absl::StatusOr<std::vector<std::string>> ParseTokenFile(absl::string_view contents,
                                                        absl::string_view source);

// Reads and parses the token file at `path`. NOT_FOUND / PERMISSION_DENIED naming the path
// when it cannot be read, else ParseTokenFile's errors.
absl::StatusOr<std::vector<std::string>> ReadTokenFile(const std::string& path);

// The token in an authorization header value "Bearer <token>" (scheme case-insensitive, one
// or more spaces after it). INVALID_ARGUMENT (without echoing the value) for any other form.
absl::StatusOr<absl::string_view> ParseBearerHeader(absl::string_view header_value);

// True when a and b are equal. The time taken depends on the lengths only, never on where
// the bytes differ, so that a caller cannot find a token byte by byte from response times.
bool ConstantTimeEquals(absl::string_view a, absl::string_view b);

// The accepted tokens of one service.
class TokenSet {
 public:
  explicit TokenSet(std::vector<std::string> tokens) : tokens_(std::move(tokens)) {}

  // True when `token` is one of the set. Compares against every token (no early exit), each
  // in constant time, so timing tells neither which token nor how much of one matched.
  bool Contains(absl::string_view token) const;

  bool empty() const { return tokens_.empty(); }

 private:
  std::vector<std::string> tokens_;
};

}  // namespace clasp::auth
