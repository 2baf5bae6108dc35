// The clasp-dxl-emulator binary: --help works, it prints a pty path on stdout and answers
// PINGs from all nine servos on it; bad flags are refused.

#include <signal.h>
#include <stdio.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/controller/dynamixel/dxl_bus.h"
#include "services/controller/dynamixel/serial_port.h"
#include "services/controller/dynamixel/wx250s_servo_map.h"
#include "tests/status_matchers.h"

namespace clasp::dynamixel {
namespace {

using ::clasp::testing::IsOk;
using ::testing::HasSubstr;
using ::testing::StartsWith;

std::string EmulatorPath() {
  const char* dir = std::getenv("CLASP_BIN_DIR");
  return std::string(dir != nullptr ? dir : "bin") + "/clasp-dxl-emulator";
}

// Runs a shell command and returns its stdout and exit status.
std::pair<std::string, int> RunCommand(const std::string& command) {
  FILE* p = ::popen(command.c_str(), "r");
  std::string out;
  char buf[256];
  while (p != nullptr && std::fgets(buf, sizeof(buf), p) != nullptr) out += buf;
  const int status = p != nullptr ? ::pclose(p) : -1;
  return {out, WIFEXITED(status) ? WEXITSTATUS(status) : -1};
}

TEST(DxlEmulatorBinary, HelpListsTheFaultFlags) {
  auto [out, code] = RunCommand(EmulatorPath() + " --helpfull 2>&1");
  EXPECT_EQ(code, 1);  // absl exits 1 after printing help
  for (const char* flag : {"--drop_fraction", "--corrupt_fraction", "--hardware_error_id",
                           "--reply_delay_us", "--silent_after_s", "--seed", "--device",
                           "--time_constant_s", "--missing_id", "--wrong_model_id"}) {
    EXPECT_THAT(out, HasSubstr(flag));
  }
}

TEST(DxlEmulatorBinary, RejectsBadFractionAndMissingDevice) {
  EXPECT_EQ(RunCommand(EmulatorPath() + " --drop_fraction=2 2>/dev/null").second, 2);
  auto [out, code] = RunCommand(EmulatorPath() + " --device=/dev/clasp-missing-tty 2>&1");
  EXPECT_EQ(code, 1);
  EXPECT_THAT(out, HasSubstr("/dev/clasp-missing-tty"));
}

TEST(DxlEmulatorBinary, PrintsPtyPathAndServesTheServos) {
  int out_pipe[2];
  ASSERT_EQ(::pipe(out_pipe), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::dup2(out_pipe[1], 1);
    ::close(out_pipe[0]);
    ::close(out_pipe[1]);
    const std::string path = EmulatorPath();
    ::execl(path.c_str(), path.c_str(), "--seed=5", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(out_pipe[1]);
  // One line: the pty slave path.
  std::string line;
  char c;
  while (::read(out_pipe[0], &c, 1) == 1 && c != '\n') line += c;
  ::close(out_pipe[0]);
  EXPECT_THAT(line, StartsWith("/dev/pts/"));

  auto port = SerialPort::Open(line, 1'000'000);
  ASSERT_THAT(port, IsOk());
  BusOptions options;
  options.timeout_margin = absl::Milliseconds(50);
  options.max_attempts = 5;
  DynamixelBus bus(port->get(), options);
  for (const ServoSpec& s : Wx250sServos()) {
    auto ping = bus.Ping(s.id);
    ASSERT_THAT(ping, IsOk()) << int(s.id);
    EXPECT_EQ(ping->model_number, s.model_number);
  }
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

}  // namespace
}  // namespace clasp::dynamixel
