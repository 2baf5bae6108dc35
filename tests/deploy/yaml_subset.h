#pragma once
// Test helper: a parser for the subset of YAML that deploy/ uses (the Kubernetes manifests
// and the compose file), so that a test can check them without a YAML library. Supported:
// documents separated by `---`; block mappings and block sequences by indentation
// (including `- key: value` items); flow sequences and mappings (`[a, b]`, `{k: v}`), also
// spanning lines; plain, "double" and 'single' quoted scalars; `#` comments; anchors
// (`&name`) on a block value and the merge key (`<<: *name`). Anything else (block scalars
// `|`/`>`, tags, multi-line plain scalars, aliases outside `<<`) is an error naming the
// line, so the check fails loudly rather than reading a file wrongly.

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"

namespace clasp::testing {

struct YamlNode {
  enum class Kind { kScalar, kMap, kSeq };
  Kind kind = Kind::kScalar;
  std::string key;     // in a kMap's `map`: this entry's key
  std::string scalar;  // kScalar
  // kMap: the entries in file order, each with its `key` (a vector of the incomplete type
  // is allowed, a pair of it is not).
  std::vector<YamlNode> map;
  std::vector<YamlNode> seq;  // kSeq

  bool is_map() const { return kind == Kind::kMap; }
  bool is_seq() const { return kind == Kind::kSeq; }
  bool is_scalar() const { return kind == Kind::kScalar; }
  // The value of `key` in a map, or nullptr (also when this is not a map).
  const YamlNode* Find(const std::string& key) const;
  // Follows a path of map keys; nullptr when any is missing.
  const YamlNode* At(const std::vector<std::string>& keys) const;
  // A sequence of scalars as strings (empty when this is not such a sequence).
  std::vector<std::string> Strings() const;
};

// Parses every document of `text`; INVALID_ARGUMENT naming `name` and the line on input
// outside the subset.
absl::StatusOr<std::vector<YamlNode>> ParseYamlSubset(const std::string& text,
                                                      const std::string& name);

}  // namespace clasp::testing
