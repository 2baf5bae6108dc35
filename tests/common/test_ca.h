#pragma once
// Test helper: a throwaway CA, certificates and tokens made at run time by
// scripts/make-test-ca into a fresh temporary directory (nothing secret is committed).
// Needs CLASP_SOURCE_DIR defined to the repository root.

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"

namespace clasp::testing {

// Reads a whole file ("" when it cannot be read).
inline std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

// The first non-comment line of a token file made by make-test-ca.
inline std::string FirstToken(const std::string& path) {
  std::istringstream lines(ReadWholeFile(path));
  std::string line;
  while (std::getline(lines, line)) {
    if (!line.empty() && line[0] != '#') return line;
  }
  return "";
}

// A directory holding make-test-ca's output (ca.crt, service.crt/key, client.crt/key,
// client.tokens, coordinator.token); removed with this object.
class TestCa {
 public:
  // `tag` tells two CAs of one test apart in the directory name.
  explicit TestCa(const std::string& tag) {
    dir_ = absl::StrCat(std::filesystem::temp_directory_path().string(), "/clasp-ca-", tag, "-",
                        getpid());
    const std::string command =
        absl::StrCat(CLASP_SOURCE_DIR, "/scripts/make-test-ca ", dir_, " >/dev/null");
    ok_ = std::system(command.c_str()) == 0;
  }
  ~TestCa() {
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }
  TestCa(const TestCa&) = delete;
  TestCa& operator=(const TestCa&) = delete;

  bool ok() const { return ok_; }
  // Path of one of the files, e.g. Path("ca.crt").
  std::string Path(const std::string& name) const { return absl::StrCat(dir_, "/", name); }

 private:
  std::string dir_;
  bool ok_ = false;
};

}  // namespace clasp::testing
