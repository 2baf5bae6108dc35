// clasp-dxl-emulator: emulates the nine Dynamixel servos of a WidowX 250S on a
// pseudo-terminal (default; prints the slave path on stdout, one line) or on --device.
// Serves until SIGINT/SIGTERM.

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <limits>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/time/time.h"
#include "grpcpp/grpcpp.h"
#include "services/controller/dynamixel/dxl_emulator.h"
#include "services/controller/dynamixel/dxl_twin.h"
#include "services/controller/grpc/sim_arm.h"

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
ABSL_FLAG(double, silent_for_s, -1.0,
          "With --silent_after_s: the bus answers again after this long (< 0: never).");
ABSL_FLAG(double, silent_after_s, -1.0,
          "The bus goes silent (no replies) this many seconds after start; < 0 = never.");
ABSL_FLAG(int, return_delay_units, 250,
          "Return Delay Time (address 9) at power-up, 2 us units (factory 250 = 500 us).");
ABSL_FLAG(int, adapter_latency_us, 0,
          "USB-serial adapter latency added to each reply burst, microseconds (FTDI: 16000 "
          "stock, 1000 with the udev rule).");
ABSL_FLAG(int, wire_baud, 0, "> 0: replies also take their wire time at this baud.");
ABSL_FLAG(int, shadow_mount_offset_ticks, 0,
          "The shadow servos' horns sit this many ticks off their primary's (calibrated away "
          "by the driver's Homing Offset).");
ABSL_FLAG(double, gripper_object_width_m, 0.0,
          "An object this wide between the fingers stops them (0 = none).");
ABSL_FLAG(int, blocked_joint, -1, "This robot joint (0 waist .. 5 wrist_rotate) stops moving.");
ABSL_FLAG(double, blocked_after_s, 0.0, "When --blocked_joint is blocked, after start.");
ABSL_FLAG(int, reboot_time_ms, 0, "A rebooted servo answers nothing for this long, ms.");
ABSL_FLAG(std::string, sim, "",
          "Digital twin: a SimulatorService address (host:port); the emulated servos then drive "
          "the arm of --sim_session (services/controller/dynamixel/README.md, DxlTwin).");
ABSL_FLAG(std::string, sim_session, "", "--sim: the simulator session whose arm follows.");
ABSL_FLAG(int, twin_period_ms, 200, "--sim: coupling period (one simulator step), ms.");
ABSL_FLAG(int, signal_fault_id, 2,
          "--sim: SIGUSR1 makes this servo raise its overload hardware error now (default 2, "
          "the shoulder); faults a running task at a moment a test picks.");
ABSL_FLAG(double, signal_silence_s, 2.0,
          "--sim: SIGUSR2 makes the bus silent from now for this long, seconds (< 0: for good).");
ABSL_FLAG(uint32_t, seed, 1, "Seed of the fault-injection randomness.");
ABSL_FLAG(int, missing_id, 0, "This servo is absent from the bus (never answers); 0 = none.");
ABSL_FLAG(int, wrong_model_id, 0,
          "This servo reports the other model number (XM430 <-> XL430); 0 = none.");

