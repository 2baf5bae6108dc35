#include "tests/deploy/yaml_subset.h"

#include <cctype>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace clasp::testing {

const YamlNode* YamlNode::Find(const std::string& key) const {
  if (!is_map()) return nullptr;
  for (const YamlNode& entry : map) {
    if (entry.key == key) return &entry;
  }
  return nullptr;
}

const YamlNode* YamlNode::At(const std::vector<std::string>& keys) const {
  const YamlNode* node = this;
  for (const std::string& key : keys) {
    if (node == nullptr) return nullptr;
    node = node->Find(key);
  }
  return node;
}

std::vector<std::string> YamlNode::Strings() const {
  std::vector<std::string> out;
  if (!is_seq()) return out;
  for (const YamlNode& item : seq) {
    if (!item.is_scalar()) return {};
    out.push_back(item.scalar);
  }
  return out;
}

namespace {

struct Line {
  int number = 0;  // 1-based, for errors
  int indent = 0;
  std::string text;  // without indentation, comment and trailing spaces
};

// Removes a `#` comment (at the start or after a blank, outside quotes).
std::string StripComment(const std::string& line) {
  char quote = 0;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quote != 0) {
      if (c == '\\' && quote == '"') {
        ++i;
      } else if (c == quote) {
        quote = 0;
      }
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '#' && (i == 0 || std::isspace(static_cast<unsigned char>(line[i - 1])))) {
      return line.substr(0, i);
    }
  }
  return line;
}

// Net count of open brackets outside quotes.
int BracketDepth(const std::string& s) {
  int depth = 0;
  char quote = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (quote != 0) {
      if (c == '\\' && quote == '"') {
        ++i;
      } else if (c == quote) {
        quote = 0;
      }
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '[' || c == '{') {
      ++depth;
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return depth;
}

// Position of the `:` that ends a block mapping key (followed by a blank or the end, outside
// quotes and brackets), or npos.
size_t KeyColon(const std::string& s) {
  char quote = 0;
  int depth = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (quote != 0) {
      if (c == '\\' && quote == '"') {
        ++i;
      } else if (c == quote) {
        quote = 0;
      }
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '[' || c == '{') {
      ++depth;
    } else if (c == ']' || c == '}') {
      --depth;
    } else if (c == ':' && depth == 0 && (i + 1 == s.size() || s[i + 1] == ' ')) {
      return i;
    }
  }
  return std::string::npos;
}

// Parses one flow collection or scalar of a flow context, from s[pos].
class FlowParser {
 public:
  explicit FlowParser(const std::string& s) : s_(s) {}

  absl::StatusOr<YamlNode> ParseAll() {
    absl::StatusOr<YamlNode> node = Value(",]}");
    if (!node.ok()) return node;
    SkipBlanks();
    if (pos_ != s_.size()) return Error("text after the value");
    return node;
  }

 private:
  absl::Status Error(const std::string& what) const {
    return absl::InvalidArgumentError(absl::StrCat(what, " at column ", pos_ + 1));
  }
  void SkipBlanks() {
    while (pos_ < s_.size() && s_[pos_] == ' ') ++pos_;
  }

  absl::StatusOr<YamlNode> Value(const std::string& stops) {
    SkipBlanks();
    if (pos_ >= s_.size()) return Error("missing value");
    if (s_[pos_] == '[') return Sequence();
    if (s_[pos_] == '{') return Mapping();
    YamlNode node;
    absl::StatusOr<std::string> scalar = Scalar(stops);
    if (!scalar.ok()) return scalar.status();
    node.scalar = *scalar;
    return node;
  }

  absl::StatusOr<std::string> Scalar(const std::string& stops) {
    SkipBlanks();
    if (pos_ < s_.size() && (s_[pos_] == '"' || s_[pos_] == '\'')) return Quoted();
    const size_t start = pos_;
    while (pos_ < s_.size() && !absl::StrContains(stops, s_[pos_])) ++pos_;
    return std::string(absl::StripAsciiWhitespace(s_.substr(start, pos_ - start)));
  }

  absl::StatusOr<std::string> Quoted() {
    const char quote = s_[pos_++];
    std::string out;
    while (pos_ < s_.size()) {
      const char c = s_[pos_++];
      if (quote == '"' && c == '\\' && pos_ < s_.size()) {
        const char e = s_[pos_++];
        out += e == 'n' ? '\n' : e == 't' ? '\t' : e;
      } else if (c == quote && quote == '\'' && pos_ < s_.size() && s_[pos_] == '\'') {
        out += '\'';
        ++pos_;
      } else if (c == quote) {
        return out;
      } else {
        out += c;
      }
    }
    return Error("unterminated quote");
  }

