#pragma once
// Test helper: the five CLASP services and the coordinator, each its own process on a free
// localhost port, with the coordinator's SQLite store in a temporary directory. Single
// services can be killed and started again on the same port (restart tests).

#include <array>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/time/time.h"
#include "grpcpp/channel.h"
#include "tests/integration/subprocess.h"

namespace clasp::testing {

enum class Service { kSimulator = 0, kController, kPerception, kReasoner, kJudger, kCoordinator };

class StackProcesses {
 public:
  using ExtraFlags = std::map<Service, std::vector<std::string>>;
  // A client channel to a service's port (e.g. with TLS and a token).
  using ChannelFactory = std::function<std::shared_ptr<grpc::Channel>(int port)>;
  // Starts all six; `extra_flags[s]` are appended to service s's command line. AllServing
  // talks to them over `channel` (default: TestChannel, plaintext).
  explicit StackProcesses(ExtraFlags extra_flags = {}, ChannelFactory channel = {});
  // SIGTERMs every process and removes the data directory.
  ~StackProcesses();
  StackProcesses(const StackProcesses&) = delete;
  StackProcesses& operator=(const StackProcesses&) = delete;

  // Every service SERVING and the coordinator past its start (its robots set up, i.e.
  // ListTasks answers), within `timeout`.
  bool AllServing(absl::Duration timeout = absl::Seconds(30));
  // SIGKILLs one service (no drain, as in a crash) and waits for it to exit.
  void Kill(Service service);
  // Starts a killed service again on its port with the same flags.
  void Start(Service service);

  int port(Service service) const { return ports_[static_cast<int>(service)]; }
  // Everything every process printed so far (for failure messages).
  std::string Output() const;

 private:
  std::vector<std::string> CommandLine(Service service) const;
  std::vector<std::string> BaseCommandLine(Service service) const;

  std::array<int, 6> ports_;
  std::string data_dir_;
  ExtraFlags extra_flags_;
  ChannelFactory channel_;
  std::array<std::unique_ptr<Subprocess>, 6> procs_;
  std::string earlier_output_;  // of processes killed and replaced
};

}  // namespace clasp::testing
