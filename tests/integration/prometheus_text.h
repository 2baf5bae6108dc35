#pragma once
// Test helpers for Prometheus metrics: a strict parser of the text exposition format (0.0.4)
// and a plain-socket HTTP GET of /metrics. Strict on purpose: a scrape that Prometheus would
// reject must fail the test, so every line is checked, not only the ones a test reads.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace clasp::testing {

struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0.0;
};

struct Exposition {
  std::map<std::string, std::string> types;  // family -> counter, gauge, histogram, ...
  std::vector<Sample> samples;

  // The sum of the samples named `name` whose labels include every pair of `match`.
  double Sum(const std::string& name, const std::map<std::string, std::string>& match = {}) const {
    double sum = 0.0;
    for (const Sample& s : samples) {
      if (s.name != name) continue;
      bool all = true;
      for (const auto& [k, v] : match) {
        auto it = s.labels.find(k);
        all = all && it != s.labels.end() && it->second == v;
      }
      if (all) sum += s.value;
    }
    return sum;
  }
  // Whether some sample of any name carries label `key` = `value`.
  bool HasLabelValue(const std::string& key, const std::string& value) const {
    for (const Sample& s : samples) {
      auto it = s.labels.find(key);
      if (it != s.labels.end() && it->second == value) return true;
    }
    return false;
  }
};

namespace prometheus_text_internal {

inline bool IsMetricName(const std::string& s) {
  if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_' || s[0] == ':'))
    return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == ':')) return false;
  }
  return true;
}

inline bool IsLabelName(const std::string& s) {
  if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_')) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_')) return false;
  }
  return true;
}

// A sample value: a decimal float, or NaN / +Inf / -Inf (any case, as Prometheus reads them).
inline bool ParseValue(const std::string& s, double* out) {
  const std::string lower = absl::AsciiStrToLower(s);
  if (lower == "nan") {
    *out = std::nan("");
    return true;
  }
  if (lower == "+inf" || lower == "inf") {
    *out = INFINITY;
    return true;
  }
  if (lower == "-inf") {
    *out = -INFINITY;
    return true;
  }
  return absl::SimpleAtod(s, out) && !s.empty() &&
         (std::isdigit(static_cast<unsigned char>(s.back())) || s.back() == '.');
}

// `{k="v",...}` from position *pos (at '{'); leaves *pos after '}'.
inline absl::Status ParseLabels(const std::string& line, size_t* pos,
                                std::map<std::string, std::string>* labels) {
  size_t i = *pos + 1;
  while (i < line.size() && line[i] != '}') {
    const size_t eq = line.find('=', i);
    if (eq == std::string::npos) return absl::InvalidArgumentError("label without '='");
    const std::string key = line.substr(i, eq - i);
    if (!IsLabelName(key))
      return absl::InvalidArgumentError(absl::StrCat("label name '", key, "'"));
    if (eq + 1 >= line.size() || line[eq + 1] != '"') {
      return absl::InvalidArgumentError("label value not quoted");
    }
    std::string value;
    size_t j = eq + 2;
    for (; j < line.size() && line[j] != '"'; ++j) {
      if (line[j] == '\\') {
        if (++j >= line.size()) return absl::InvalidArgumentError("dangling escape");
        const char e = line[j];
        if (e != '\\' && e != '"' && e != 'n') return absl::InvalidArgumentError("bad escape");
        value += e == 'n' ? '\n' : e;
      } else {
        value += line[j];
      }
    }
    if (j >= line.size()) return absl::InvalidArgumentError("unterminated label value");
    if (!labels->emplace(key, value).second) {
      return absl::InvalidArgumentError(absl::StrCat("label '", key, "' twice"));
    }
    i = j + 1;
    if (i < line.size() && line[i] == ',') ++i;
  }
  if (i >= line.size()) return absl::InvalidArgumentError("unterminated label set");
  *pos = i + 1;
  return absl::OkStatus();
}

// The family a sample belongs to: histogram and summary samples carry suffixes.
inline std::string FamilyOf(const std::string& name,
                            const std::map<std::string, std::string>& types) {
  if (types.count(name) > 0) return name;
  for (const char* suffix : {"_bucket", "_sum", "_count"}) {
    if (absl::EndsWith(name, suffix)) {
      const std::string base = name.substr(0, name.size() - std::string(suffix).size());
      auto it = types.find(base);
      if (it != types.end() && (it->second == "histogram" || it->second == "summary")) return base;
    }
  }
  return "";
}