  // After an item: `,` (then the next item or the close) or the close itself.
  absl::StatusOr<bool> NextOrClose(char close) {
    SkipBlanks();
    if (pos_ < s_.size() && s_[pos_] == close) {
      ++pos_;
      return true;
    }
    if (pos_ >= s_.size() || s_[pos_] != ',')
      return Error(absl::StrCat("expected , or ", std::string(1, close)));
    ++pos_;
    SkipBlanks();
    if (pos_ < s_.size() && s_[pos_] == close) {  // trailing comma
      ++pos_;
      return true;
    }
    return false;
  }

  absl::StatusOr<YamlNode> Sequence() {
    YamlNode node;
    node.kind = YamlNode::Kind::kSeq;
    ++pos_;
    SkipBlanks();
    if (pos_ < s_.size() && s_[pos_] == ']') {
      ++pos_;
      return node;
    }
    while (true) {
      absl::StatusOr<YamlNode> item = Value(",]");
      if (!item.ok()) return item;
      node.seq.push_back(*std::move(item));
      absl::StatusOr<bool> closed = NextOrClose(']');
      if (!closed.ok()) return closed.status();
      if (*closed) return node;
    }
  }

  absl::StatusOr<YamlNode> Mapping() {
    YamlNode node;
    node.kind = YamlNode::Kind::kMap;
    ++pos_;
    SkipBlanks();
    if (pos_ < s_.size() && s_[pos_] == '}') {
      ++pos_;
      return node;
    }
    while (true) {
      absl::StatusOr<std::string> key = Scalar(":,}");
      if (!key.ok()) return key.status();
      if (pos_ >= s_.size() || s_[pos_] != ':') return Error("expected : after a key");
      ++pos_;
      absl::StatusOr<YamlNode> value = Value(",}");
      if (!value.ok()) return value;
      value->key = *key;
      node.map.push_back(*std::move(value));
      absl::StatusOr<bool> closed = NextOrClose('}');
      if (!closed.ok()) return closed.status();
      if (*closed) return node;
    }
  }

  const std::string& s_;
  size_t pos_ = 0;
};

bool IsSeqItem(const std::string& text) { return text == "-" || absl::StartsWith(text, "- "); }

// Parses the block structure of one document.
class BlockParser {
 public:
  BlockParser(std::vector<Line> lines, std::string name)
      : lines_(std::move(lines)), name_(std::move(name)) {}

  absl::StatusOr<YamlNode> ParseDocument() {
    if (lines_.empty()) return YamlNode{};
    absl::StatusOr<YamlNode> node = Block(lines_[0].indent);
    if (node.ok() && pos_ < lines_.size()) return Error(lines_[pos_], "unexpected indentation");
    return node;
  }

 private:
  absl::Status Error(const Line& line, const std::string& what) const {
    return absl::InvalidArgumentError(
        absl::StrCat(name_, ":", line.number, ": ", what, ": '", line.text, "'"));
  }

  absl::StatusOr<YamlNode> Block(int indent) {
    return IsSeqItem(lines_[pos_].text) ? Sequence(indent) : Mapping(indent);
  }

  absl::StatusOr<YamlNode> Mapping(int indent) {
    YamlNode node;
    node.kind = YamlNode::Kind::kMap;
    while (pos_ < lines_.size() && lines_[pos_].indent == indent && !IsSeqItem(lines_[pos_].text)) {
      const Line line = lines_[pos_++];
      const size_t colon = KeyColon(line.text);
      if (colon == std::string::npos) return Error(line, "expected key: value");
      absl::StatusOr<std::string> key =
          Unquote(std::string(absl::StripAsciiWhitespace(line.text.substr(0, colon))));
      if (!key.ok()) return Error(line, "bad key");
      const std::string rest(absl::StripAsciiWhitespace(line.text.substr(colon + 1)));
      if (*key == "<<") {
        if (absl::Status merged = Merge(line, rest, node); !merged.ok()) return merged;
        continue;
      }
      absl::StatusOr<YamlNode> value = Value(line, rest, indent);
      if (!value.ok()) return value;
      Set(node, *key, *std::move(value));
    }
    if (pos_ < lines_.size() && lines_[pos_].indent > indent) {
      return Error(lines_[pos_], "unexpected indentation");
    }
    return node;
  }

  // An explicit key replaces the same key brought in by a merge.
  static void Set(YamlNode& map, const std::string& key, YamlNode value) {
    value.key = key;
    for (YamlNode& entry : map.map) {
      if (entry.key == key) {
        entry = std::move(value);
        return;
      }
    }
    map.map.push_back(std::move(value));
  }

  absl::Status Merge(const Line& line, const std::string& rest, YamlNode& into) {
    if (rest.empty() || rest[0] != '*') return Error(line, "<< takes an alias (*name)");
    auto anchor = anchors_.find(rest.substr(1));
    if (anchor == anchors_.end() || !anchor->second.is_map()) {
      return Error(line, "unknown or non-mapping anchor");
    }
    for (const YamlNode& entry : anchor->second.map) Set(into, entry.key, entry);
    return absl::OkStatus();
  }

