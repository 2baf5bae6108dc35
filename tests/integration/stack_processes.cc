#include "tests/integration/stack_processes.h"

#include <signal.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "clasp/v1/coordinator.grpc.pb.h"
#include "tests/integration/test_channels.h"

namespace clasp::testing {
namespace {

// As test_channels.h's WaitForServing (the whole server), over `channel`.
bool WaitForServing(int port, absl::Time deadline, const StackProcesses::ChannelFactory& channel) {
  while (absl::Now() < deadline) {
    auto stub = grpc::health::v1::Health::NewStub(channel(port));
    grpc::ClientContext ctx;
    ctx.set_deadline(absl::ToChronoTime(absl::Now() + absl::Milliseconds(500)));
    grpc::health::v1::HealthCheckRequest req;
    grpc::health::v1::HealthCheckResponse resp;
    if (stub->Check(&ctx, req, &resp).ok() &&
        resp.status() == grpc::health::v1::HealthCheckResponse::SERVING) {
      return true;
    }
    absl::SleepFor(absl::Milliseconds(50));
  }
  return false;
}

}  // namespace

StackProcesses::StackProcesses(ExtraFlags extra_flags, ChannelFactory channel)
    : extra_flags_(std::move(extra_flags)), channel_(std::move(channel)) {
  if (!channel_) channel_ = TestChannel;
  for (int& p : ports_) p = PickFreePort();
  data_dir_ = absl::StrCat("/tmp/clasp-e2e-", getpid(), "-", ports_[5]);
  for (int i = 0; i < 6; ++i) Start(static_cast<Service>(i));
}

StackProcesses::~StackProcesses() {
  for (auto& p : procs_) {
    if (p != nullptr) p->Signal(SIGTERM);
  }
  for (auto& p : procs_) {
    if (p != nullptr) p->Wait(absl::Seconds(10));
  }
  std::error_code ignored;
  std::filesystem::remove_all(data_dir_, ignored);
}

std::vector<std::string> StackProcesses::CommandLine(Service service) const {
  std::vector<std::string> argv = BaseCommandLine(service);
  if (auto it = extra_flags_.find(service); it != extra_flags_.end()) {
    argv.insert(argv.end(), it->second.begin(), it->second.end());
  }
  return argv;
}

std::vector<std::string> StackProcesses::BaseCommandLine(Service service) const {
  auto port_flag = [&](Service s) { return absl::StrCat("--port=", port(s)); };
  auto addr = [&](Service s) { return absl::StrCat("127.0.0.1:", port(s)); };
  switch (service) {
    case Service::kSimulator:
      return {BinaryPath("clasp-simulator"), port_flag(service)};
    case Service::kController:
      return {BinaryPath("clasp-controller"), port_flag(service), "--arm=sim",
              "--sim=" + addr(Service::kSimulator)};
    case Service::kPerception:
      return {BinaryPath("clasp-perception"), port_flag(service)};
    case Service::kReasoner:
      return {BinaryPath("clasp-reasoner"), port_flag(service)};
    case Service::kJudger:
      return {BinaryPath("clasp-judger"), port_flag(service)};
    case Service::kCoordinator:
      return {BinaryPath("clasp-coordinator"),
          port_flag(service),
          "--simulator=" + addr(Service::kSimulator),
          "--controller=" + addr(Service::kController),
          "--perception=" + addr(Service::kPerception),
          "--reasoner=" + addr(Service::kReasoner),
          "--judger=" + addr(Service::kJudger),
          "--data_dir=" + data_dir_};
  }
  return {};
}

void StackProcesses::Start(Service service) {
  auto& proc = procs_[static_cast<int>(service)];
  if (proc != nullptr) earlier_output_ += proc->Output();
  proc = std::make_unique<Subprocess>(CommandLine(service));
}

void StackProcesses::Kill(Service service) {
  auto& proc = procs_[static_cast<int>(service)];
  if (proc == nullptr) return;
  proc->Signal(SIGKILL);
  proc->Wait(absl::Seconds(10));
}

bool StackProcesses::AllServing(absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  for (int p : ports_) {
    if (!WaitForServing(p, deadline, channel_)) return false;
  }
  auto stub = v1::CoordinatorService::NewStub(channel_(port(Service::kCoordinator)));
  while (absl::Now() < deadline) {
    grpc::ClientContext ctx;
    v1::ListTasksRequest req;
    v1::ListTasksResponse resp;
    if (stub->ListTasks(&ctx, req, &resp).ok()) return true;
    absl::SleepFor(absl::Milliseconds(100));
  }
  return false;
}

std::string StackProcesses::Output() const {
  std::string out = earlier_output_;
  for (const auto& p : procs_) {
    if (p != nullptr) out += p->Output();
  }
  return out;
}

}  // namespace clasp::testing