inline absl::Status ParseComment(const std::string& line, Exposition* out,
                                 const std::set<std::string>& sampled) {
  const std::vector<std::string> parts = absl::StrSplit(line, absl::MaxSplits(' ', 3));
  if (parts.size() < 2 || (parts[1] != "HELP" && parts[1] != "TYPE")) return absl::OkStatus();
  if (parts.size() < 3 || !IsMetricName(parts[2])) {
    return absl::InvalidArgumentError("HELP/TYPE without a valid metric name");
  }
  if (parts[1] == "HELP") return absl::OkStatus();
  static const std::set<std::string> kTypes = {"counter", "gauge", "histogram", "summary",
                                               "untyped"};
  if (parts.size() != 4 || kTypes.count(parts[3]) == 0) {
    return absl::InvalidArgumentError("TYPE names no known type");
  }
  if (sampled.count(parts[2]) > 0) return absl::InvalidArgumentError("TYPE after its samples");
  if (!out->types.emplace(parts[2], parts[3]).second) {
    return absl::InvalidArgumentError("TYPE twice");
  }
  return absl::OkStatus();
}

inline absl::Status ParseSample(const std::string& line, Exposition* out,
                                std::set<std::string>* sampled) {
  Sample s;
  size_t pos = 0;
  while (pos < line.size() && line[pos] != '{' && line[pos] != ' ') ++pos;
  s.name = line.substr(0, pos);
  if (!IsMetricName(s.name)) return absl::InvalidArgumentError("metric name");
  if (pos < line.size() && line[pos] == '{') {
    if (absl::Status st = ParseLabels(line, &pos, &s.labels); !st.ok()) return st;
  }
  if (pos >= line.size() || line[pos] != ' ') return absl::InvalidArgumentError("no value");
  const std::vector<std::string> rest = absl::StrSplit(line.substr(pos + 1), ' ');
  if (rest.empty() || rest.size() > 2) return absl::InvalidArgumentError("value [timestamp]");
  if (!ParseValue(rest[0], &s.value)) {
    return absl::InvalidArgumentError(absl::StrCat("value '", rest[0], "'"));
  }
  int64_t timestamp_ms = 0;
  if (rest.size() == 2 && !absl::SimpleAtoi(rest[1], &timestamp_ms)) {
    return absl::InvalidArgumentError("timestamp");
  }
  const std::string family = FamilyOf(s.name, out->types);
  if (family.empty()) return absl::InvalidArgumentError("sample without a TYPE line");
  if (out->types.at(family) == "histogram" && absl::EndsWith(s.name, "_bucket") &&
      s.labels.count("le") == 0) {
    return absl::InvalidArgumentError("histogram bucket without le");
  }
  sampled->insert(family);
  out->samples.push_back(std::move(s));
  return absl::OkStatus();
}

}  // namespace prometheus_text_internal

// Parses a whole scrape. INVALID_ARGUMENT naming the line number and the fault for any line
// that is not a HELP/TYPE/comment line or a well-formed sample of a family typed before it.
inline absl::StatusOr<Exposition> ParseExposition(const std::string& text) {
  namespace pi = prometheus_text_internal;
  Exposition out;
  std::set<std::string> sampled;
  int number = 0;
  for (const absl::string_view view : absl::StrSplit(text, '\n')) {
    ++number;
    const std::string line(view);
    if (line.empty()) continue;
    const absl::Status s = line[0] == '#' ? pi::ParseComment(line, &out, sampled)
                                          : pi::ParseSample(line, &out, &sampled);
    if (!s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", number, ": ", s.message(), ": ", line.substr(0, 200)));
    }
  }
  if (!text.empty() && text.back() != '\n') {
    return absl::InvalidArgumentError("the exposition does not end with a newline");
  }
  return out;
}

// GET http://127.0.0.1:port/metrics over a plain socket (HTTP/1.0, so no chunking); the body
// of a 200 answer, else UNAVAILABLE with the status line.
inline absl::StatusOr<std::string> HttpGetMetrics(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return absl::UnavailableError("socket");
  timeval tv{5, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    close(fd);
    return absl::UnavailableError(absl::StrCat("cannot connect to 127.0.0.1:", port));
  }
  const std::string request = "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
  if (send(fd, request.data(), request.size(), 0) != static_cast<ssize_t>(request.size())) {
    close(fd);
    return absl::UnavailableError("send");
  }
  std::string response;
  char buffer[8192];
  for (;;) {
    const ssize_t n = recv(fd, buffer, sizeof(buffer), 0);
    if (n <= 0) break;
    response.append(buffer, static_cast<size_t>(n));
  }
  close(fd);
  const size_t header_end = response.find("\r\n\r\n");
  const std::string status_line = response.substr(0, response.find("\r\n"));
  if (header_end == std::string::npos || !absl::StrContains(status_line, " 200")) {
    return absl::UnavailableError(
        absl::StrCat("GET /metrics on port ", port, ": '", status_line, "'"));
  }
  return response.substr(header_end + 4);
}

}  // namespace clasp::testing
