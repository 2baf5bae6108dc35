// clasp-dxl-emulator: emulates the nine Dynamixel servos of a WidowX 250S on a
// pseudo-terminal (default; prints the slave path on stdout, one line) or on --device.
// Serves until SIGINT/SIGTERM.

#include <csignal>
#include <cstdio>
#include <iostream>
#include <limits>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/time/time.h"
#include "services/controller/dynamixel/dxl_emulator.h"

ABSL_FLAG(std::string, device, "",
          "Serve on this tty instead of a new pseudo-terminal (e.g. one end of a null modem).");
ABSL_FLAG(int, baud, 1000000, "Baud rate for --device (a pty ignores it).");
ABSL_FLAG(double, time_constant_s, 0.05, "Time constant of the first-order position response.");
ABSL_FLAG(double, drop_fraction, 0.0, "Fraction of status packets not sent, in [0, 1].");
ABSL_FLAG(double, corrupt_fraction, 0.0, "Fraction of status packets sent with a bad CRC.");
ABSL_FLAG(int, hardware_error_id, 0,
          "Servo ID that raises an overload hardware error (alert bit, torque off) until "
          "rebooted; 0 = none.");
ABSL_FLAG(double, hardware_error_after_s, 0.0, "When the hardware error is raised, after start.");
ABSL_FLAG(int, reply_delay_us, 0, "Delay before each reply, microseconds.");
ABSL_FLAG(double, silent_after_s, -1.0,
          "The bus goes silent (no replies) this many seconds after start; < 0 = never.");
ABSL_FLAG(uint32_t, seed, 1, "Seed of the fault-injection randomness.");
ABSL_FLAG(int, missing_id, 0, "This servo is absent from the bus (never answers); 0 = none.");
ABSL_FLAG(int, wrong_model_id, 0,
          "This servo reports the other model number (XM430 <-> XL430); 0 = none.");

namespace {
std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }
}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Emulates the Dynamixel bus of a WidowX 250S (IDs 1-9, Protocol 2.0). Without --device "
      "it opens a pseudo-terminal and prints its path on stdout.");
  absl::ParseCommandLine(argc, argv);

  clasp::dynamixel::EmulatorOptions options;
  options.time_constant = absl::Seconds(absl::GetFlag(FLAGS_time_constant_s));
  options.drop_fraction = absl::GetFlag(FLAGS_drop_fraction);
  options.corrupt_fraction = absl::GetFlag(FLAGS_corrupt_fraction);
  options.hardware_error_id = absl::GetFlag(FLAGS_hardware_error_id);
  options.hardware_error_after = absl::Seconds(absl::GetFlag(FLAGS_hardware_error_after_s));
  options.reply_delay = absl::Microseconds(absl::GetFlag(FLAGS_reply_delay_us));
  const double silent = absl::GetFlag(FLAGS_silent_after_s);
  options.silent_after = silent < 0 ? absl::InfiniteDuration() : absl::Seconds(silent);
  options.seed = absl::GetFlag(FLAGS_seed);
  options.missing_id = absl::GetFlag(FLAGS_missing_id);
  options.wrong_model_id = absl::GetFlag(FLAGS_wrong_model_id);
  for (double f : {options.drop_fraction, options.corrupt_fraction}) {
    if (!(f >= 0.0 && f <= 1.0)) {
      std::cerr << "--drop_fraction and --corrupt_fraction must be in [0, 1]\n";
      return 2;
    }
  }

  const std::string device = absl::GetFlag(FLAGS_device);
  auto server = device.empty() ? clasp::dynamixel::EmulatorServer::CreatePty(options)
                               : clasp::dynamixel::EmulatorServer::OpenDevice(
                                     device, absl::GetFlag(FLAGS_baud), options);
  if (!server.ok()) {
    std::cerr << "clasp-dxl-emulator: " << server.status() << "\n";
    return 1;
  }
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  std::cout << (*server)->device_path() << std::endl;
  const absl::Status s = (*server)->Serve(g_stop);
  if (!s.ok()) {
    std::cerr << "clasp-dxl-emulator: " << s << "\n";
    return 1;
  }
  return 0;
}