namespace {
std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }
// Fault injection requested by SIGUSR1 / SIGUSR2, applied by the main loop (not in the handler:
// the emulator is behind a mutex).
std::atomic<bool> g_fault{false};
std::atomic<bool> g_silence{false};
void OnFaultSignal(int) { g_fault = true; }
void OnSilenceSignal(int) { g_silence = true; }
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
  const double silent_for = absl::GetFlag(FLAGS_silent_for_s);
  options.silent_for = silent_for < 0 ? absl::InfiniteDuration() : absl::Seconds(silent_for);
  options.seed = absl::GetFlag(FLAGS_seed);
  options.missing_id = absl::GetFlag(FLAGS_missing_id);
  options.wrong_model_id = absl::GetFlag(FLAGS_wrong_model_id);
  const int rdt = absl::GetFlag(FLAGS_return_delay_units);
  if (rdt < 0 || rdt > 254) {
    std::fprintf(stderr, "error: --return_delay_units must be in [0, 254], got %d\n", rdt);
    return 1;
  }
  options.return_delay_units = static_cast<uint8_t>(rdt);
  options.adapter_latency =
      absl::Microseconds(std::max(0, absl::GetFlag(FLAGS_adapter_latency_us)));
  options.wire_baud = std::max(0, absl::GetFlag(FLAGS_wire_baud));
  options.shadow_mount_offset_ticks = absl::GetFlag(FLAGS_shadow_mount_offset_ticks);
  options.gripper_object_width_m = absl::GetFlag(FLAGS_gripper_object_width_m);
  options.blocked_joint = absl::GetFlag(FLAGS_blocked_joint);
  options.blocked_after = absl::Seconds(absl::GetFlag(FLAGS_blocked_after_s));
  options.reboot_time = absl::Milliseconds(std::max(0, absl::GetFlag(FLAGS_reboot_time_ms)));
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

  const std::string sim = absl::GetFlag(FLAGS_sim);
  if (!sim.empty()) {
    // The twin: the emulated servos drive the session's simulated arm. Synced before the
    // pty path is printed, so a driver connecting to it finds the simulated arm's pose.
    const std::string session = absl::GetFlag(FLAGS_sim_session);
    if (session.empty()) {
      std::cerr << "clasp-dxl-emulator: --sim needs --sim_session\n";
      return 2;
    }
    clasp::dynamixel::TwinOptions twin_options;
    twin_options.period = absl::Milliseconds(std::max(10, absl::GetFlag(FLAGS_twin_period_ms)));
    clasp::controller::SimArm follower(grpc::CreateChannel(sim, grpc::InsecureChannelCredentials()),
                                       session, absl::Seconds(5));
    clasp::dynamixel::DxlTwin twin(server->get(), &follower, twin_options);
    if (const absl::Status s = twin.Sync(); !s.ok()) {
      std::cerr << "clasp-dxl-emulator: --sim=" << sim << " --sim_session=" << session << ": " << s
                << "\n";
      return 1;
    }
    std::signal(SIGUSR1, OnFaultSignal);
    std::signal(SIGUSR2, OnSilenceSignal);
    const int fault_id = absl::GetFlag(FLAGS_signal_fault_id);
    const double silence_s = absl::GetFlag(FLAGS_signal_silence_s);
    (*server)->Start();
    twin.Start();
    std::cout << (*server)->device_path() << std::endl;
    while (!g_stop) {
      if (g_fault.exchange(false)) {
        (*server)->WithMutableEmulator([&](clasp::dynamixel::Wx250sBusEmulator& e) {
          e.RaiseHardwareError(fault_id, absl::Now());
        });
        std::cerr << "clasp-dxl-emulator: SIGUSR1: servo " << fault_id
                  << " raised an overload hardware error (torque off until rebooted)" << std::endl;
      }
      if (g_silence.exchange(false)) {
        const absl::Duration d =
            silence_s < 0 ? absl::InfiniteDuration() : absl::Seconds(silence_s);
        (*server)->WithMutableEmulator(
            [&](clasp::dynamixel::Wx250sBusEmulator& e) { e.SilenceFrom(absl::Now(), d); });
        std::cerr << "clasp-dxl-emulator: SIGUSR2: the bus is silent for " << d << std::endl;
      }
      absl::SleepFor(absl::Milliseconds(20));
    }
    twin.Stop();
    (*server)->Stop();
    return 0;
  }

  std::cout << (*server)->device_path() << std::endl;
  const absl::Status s = (*server)->Serve(g_stop);
  if (!s.ok()) {
    std::cerr << "clasp-dxl-emulator: " << s << "\n";
    return 1;
  }
  return 0;
}
