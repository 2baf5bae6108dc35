#pragma once
// Test helper: runs a service binary as a child process, with its output captured to a
// file, and stops it with a signal. Used by the integration tests over localhost.

#include <sys/types.h>

#include <optional>
#include <string>
#include <vector>

#include "absl/time/time.h"

namespace clasp::testing {

// A port that was free a moment ago on 127.0.0.1 (bound to 0 and released).
int PickFreePort();

// Path of a built binary: $CLASP_BIN_DIR/name.
std::string BinaryPath(const std::string& name);

class Subprocess {
 public:
  // Starts `argv[0]` with the arguments; stdout and stderr go to a temporary log file.
  explicit Subprocess(std::vector<std::string> argv);
  ~Subprocess();  // SIGKILLs a child still running
  Subprocess(const Subprocess&) = delete;
  Subprocess& operator=(const Subprocess&) = delete;

  bool started() const { return pid_ > 0; }
  pid_t pid() const { return pid_; }
  void Signal(int sig);
  // Waits for the child to exit; its exit code (128 + signal if killed), or nullopt on
  // timeout.
  std::optional<int> Wait(absl::Duration timeout);
  // Everything the child printed so far.
  std::string Output() const;

 private:
  pid_t pid_ = -1;
  std::string log_path_;
  std::optional<int> exit_code_;
};

}  // namespace clasp::testing
