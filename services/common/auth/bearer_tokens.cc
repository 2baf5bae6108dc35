#include "services/common/auth/bearer_tokens.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace clasp::auth {
namespace {

absl::string_view TrimSpacesAndTabs(absl::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) {
    s.remove_prefix(1);
  }
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

bool IsTokenChar(char c) { return c >= '!' && c <= '~'; }

}  // namespace

absl::StatusOr<std::vector<std::string>> ParseTokenFile(absl::string_view contents,
                                                        absl::string_view source) {
  std::vector<std::string> tokens;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(contents, '\n')) {
    ++line_number;
    line = TrimSpacesAndTabs(line);
    if (line.empty() || line.front() == '#') continue;
    const auto where = [&] { return absl::StrCat(source, ":", line_number, ": "); };
    for (char c : line) {
      if (!IsTokenChar(c)) {
        return absl::InvalidArgumentError(absl::StrCat(
            where(), "a token may hold printable ASCII only, without spaces (one per line)"));
      }
    }
    if (line.size() < kMinTokenLength || line.size() > kMaxTokenLength) {
      return absl::InvalidArgumentError(absl::StrCat(where(), "a token must be ", kMinTokenLength,
                                                     " to ", kMaxTokenLength,
                                                     " characters, this one has ", line.size()));
    }
    tokens.emplace_back(line);
  }
  if (tokens.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": no token (one per line)"));
  }
  return tokens;
}

absl::StatusOr<std::vector<std::string>> ReadTokenFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    const std::string why = absl::StrCat(path, ": cannot read (", std::strerror(err), ")");
    return err == EACCES ? absl::PermissionDeniedError(why) : absl::NotFoundError(why);
  }
  std::ostringstream contents;
  contents << in.rdbuf();
  return ParseTokenFile(contents.str(), path);
}

absl::StatusOr<absl::string_view> ParseBearerHeader(absl::string_view header_value) {
  constexpr absl::string_view kScheme = "bearer ";
  const absl::Status malformed = absl::InvalidArgumentError(
      "authorization: expected 'Bearer <token>' (one token of printable ASCII, no spaces)");
  if (header_value.size() <= kScheme.size() ||
      !absl::EqualsIgnoreCase(header_value.substr(0, kScheme.size()), kScheme)) {
    return malformed;
  }
  absl::string_view token = header_value.substr(kScheme.size());
  while (!token.empty() && token.front() == ' ') token.remove_prefix(1);
  if (token.empty() || token.size() > kMaxTokenLength) return malformed;
  for (char c : token) {
    if (!IsTokenChar(c)) return malformed;
  }
  return token;
}

bool ConstantTimeEquals(absl::string_view a, absl::string_view b) {
  // Every byte of the longer input is visited and differences are OR-ed together; a
  // length difference is folded in rather than returned early. volatile keeps the compiler
  // from turning the loop into an early-exit memcmp.
  const size_t n = a.size() > b.size() ? a.size() : b.size();
  volatile unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff = diff | static_cast<unsigned char>(x ^ y);
  }
  return diff == 0;
}

bool TokenSet::Contains(absl::string_view token) const {
  bool found = false;
  for (const std::string& accepted : tokens_) {
    found = ConstantTimeEquals(accepted, token) || found;  // no short circuit on the compare
  }
  return found;
}

}  // namespace clasp::auth