  absl::StatusOr<YamlNode> Sequence(int indent) {
    YamlNode node;
    node.kind = YamlNode::Kind::kSeq;
    while (pos_ < lines_.size() && lines_[pos_].indent == indent && IsSeqItem(lines_[pos_].text)) {
      Line& line = lines_[pos_];
      const std::string item(absl::StripAsciiWhitespace(line.text.substr(1)));
      const bool inline_map = !item.empty() && item[0] != '[' && item[0] != '{' && item[0] != '"' &&
                              item[0] != '\'' && KeyColon(item) != std::string::npos;
      if (inline_map) {
        // `- key: value`: the item is a mapping whose keys sit where `key` starts.
        line.indent += static_cast<int>(line.text.size() - item.size());
        line.text = item;
        absl::StatusOr<YamlNode> map = Mapping(line.indent);
        if (!map.ok()) return map;
        node.seq.push_back(*std::move(map));
        continue;
      }
      const Line copy = line;
      ++pos_;
      absl::StatusOr<YamlNode> value = Value(copy, item, indent);
      if (!value.ok()) return value;
      node.seq.push_back(*std::move(value));
    }
    if (pos_ < lines_.size() && lines_[pos_].indent > indent) {
      return Error(lines_[pos_], "unexpected indentation");
    }
    return node;
  }

  // The value after `key:` or `- ` on `line` (whose block has `indent`).
  absl::StatusOr<YamlNode> Value(const Line& line, std::string rest, int indent) {
    std::string anchor;
    if (!rest.empty() && rest[0] == '&') {
      const size_t end = rest.find(' ');
      anchor = rest.substr(1, end == std::string::npos ? std::string::npos : end - 1);
      rest =
          end == std::string::npos ? "" : std::string(absl::StripAsciiWhitespace(rest.substr(end)));
    }
    absl::StatusOr<YamlNode> value = InlineOrNested(line, rest, indent);
    if (value.ok() && !anchor.empty()) anchors_[anchor] = *value;
    return value;
  }

  absl::StatusOr<YamlNode> InlineOrNested(const Line& line, std::string rest, int indent) {
    if (rest.empty()) {
      // A nested block: deeper, or a sequence at the key's own indentation.
      if (pos_ < lines_.size() && (lines_[pos_].indent > indent ||
                                   (lines_[pos_].indent == indent && IsSeqItem(lines_[pos_].text) &&
                                    !IsSeqItem(line.text)))) {
        return Block(lines_[pos_].indent);
      }
      return YamlNode{};  // null
    }
    if (rest[0] == '*' || rest[0] == '|' || rest[0] == '>' || rest[0] == '!' || rest[0] == '&') {
      return Error(line, "outside the supported subset");
    }
    // A plain scalar in block context runs to the end of the line (`${A:-b}` included).
    if (rest[0] != '[' && rest[0] != '{' && rest[0] != '"' && rest[0] != '\'') {
      YamlNode scalar;
      scalar.scalar = rest;
      return scalar;
    }
    // A flow collection may continue on the following lines until its brackets close.
    while (BracketDepth(rest) > 0 && pos_ < lines_.size()) {
      rest += " " + lines_[pos_++].text;
    }
    absl::StatusOr<YamlNode> parsed = FlowParser(rest).ParseAll();
    if (!parsed.ok()) return Error(line, std::string(parsed.status().message()));
    return parsed;
  }

  static absl::StatusOr<std::string> Unquote(const std::string& s) {
    absl::StatusOr<YamlNode> node = FlowParser(s).ParseAll();
    if (!node.ok()) return node.status();
    return node->scalar;
  }

  std::vector<Line> lines_;
  std::string name_;
  size_t pos_ = 0;
  std::map<std::string, YamlNode> anchors_;
};

}  // namespace

absl::StatusOr<std::vector<YamlNode>> ParseYamlSubset(const std::string& text,
                                                      const std::string& name) {
  std::vector<std::vector<Line>> documents(1);
  int number = 0;
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    ++number;
    const std::string stripped(absl::StripTrailingAsciiWhitespace(StripComment(std::string(raw))));
    if (absl::StrContains(stripped, '\t')) {
      return absl::InvalidArgumentError(absl::StrCat(name, ":", number, ": tab character"));
    }
    if (stripped == "---") {
      documents.emplace_back();
      continue;
    }
    const size_t first = stripped.find_first_not_of(' ');
    if (first == std::string::npos) continue;
    documents.back().push_back({number, static_cast<int>(first), stripped.substr(first)});
  }
  std::vector<YamlNode> parsed;
  for (std::vector<Line>& lines : documents) {
    if (lines.empty()) continue;
    absl::StatusOr<YamlNode> doc = BlockParser(std::move(lines), name).ParseDocument();
    if (!doc.ok()) return doc.status();
    parsed.push_back(*std::move(doc));
  }
  return parsed;
}

}  // namespace clasp::testing
